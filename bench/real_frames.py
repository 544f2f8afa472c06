"""Walkable segmentation on the Go2's real frames, their synthetic stand-ins and the synthetic camera: the
weight-free default before (``bench/reference_segmentation.py``, colour-only growth) and now
(``milo.perception.ground.GroundSeedSegmenter``), measured in the same run.

- real frames (``outdoor``, ``snow``) and stand-ins (``glass_corridor``, ``tiled_plaza``, ``gravel_path``):
  IoU against the reference mask (the paper's NanoSAM masks; the stand-ins' are derived from them);
  ``facing_wall``: the share of the frame called walkable (the right answer is 0);
- the synthetic camera (900 x 400): IoU against the ray-cast truth of frames at 0, 2 and 4 m along each
  shipped scenario's first path from its start;
- milliseconds per frame at one thread (real frames 362 x 152, synthetic 900 x 400), repeats interleaved;
- with ``--bev-duration-s S``: the fused BEV's walkable and wall+obstacle IoU against the simulator's (the
  summary of ``milo perceive``, weight-free stages, S seconds of each scenario) with either segmenter.

    milo bench real_frames [--repeats 5] [--scenarios NAME,...] [--bev-duration-s 10] [--picture PNG]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np
import reference_segmentation as ref
from _common import emit, provenance, summary

from milo.perception.ground import GroundSeedConfig, GroundSeedSegmenter
from milo.perception.real_frames import LabelledFrame, all_conditions
from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario

SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "src" / "milo" / "scenarios"


def score(mask: np.ndarray, frame: LabelledFrame) -> float:
    """IoU with the reference mask, or the walkable share where the reference has no walkable pixel."""
    if not frame.walkable.any():
        return float(mask.mean())
    return float((mask & frame.walkable).sum() / max((mask | frame.walkable).sum(), 1))


def synthetic_frames(name: str, along_m: tuple[float, ...] = (0.0, 2.0, 4.0)) -> list[LabelledFrame]:
    """Frames of scenario ``name`` at ``along_m`` along its first path from the point nearest its start, facing
    along the path, at t = 1 s (pedestrians where they are then), with their ray-cast truth."""
    world = load_scenario(name)
    sensors = SimSensors(world=world, seed=0)
    line = world.paths[0].centerline()
    seg = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))]
    s0 = seg[int(np.argmin(np.linalg.norm(line - np.asarray(world.start[:2]), axis=1)))]
    out = []
    for d in along_m:
        s = min(s0 + d, seg[-1] - 0.5)
        k = min(int(np.searchsorted(seg, s)), len(line) - 2)
        xy = line[k] + (s - seg[k]) * (line[k + 1] - line[k]) / max(seg[k + 1] - seg[k], 1e-9)
        heading = np.arctan2(*(line[k + 1] - line[k])[::-1])
        pose = np.array([xy[0], xy[1], heading])
        out.append(LabelledFrame(name=f"{name}@{d:g}m", image=sensors.camera_frame(pose, 1.0).image,
                                 walkable=sensors.walkable_truth(pose, 1.0), real=False,
                                 source="synthetic camera, ray-cast truth"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats over every frame, interleaved")
    ap.add_argument("--scenarios", default="", help="comma-separated scenario names (default: every shipped one)")
    ap.add_argument("--bev-duration-s", type=float, default=0.0, help="also score the fused BEV (0: skip)")
    ap.add_argument("--picture", type=Path, default=None,
                    help="write the conditions with the reference, old and new masks side by side here")
    args = ap.parse_args()
    cv2.setNumThreads(1)

    names = [n for n in args.scenarios.split(",") if n] or sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
    conditions = all_conditions()
    synthetic = [f for n in names for f in synthetic_frames(n)]
    # a fresh segmenter per frame: the frames are unrelated (a segmenter may remember the ground of its last ones)
    segmenters = {"old": ref.ColourSeedSegmenter, "new": GroundSeedSegmenter}
    for make in segmenters.values():  # warm-up: numba compilation
        make().segment(conditions[0].image)

    result: dict = {"benchmark": "real_frames", **provenance(),
                    "config": {"new": vars(GroundSeedConfig()), "old": vars(ref.ColourSeedConfig()),
                               "scenarios": names, "synthetic_frames": len(synthetic), "repeats": args.repeats,
                               "threads": 1}}
    rows = {}
    for f in conditions:
        rows[f.name] = {"real": f.real, "source": f.source,
                        "metric": "iou" if f.walkable.any() else "walkable_fraction",
                        **{k: round(score(make().segment(f.image).mask, f), 4) for k, make in segmenters.items()}}
    result["conditions"] = rows
    if args.picture is not None:
        write_picture(args.picture, conditions, segmenters)
    scored = [r for r in rows.values() if r["metric"] == "iou"]
    result["conditions_iou_min"] = {k: min(r[k] for r in scored) for k in segmenters}
    result["conditions_iou_mean"] = {k: round(float(np.mean([r[k] for r in scored])), 4) for k in segmenters}

    per_scenario: dict[str, dict[str, list[float]]] = {}
    for f in synthetic:
        entry = per_scenario.setdefault(f.name.split("@")[0], {k: [] for k in segmenters})
        for k, make in segmenters.items():
            entry[k].append(score(make().segment(f.image).mask, f))
    result["synthetic_iou_per_scenario"] = {n: {k: round(float(np.mean(v)), 4) for k, v in e.items()}
                                            for n, e in per_scenario.items()}
    every = {k: np.array([x for e in per_scenario.values() for x in e[k]]) for k in segmenters}
    result["synthetic_iou"] = {k: {"mean": round(float(v.mean()), 4), "min": round(float(v.min()), 4)}
                               for k, v in every.items()}

    times: dict[str, dict[str, list[float]]] = {k: {"real_ms": [], "synthetic_ms": []} for k in segmenters}
    for _ in range(args.repeats):
        for k, make in segmenters.items():
            for key, frames in (("real_ms", conditions), ("synthetic_ms", synthetic)):
                for f in frames:
                    seg = make()
                    t0 = time.perf_counter()
                    seg.segment(f.image)
                    times[k][key].append(1e3 * (time.perf_counter() - t0))
    result["time_per_frame_ms"] = {k: {key: summary(np.array(v)) for key, v in t.items()} for k, t in times.items()}
    if args.bev_duration_s > 0:
        result["bev"] = bev_scores(names, segmenters, args.bev_duration_s)
    emit(result)


def write_picture(path: Path, frames: list[LabelledFrame], segmenters: dict) -> None:
    """One row per condition: the frame, then the reference mask and each segmenter's (green = walkable, red =
    walkable only here, blue = missed here), each titled."""
    rows = []
    for f in frames:
        tiles = [(f.image.copy(), f"{f.name} ({'real' if f.real else 'stand-in'})")]
        masks = [("reference", f.walkable)] + [(k, make().segment(f.image).mask) for k, make in segmenters.items()]
        for label, mask in masks:
            tile = f.image.copy()
            tile[mask & f.walkable] = (0.45 * tile[mask & f.walkable] + (0, 140, 0)).astype(np.uint8)
            tile[mask & ~f.walkable] = (220, 40, 40)
            tile[~mask & f.walkable] = (40, 80, 230)
            tiles.append((tile, label if label == "reference" else f"{label}: {score(mask, f):.3f}"))
        for tile, title in tiles:
            cv2.putText(tile, title, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.hstack([t for t, _ in tiles]))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))


def bev_scores(names: list[str], segmenters: dict, duration_s: float) -> dict:
    """Per scenario and segmenter, the walkable and wall+obstacle IoU means of ``milo perceive``'s summary."""
    from milo.eval.perception import PerceptionEvalConfig, run_scenario
    from milo.perception.detection import HogPeopleDetector
    from milo.perception.pipeline import PerceptionPipeline

    out = {}
    for name in names:
        out[name] = {}
        for k, make in segmenters.items():
            pipe = PerceptionPipeline(segmenter=make(), detector=HogPeopleDetector())
            s = run_scenario(load_scenario(name), pipe, PerceptionEvalConfig(duration_s=duration_s))["summary"]
            out[name][k] = {m: s[m] for m in ("iou_walkable_mean", "iou_walls_obstacles_mean")}
    return out


if __name__ == "__main__":
    main()
