"""The report's verdicts on the paper's finding, from hand-built results."""

from __future__ import annotations

from pathlib import Path

from milo.eval.metrics import COLLISION_KINDS
from milo.eval.report import _finding, write_report


def episode(handler_kind: str | None) -> dict:
    zero = dict.fromkeys(COLLISION_KINDS, 0)
    handler = {**zero, handler_kind: 1} if handler_kind else zero
    return {"status": "ok", "collisions": {"robot": zero, "handler": handler}}


def result(controller: str, speed: float, kinds: list[str | None]) -> dict:
    return {"controller": controller, "speed_mps": speed, "scenarios": {"s_bridge": {"episodes": [
        episode(k) for k in kinds]}}}


def test_finding_holds_partly_holds_or_not() -> None:
    costmap = result("costmap", 0.9, ["off", "off", "off"])
    assert _finding("s_bridge", [costmap, result("policy", 0.6, [None, "wall", None])]).startswith("holds")
    assert _finding("s_bridge", [costmap, result("policy", 0.6, [None, "off", None])]).startswith("partly holds")
    assert _finding("s_bridge", [costmap, result("policy", 0.6, ["off"] * 3)]).startswith("does not hold")
    assert "3/3 (off 3)" in _finding("s_bridge", [costmap])
    # the bridge finding is about the boundary: a wall contact alone does not count
    assert _finding("s_bridge", [result("costmap", 0.9, ["off", "wall", None])]).startswith("costmap half does not")


def test_report_writes_without_scenario_files(tmp_path: Path) -> None:
    import numpy as np

    from milo.eval.metrics import EpisodeTrace, episode_metrics, summarize

    trace = EpisodeTrace(dt_s=0.25)
    for i in range(3):
        trace.add_sample(np.array([0.2 * i, 0.0, 0.0]), np.array([0.2 * i - 0.8, -0.4]), np.ones((2, 3)),
                         np.zeros(8, bool), np.ones(2, bool), i == 2)
    trace.command += [np.array([0.8, 0.0, 0.0])] * 2
    trace.interventions += [frozenset()] * 2
    e = {"status": "ok", "episode": 0, **episode_metrics(trace)}
    r = {"controller": "costmap", "speed_mps": 0.9, "episodes_per_scenario": 1, "seed": 0,
         "scenarios": {"x": {"summary": summarize([e]), "episodes": [e]}}, "overall": summarize([e])}
    md = write_report([r], tmp_path).read_text()
    assert "### x" in md and "costmap @ 0.9 m/s" in md


def test_weak_spots_name_robot_contacts_and_side_stepping() -> None:
    from milo.eval.report import _weak_spots

    def summary(lateral: float, ped: int) -> dict:
        return {"collisions": {"robot": {"off": 0, "wall": 0, "obst": 0, "ped": ped}},
                "time_under_m_s": {"0.25": {"robot": 0.0}}, "success_rate": 1.0, "errors": 0,
                "lateral_near_pedestrian_rms_mps": lateral}

    r = {"controller": "policy", "speed_mps": 1.2, "scenarios": {
        "corridor_overtaking": {"summary": summary(0.4, 1)}, "corridor_oncoming": {"summary": summary(0.1, 0)}}}
    lines = _weak_spots([r], ["corridor_overtaking", "corridor_oncoming"])
    assert lines[0] == "- policy @ 1.2 m/s, corridor_overtaking: robot collisions ped 1"
    assert "0.40 m/s when overtaken vs 0.10 m/s when met head-on — side-steps" in lines[1]


def test_episode_gif(tmp_path: Path) -> None:
    import imageio.v3 as iio

    from milo.eval.animate import episode_gif
    from milo.world.scenario import load_scenario

    episode = {"trajectory": {"dt_s": 0.25, "robot": [[0.8, 0.0, 0.0], [1.0, 0.0, 0.0], [1.2, 0.0, 0.0]],
                              "handler": [[0.0, -0.4], [0.2, -0.4], [0.4, -0.4]], "collisions": []}}
    runs = [("costmap", (0.0, 0.7, 0.8), episode), ("policy", (0.9, 0.1, 0.4), episode)]
    frames = iio.imread(episode_gif(load_scenario("s_bridge"), runs, tmp_path / "a.gif", every=1))
    assert frames.shape[0] == 3 and frames.shape[2] > 2 * frames.shape[1]  # two panels side by side
