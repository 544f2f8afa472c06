"""``milo demo`` end to end on a few steps."""

from __future__ import annotations

import imageio.v2 as imageio

from milo.cli import main
from milo.sim import TERMS
from milo.sim.demo import run_demo


def test_demo_writes_a_gif_and_reports_every_reward_term(tmp_path):
    report = run_demo("demo_crossing", generated=2, steps=4, seed=0, out=tmp_path, policy=None, quiet=True)
    frames = imageio.mimread(tmp_path / "demo.gif")
    assert len(frames) == 4 and frames[0].shape[1] == 3 * 400
    assert len(report["episodes"]) == 3
    for ep in report["episodes"]:
        assert len(ep["reward_terms"]) == len(TERMS)
        assert abs(ep["return"] - sum(ep["reward_terms"].values())) < 1e-6


def test_episodes_of_a_batch_end_on_their_own(tmp_path):
    # generated episodes end after 100 steps at the latest, the scenario's at its goal or 40 s time
    # limit: whichever ends first is frozen while the others go on, and the demo stops when all
    # have ended, whatever the policy does
    report = run_demo("demo_crossing", generated=3, steps=170, seed=0, out=tmp_path, policy=None, quiet=True)
    lengths = [ep["steps"] for ep in report["episodes"]]
    assert max(lengths[1:]) <= 100 and lengths[0] <= 160
    assert len(set(lengths)) > 1
    assert len(imageio.mimread(tmp_path / "demo.gif", memtest=False)) == max(lengths)


def test_cli_demo_and_bad_scenario(tmp_path, capsys):
    assert main(["demo", "--steps", "2", "--generated", "0", "--out", str(tmp_path)]) == 0
    assert "summed reward terms" in capsys.readouterr().out
    assert main(["demo", "--scenario", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
