"""``milo demo`` end to end on a few steps."""

from __future__ import annotations

import imageio.v2 as imageio

from milo.cli import main
from milo.eval import demo
from milo.eval.demo import contact_text, legend_strip, run_demo, verdict_text
from milo.sim import TERMS
from milo.spec import PALETTE


def test_demo_writes_a_gif_and_reports_every_reward_term(tmp_path):
    report = run_demo("demo_crossing", generated=2, steps=4, seed=0, out=tmp_path, policy=None, quiet=True)
    frames = imageio.mimread(tmp_path / "demo.gif")
    assert len(frames) == 4 + 1 and frames[0].shape[1] == 3 * 400  # the start, then after each step
    assert len(report["episodes"]) == 3
    for ep in report["episodes"]:
        assert len(ep["reward_terms"]) == len(TERMS)
        assert abs(ep["return"] - sum(ep["reward_terms"].values())) < 1e-6
        assert ep["end"] == "demo_steps" and ep["verdict"].startswith("stopped by --steps at 1.0 s; robot: ")


def test_episodes_of_a_batch_end_on_their_own(tmp_path):
    # generated episodes end after 100 steps at the latest, the scenario's at its goal or 40 s time
    # limit: whichever ends first is frozen while the others go on, and the demo stops when all
    # have ended, whatever the policy does
    report = run_demo("demo_crossing", generated=3, steps=170, seed=0, out=tmp_path, policy=None, quiet=True)
    lengths = [ep["steps"] for ep in report["episodes"]]
    assert max(lengths[1:]) <= 100 and lengths[0] <= 160
    assert len(set(lengths)) > 1
    assert len(imageio.mimread(tmp_path / "demo.gif", memtest=False)) == max(lengths) + 1
    assert {ep["end"] for ep in report["episodes"]} <= {"goal", "time_up", "left_map"}


def test_verdicts_name_the_end_and_each_body_s_contacts():
    hits = {"coll_off_robot": 0, "coll_ped_robot": 2, "coll_off_handler": 5, "coll_ped_handler": 0}
    assert verdict_text("goal", 21.04, hits) == \
        "goal reached at 21.0 s; robot: pedestrian 2 steps; handler: off-road 5 steps"
    assert contact_text(dict.fromkeys(hits, 0), "robot") == "robot: no contact"


def test_the_frames_carry_a_colour_key_of_every_bev_label(tmp_path):
    run_demo("demo_crossing", generated=0, steps=1, seed=0, out=tmp_path, policy=None, quiet=True)
    still = imageio.imread(tmp_path / "demo.png")
    key = still[-legend_strip(still.shape[1]).shape[0]:].reshape(-1, 3)
    for colour in PALETTE:
        assert (key == colour).all(axis=1).any(), colour


def test_a_slow_start_says_why_on_stderr(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(demo, "STARTUP_NOTICE_S", 0.0)
    run_demo("demo_crossing", generated=0, steps=1, seed=0, out=tmp_path, policy=None)
    assert "numba compiles the simulator's kernels" in capsys.readouterr().err


def test_cli_demo_and_bad_scenario(tmp_path, capsys):
    assert main(["demo", "--steps", "2", "--generated", "0", "--out", str(tmp_path)]) == 0
    assert "summed reward terms" in capsys.readouterr().out
    assert main(["demo", "--scenario", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
