"""``milo eval``: JSON schema, clear errors, the comparison report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from milo.cli import main


def run(argv: list[str]) -> int:
    return main(["eval", "--no-progress", *argv])


def test_json_output_schema(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r.json"
    assert run(["--controller", "costmap", "--scenarios", "s_bridge", "bin_planter", "--episodes", "2",
                "--max-steps", "3", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["schema"] == "milo.eval/1" and r["controller"] == "costmap" and r["episodes_per_scenario"] == 2
    assert set(r["scenarios"]) == {"s_bridge", "bin_planter"}
    assert r["scenario_files"]["s_bridge"] == "s_bridge.yaml"  # shipped: by name, portable
    summary = r["scenarios"]["s_bridge"]["summary"]
    for key in ("success_rate", "completion_time_s", "collisions", "collisions_per_km", "min_clearance_m",
                "time_under_m_s", "off_walkable_m", "mean_speed_mps", "jerk_rms_mps3", "interventions_per_episode"):
        assert key in summary and key in r["overall"]
    assert set(summary["collisions"]) == {"robot", "handler"}
    assert set(summary["collisions"]["handler"]) == {"off", "wall", "obst", "ped"}
    assert set(summary["time_under_m_s"]) == {"0.25", "0.5"}
    e = r["scenarios"]["bin_planter"]["episodes"][1]
    assert e["episode"] == 1 and e["batch_seed"] == 0 and e["status"] == "ok" and e["steps"] == 3
    assert set(e["min_clearance_m"]["robot"]) == {"wall", "obstacle", "pedestrian", "any"}
    assert len(e["trajectory"]["robot"]) == 4
    assert "s_bridge" in capsys.readouterr().out


@pytest.mark.parametrize(("argv", "message"), [
    (["--controller", "pid", "--scenarios", "s_bridge"], "unknown controller 'pid'"),
    (["--controller", "policy", "--policy", "nope.pt", "--scenarios", "s_bridge"], "nope.pt: policy file not found"),
    (["--controller", "policy", "--scenarios", "s_bridge"], "needs a policy file"),
    (["--controller", "costmap", "--scenarios", "no_such_scenario"], "no_such_scenario: no such scenario file"),
    (["--scenarios", "s_bridge"], "give --controller"),
])
def test_clear_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture) -> None:
    assert run(argv) == 2
    assert message in capsys.readouterr().err


def test_compare_runs_both_controllers_and_writes_the_report(tmp_path: Path, random_policy: Path) -> None:
    out = tmp_path / "report"
    assert run(["--compare", "--policy", str(random_policy), "--scenarios", "s_bridge", "bin_planter",
                "--episodes", "1", "--max-steps", "3", "--out", str(out)]) == 0
    md = (out / "REPORT.md").read_text()
    for label in ("costmap @ 0.9 m/s", "policy @ 0.6 m/s", "policy @ 0.9 m/s", "policy @ 1.2 m/s"):
        assert label in md
    assert "Does the paper's finding hold?" in md and "**s_bridge**" in md and "weak spots" in md
    assert (out / "traj_s_bridge.png").stat().st_size > 0 and (out / "success.png").exists()
    results = sorted(out.glob("results_*.json"))
    assert len(results) == 4
    again = tmp_path / "again"
    assert run(["--compare", *map(str, results), "--out", str(again)]) == 0
    assert (again / "traj_bin_planter.png").exists()
