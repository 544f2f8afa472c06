"""Software-in-the-loop scoring: a ``milo guide`` run on the ``sim`` backend, measured on the simulator's
own state with the same metrics ``milo eval`` computes (``milo.eval.metrics``).

Samples are the simulator's physics steps (40 Hz, where ``milo eval`` samples its 4 Hz steps), so a
brief contact between two policy steps is counted here; the executed command is the twist the
simulated body moved with (acceleration-limited), and an intervention counts control steps (10 Hz)
at which the safety filter changed the command.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from milo.eval.metrics import EpisodeTrace, episode_metrics
from milo.eval.scene import SceneGeometry
from milo.nav.safety import Intervention
from milo.perception.pipeline import CameraAnalysis, FusedBev
from milo.perception.segmentation import SegmentationResult
from milo.robot.sim import SimBackend
from milo.spec import Label


class OraclePerception:
    """Perfect perception for diagnostics: the BEV the simulator itself renders at each policy step, in
    place of the fused one, so a run separates what perception costs from what the runtime and the
    simulated body cost. It takes the pipeline's place in the runtime (same calls, sensors ignored)."""

    def __init__(self, backend: SimBackend, viewport_m: float = 4.0) -> None:
        self.backend = backend
        self.viewport_m = viewport_m
        self.timings_s: dict[str, list[float]] = {}
        self.handle_error: str | None = None
        self.lidar_stamp_s = -math.inf
        self.camera_stamp_s = -math.inf
        self.lidar_objects = None
        """The oracle tracks no objects (the controller gets them drawn in the BEV)."""

    def on_lidar(self, scan: Any, pose: np.ndarray, twist: np.ndarray) -> None:
        self.lidar_stamp_s = scan.stamp_s

    def analyse_camera(self, frame: Any) -> CameraAnalysis:
        return CameraAnalysis(segmentation=SegmentationResult(mask=np.zeros(frame.camera.shape, bool),
                                                              method="oracle", degraded=False), detections=[])

    def integrate_camera(self, frame: Any, analysis: CameraAnalysis, pose: np.ndarray) -> None:
        self.camera_stamp_s = frame.stamp_s

    def on_handle(self, reading: Any) -> None:
        """The simulator draws the handler where it is."""

    def bev(self, pose: np.ndarray, t_s: float) -> FusedBev:
        return FusedBev(labels=self.backend.true_bev(pose, self.viewport_m), degraded=("oracle perception",),
                        pedestrians=(), handler=None)

    def walkable(self, pose: np.ndarray, viewport_m: float) -> np.ndarray:
        return self.backend.true_bev(pose, viewport_m) == Label.WALKABLE


def score_sim_run(backend: SimBackend, interventions: list[list[str]] | None = None) -> dict[str, Any]:
    """``episode_metrics`` of the run the backend simulated, plus how it ended."""
    gt = backend.ground_truth_map()
    scene = SceneGeometry(gt.grid, gt.origin_xy_m, gt.res_m, gt.obstacles, backend.env.cfg.geometry)
    trace = EpisodeTrace(dt_s=backend.config.physics_dt_s)
    for s in backend.truth:
        trace.add_sample(s.pose, s.handler_xy, scene.clearances(s.pose, s.handler_xy, s.peds), s.collisions,
                         scene.on_walkable(np.stack([s.pose[:2], s.handler_xy])), s.goal_reached)
    trace.command.extend(s.twist for s in backend.truth[1:])
    trace.interventions.extend(frozenset(Intervention(i) for i in step) for step in (interventions or []))
    return {"end": backend.end or "stopped", **episode_metrics(trace)}


def poses(backend: SimBackend) -> list[list[float]]:
    """[t_s, x, y, yaw] of the robot at every physics step (world frame)."""
    return [[round(s.t_s, 4), *(round(float(v), 4) for v in s.pose)] for s in backend.truth]


def _outcomes(episodes: list[dict[str, Any]]) -> str:
    """One character per episode: S success, G goal with a contact, x neither, ! error."""
    return "".join("!" if e.get("status") != "ok" else "S" if e.get("success") else "G" if e.get("goal_reached")
                   else "x" for e in sorted(episodes, key=lambda e: e["episode"]))


def sil_table(eval_report: dict[str, Any], guide_report: dict[str, Any]) -> str:
    """Markdown table, scenario by scenario: ``milo eval`` (the policy on the simulator's own BEV) beside
    ``milo guide`` (the same policy with perception in the loop on the sim backend), same seeds."""
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for e in guide_report["episodes"]:
        by_scenario.setdefault(e["scenario"], []).append(e)
    rows = ["| scenario | eval: success | guide: success | difference | eval episodes | guide episodes |",
            "| --- | --- | --- | --- | --- | --- |"]
    totals = {"eval": [], "guide": []}
    for name, res in eval_report["scenarios"].items():
        guide = by_scenario.get(name, [])
        ev = res["episodes"]
        se = sum(bool(e.get("success")) for e in ev) / len(ev) if ev else float("nan")
        sg = sum(bool(e.get("success")) for e in guide) / len(guide) if guide else float("nan")
        totals["eval"] += ev
        totals["guide"] += guide
        rows.append(f"| {name} | {se:.2f} | {sg:.2f} | {sg - se:+.2f} | `{_outcomes(ev)}` | `{_outcomes(guide)}` |")
    se = sum(bool(e.get("success")) for e in totals["eval"]) / max(len(totals["eval"]), 1)
    sg = sum(bool(e.get("success")) for e in totals["guide"]) / max(len(totals["guide"]), 1)
    rows.append(f"| **all** | **{se:.2f}** | **{sg:.2f}** | **{sg - se:+.2f}** | {len(totals['eval'])} | "
                f"{len(totals['guide'])} |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m milo.eval.sil EVAL.json GUIDE.json [--out FILE.md]``: the side-by-side table."""
    import argparse
    import json
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m milo.eval.sil", description=sil_table.__doc__)
    ap.add_argument("eval_json", help="milo eval --json output")
    ap.add_argument("guide_json", help="milo guide --json output (same scenarios, episodes and seed)")
    ap.add_argument("--out", default=None, help="write the table here (default: stdout)")
    args = ap.parse_args(argv)
    try:
        reports = [json.loads(Path(f).read_text()) for f in (args.eval_json, args.guide_json)]
        table = sil_table(*reports)
    except (OSError, ValueError, KeyError) as e:
        print(f"milo.eval.sil: cannot read the reports ({type(e).__name__}: {e})", file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).write_text(table)
    else:
        print(table, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
