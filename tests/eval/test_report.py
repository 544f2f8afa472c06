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
