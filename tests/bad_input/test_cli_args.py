"""Bad command-line arguments: every command (``milo guide``, ``replay``, ``eval``, ``demo``,
``perceive``, ``train``) refuses them before doing any work, with exit code 2 and one line naming the
argument, and writes nothing. Run in-process (``milo.cli.main``)."""

from __future__ import annotations

from pathlib import Path

import pytest

MISSING = "no/such/file"
"""A path that does not exist (relative to the test's empty folder)."""

CASES: list[tuple[str, list[str], str]] = [
    # milo guide
    ("guide", ["--speed", "0"], "--speed"),
    ("guide", ["--speed", "inf"], "--speed"),
    ("guide", ["--speed", "fast"], "--speed"),
    ("guide", ["--speed", "1.6"], "--speed"),
    ("guide", ["--episodes", "-2"], "--episodes"),
    ("guide", ["--episodes", "1.5"], "--episodes"),
    ("guide", ["--seed", "x"], "--seed"),
    ("guide", ["--inject", "@3"], "FAULT@T_S"),
    ("guide", ["--inject", "lidar_stale@soon"], "lidar_stale@soon"),
    ("guide", ["--inject", "lidar_stale@nan"], "lidar_stale@nan"),
    ("guide", ["--scenario", f"{MISSING}.yaml"], "no/such/file.yaml"),
    ("guide", ["--policy", f"{MISSING}.pt"], "no/such/file.pt"),
    ("guide", ["--perception", "telepathy"], "--perception"),
    ("guide", ["--speech", "morse"], "--speech"),
    ("guide", ["--fly"], "--fly"),
    # milo replay
    ("replay", [], "recording"),
    ("replay", [f"{MISSING}.mcap"], "no/such/file.mcap"),
    ("replay", [".", "--realtime", "--speed", "2"], "--speed"),
    ("replay", ["--jump", "x.mcap"], "--jump"),
    # milo eval
    ("eval", ["--speed", "-1"], "--speed"),
    ("eval", ["--speed", "nan"], "--speed"),
    ("eval", ["--speed", "0"], "--speed"),
    ("eval", ["--episodes", "0"], "--episodes"),
    ("eval", ["--episodes", "many"], "--episodes"),
    ("eval", ["--max-steps", "0"], "--max-steps"),
    ("eval", ["--controller", "autopilot"], "autopilot"),
    ("eval", ["--scenarios", f"{MISSING}.yaml"], "no/such/file.yaml"),
    ("eval", ["--controller", "policy", "--policy", f"{MISSING}.pt"], "no/such/file.pt"),
    ("eval", [], "--controller"),
    ("eval", ["--compare", f"{MISSING}.json"], "no/such/file.json"),
    ("eval", ["--generated", "-1"], "--generated"),
    # milo demo
    ("demo", ["--steps", "0"], "--steps"),
    ("demo", ["--steps", "-5"], "--steps"),
    ("demo", ["--steps", "ten"], "--steps"),
    ("demo", ["--policy", f"{MISSING}.pt"], "no/such/file.pt"),
    ("demo", ["--scenario", "atlantis"], "atlantis"),
    ("demo", ["--generated", "-1"], "--generated"),
    # milo perceive
    ("perceive", ["--scenario", "atlantis"], "atlantis"),
    ("perceive", ["--scenario", "demo_crossing", "--duration-s", "-1"], "--duration-s"),
    ("perceive", ["--scenario", "demo_crossing", "--duration-s", "nan"], "--duration-s"),
    ("perceive", ["--scenario", "demo_crossing", "--warmup-s", "-1"], "--warmup-s"),
    ("perceive", ["--scenario", "demo_crossing", "--picture-at-s", "-3"], "--picture-at-s"),
    ("perceive", ["--segmenter", "crystal_ball"], "--segmenter"),
    ("perceive", [], "--scenario"),
    # milo train
    ("train", ["--eval-only", "x.pt", "--imitate"], "--imitate"),
    ("train", ["--export-only", "x.pt", "--validate", "y.pt"], "--validate"),
    ("train", ["--num-envs", "0"], "num_envs"),
    ("train", ["--time-budget-s", "nan"], "--time-budget-s"),
    ("train", ["--imitation-rounds", "5"], "--imitation-rounds"),
    ("train", ["--eval-only", f"{MISSING}.pt"], "no/such/file.pt"),
    ("train", ["--config", f"{MISSING}.yaml"], "no/such/file.yaml"),
]


@pytest.mark.parametrize(("command", "args", "needle"), CASES, ids=[f"{c} {' '.join(a)}" for c, a, _ in CASES])
def test_a_bad_argument_is_one_line_and_exit_2(command: str, args: list[str], needle: str, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch, run_cli, snapshot) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "earlier.json").write_text("{}")
    before = snapshot(tmp_path)
    code, line = run_cli([command, *args])
    assert code == 2, line
    assert needle in line, line
    assert snapshot(tmp_path) == before, "nothing written or overwritten"
