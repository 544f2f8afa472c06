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


def _rate(episodes: list[dict[str, Any]]) -> float:
    return sum(bool(e.get("success")) for e in episodes) / len(episodes) if episodes else float("nan")


def sil_table(eval_report: dict[str, Any], guide_reports: dict[str, dict[str, Any]]) -> str:
    """Markdown table, scenario by scenario: ``milo eval`` (the policy on the simulator's own BEV) beside
    each ``milo guide`` report (``label -> report``: e.g. the same policy with perception in the loop, or
    with ``--perception oracle``), same seeds, with the per-episode outcomes."""
    guides = {label: {} for label in guide_reports}
    for label, report in guide_reports.items():
        for e in report["episodes"]:
            guides[label].setdefault(e["scenario"], []).append(e)
    head = ["scenario", "eval"] + [f"guide, {label}" for label in guides] + ["eval episodes"] + \
        [f"{label} episodes" for label in guides]
    rows = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    totals: dict[str, list[dict[str, Any]]] = {"eval": [], **{label: [] for label in guides}}
    for name, res in eval_report["scenarios"].items():
        ev = res["episodes"]
        totals["eval"] += ev
        cells = [name, f"{_rate(ev):.2f}"]
        outcomes = [f"`{_outcomes(ev)}`"]
        for label, by in guides.items():
            g = by.get(name, [])
            totals[label] += g
            cells.append(f"{_rate(g):.2f} ({_rate(g) - _rate(ev):+.2f})")
            outcomes.append(f"`{_outcomes(g)}`")
        rows.append("| " + " | ".join(cells + outcomes) + " |")
    se = _rate(totals["eval"])
    cells = ["**all**", f"**{se:.2f}**"] + [f"**{_rate(totals[label]):.2f} ({_rate(totals[label]) - se:+.2f})**"
                                           for label in guides]
    rows.append("| " + " | ".join(cells + [str(len(totals["eval"]))] + [str(len(totals[label])) for label in guides])
                + " |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m milo.eval.sil EVAL.json LABEL=GUIDE.json ... [--out FILE.md]``: the side-by-side table."""
    import argparse
    import json
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m milo.eval.sil", description=sil_table.__doc__)
    ap.add_argument("eval_json", help="milo eval --json output")
    ap.add_argument("guide_json", nargs="+", help="LABEL=FILE: milo guide --json outputs (same scenarios, episodes "
                                                  "and seed), e.g. perception=out/guide.json")
    ap.add_argument("--out", default=None, help="write the table here (default: stdout)")
    args = ap.parse_args(argv)
    try:
        guides = {}
        for item in args.guide_json:
            label, _, path = item.rpartition("=")
            guides[label or Path(path).stem] = json.loads(Path(path).read_text())
        table = sil_table(json.loads(Path(args.eval_json).read_text()), guides)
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
