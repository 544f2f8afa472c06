"""Perception stage times at one thread (numba and OpenCV, as the runtime runs each loop), each against
its version before the kernels (``bench/reference_perception.py``) on the same inputs in the same run:
``VoxelMap.update``, ``VoxelMap.occupancy`` + ``sort_occupancy``, ``ColourSeedSegmenter.segment`` and
``FloorGrid.update``, on a shipped scenario's synthetic sensors driven along its first path (LiDAR at
5 Hz, camera at 4 Hz, as ``milo perceive``). Also checks that both compute the same outputs.

    milo bench perception [--scenario demo_crossing] [--duration-s 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np
import reference_perception as ref
from _common import emit, provenance, summary

from milo.eval.perception import PerceptionEvalConfig, follower_for
from milo.perception.camera import PinholeCamera
from milo.perception.floor import IGNORE, FloorGrid
from milo.perception.objects import ClusterConfig, LidarObjects, sort_occupancy
from milo.perception.segmentation import ColourSeedSegmenter
from milo.perception.types import CameraFrame, LidarScan
from milo.perception.voxel import Occupancy, UpdateReport, VoxelMap
from milo.rates import RATES
from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario


@dataclass(frozen=True, kw_only=True)
class FloorInput:
    """One ``FloorGrid.update`` call's arguments."""

    mask: np.ndarray
    camera: PinholeCamera
    pose: np.ndarray
    stamp_s: float
    occluders_xy_m: np.ndarray


@dataclass(kw_only=True)
class Recording:
    """A scenario's sensor data along its drive, and the floor updates the pipeline would make."""

    sweeps: list[tuple[LidarScan, np.ndarray, np.ndarray]] = field(default_factory=list)
    """(scan, pose, twist) at the LiDAR rate."""
    frames: list[CameraFrame] = field(default_factory=list)
    """Camera frames at the camera rate."""
    floor: list[FloorInput] = field(default_factory=list)
    """One floor update per frame: its walkable mask (a detection-sized ``IGNORE`` box in every other
    frame), the pose, the latest occupancy's obstacle centroids and a ring around each LiDAR pedestrian."""


@dataclass(kw_only=True)
class LidarStep:
    """What the LiDAR half of the pipeline made of one sweep."""

    report: UpdateReport
    occupancy: Occupancy
    objects: LidarObjects
    state: dict[str, np.ndarray] | None
    """The map after the step (``map_state``), when asked for."""


def map_state(vm: VoxelMap | ref.VoxelMap) -> dict[str, np.ndarray]:
    """The occupied voxels in the map's order (which fixes the summation order of the occupancy) with
    their hits, point sums, last hits and dynamic flags, and the window's origin: copies of the
    private arrays of either version (the reference keeps dense grids, the map a compact list)."""
    if isinstance(vm, ref.VoxelMap):
        occ = vm._occ
        return {"voxel": occ.copy(), "hits": vm._count[occ], "sum": vm._sum[occ], "seen": vm._seen[occ],
                "dynamic": vm._dyn[occ], "origin": vm._origin.copy()}
    n = vm._n
    return {"voxel": vm._vox[:n].copy(), "hits": vm._count[:n].copy(), "sum": vm._sum[:n].copy(),
            "seen": vm._seen[:n].copy(), "dynamic": vm._dyn[:n].copy(), "origin": vm._origin.copy()}


def record(scenario: str, duration_s: float, seed: int = 0, camera: bool = True) -> Recording:
    """Drive ``scenario`` for ``duration_s`` as ``milo perceive`` does and keep every stage's inputs (the
    LiDAR's only, without ``camera``)."""
    world = load_scenario(scenario)
    sensors = SimSensors(world=world, seed=seed)
    follow = follower_for(world, PerceptionEvalConfig(seed=seed))
    lidar_dt, cam_dt = 1.0 / RATES.lidar_hz, 1.0 / RATES.camera_hz
    events = sorted({round(k * lidar_dt, 6) for k in range(1, int(duration_s / lidar_dt) + 1)}
                    | {round(k * cam_dt, 6) for k in range(1, int(duration_s / cam_dt) + 1)})
    out = Recording()
    vm, seg, cfg = VoxelMap(), ColourSeedSegmenter(), ClusterConfig()
    occ, objects = None, None
    ring = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    for t in events:
        pose, twist = follow.pose(t), follow.twist(t)
        if abs(t / lidar_dt - round(t / lidar_dt)) < 1e-6:
            scan = sensors.lidar(pose, t, twist)
            out.sweeps.append((scan, pose, twist))
            step = lidar_step(vm, sort_occupancy, scan, pose, twist, objects, cfg)
            occ, objects = step.occupancy, step.objects
        if camera and abs(t / cam_dt - round(t / cam_dt)) < 1e-6:
            frame = sensors.camera_frame(pose, t)
            out.frames.append(frame)
            mask = seg.segment(frame.image).mask.astype(np.uint8)
            if len(out.frames) % 2 == 0:
                mask[150:260, 380:520] = IGNORE
            occluders = np.zeros((0, 2))
            if occ is not None:
                people = [np.asarray(p.xy_m) + p.radius_m * np.column_stack([np.cos(ring), np.sin(ring)])
                          for p in objects.pedestrians]
                occluders = np.concatenate([occ.centroid_xy_m[occ.occupied].astype(np.float64), *people])
            out.floor.append(FloorInput(mask=mask, camera=frame.camera, pose=pose, stamp_s=t,
                                        occluders_xy_m=occluders))
    return out


def lidar_step(vm: VoxelMap | ref.VoxelMap, sort: Callable[..., LidarObjects], scan: LidarScan, pose: np.ndarray,
               twist: np.ndarray, previous: LidarObjects | None, config: ClusterConfig,
               times_ms: dict[str, list[float]] | None = None, keep_state: bool = False) -> LidarStep:
    """One sweep through the map, its occupancy and the cluster sorting, then the dynamic marks, as
    ``PerceptionPipeline.on_lidar`` does (tracks predicted at zero velocity)."""
    tracked = np.array([p.xy_m for p in previous.pedestrians]).reshape(-1, 2) if previous else None
    t0 = time.perf_counter()
    report = vm.update(scan, pose, twist)
    t1 = time.perf_counter()
    occ = vm.occupancy()
    objects = sort(occ, pose, vm.last_points(), np.asarray(scan.sensor_origin_m[:2]), config, tracked)
    t2 = time.perf_counter()
    vm.mark_dynamic(np.array([p.xy_m for p in objects.pedestrians]).reshape(-1, 2), config.pedestrian_radius_m + 0.15)
    vm.mark_dynamic_cells(objects.trail_cells)
    t3 = time.perf_counter()
    if times_ms is not None:
        for name, dt in (("update", t1 - t0), ("occupancy_sort", t2 - t1), ("marks", t3 - t2)):
            times_ms.setdefault(name, []).append(1e3 * dt)
    state = map_state(vm) if keep_state else None
    return LidarStep(report=report, occupancy=occ, objects=objects, state=state)


def run_lidar(vm: VoxelMap | ref.VoxelMap, sort: Callable[..., LidarObjects], rec: Recording,
              times_ms: dict[str, list[float]] | None = None, keep_state: bool = False) -> list[LidarStep]:
    """Every sweep of ``rec`` through ``lidar_step`` in order."""
    steps: list[LidarStep] = []
    cfg = ClusterConfig()
    for scan, pose, twist in rec.sweeps:
        steps.append(lidar_step(vm, sort, scan, pose, twist, steps[-1].objects if steps else None, cfg, times_ms,
                                keep_state))
    return steps


def run_segmentation(seg: ColourSeedSegmenter | ref.ColourSeedSegmenter, rec: Recording,
                     times_ms: list[float] | None = None) -> list[np.ndarray]:
    """Walkable masks of every frame of ``rec``."""
    masks = []
    for frame in rec.frames:
        t0 = time.perf_counter()
        masks.append(seg.segment(frame.image).mask)
        if times_ms is not None:
            times_ms.append(1e3 * (time.perf_counter() - t0))
    return masks


def run_floor(grid: FloorGrid | ref.FloorGrid, rec: Recording,
              times_ms: list[float] | None = None) -> list[tuple[int, np.ndarray]]:
    """Every floor update of ``rec`` in order: cells updated and a copy of the states after it."""
    out = []
    for f in rec.floor:
        t0 = time.perf_counter()
        n = grid.update(f.mask, f.camera, f.pose, f.stamp_s, f.occluders_xy_m)
        if times_ms is not None:
            times_ms.append(1e3 * (time.perf_counter() - t0))
        out.append((n, grid.state.copy()))
    return out


def same_objects(a: LidarObjects, b: LidarObjects) -> bool:
    """Whether two sortings of an occupancy are identical (walls, objects, pedestrians, trails)."""
    if not (np.array_equal(a.wall_bands, b.wall_bands) and np.array_equal(a.trail_cells, b.trail_cells)
            and len(a.objects) == len(b.objects) and a.pedestrians == b.pedestrians):
        return False
    scalar = ("shape", "center_xy_m", "yaw_rad", "half_size_m", "radius_m", "label", "top_m")
    return all(all(getattr(p, k) == getattr(q, k) for k in scalar) and np.array_equal(p.points_xy_m, q.points_xy_m)
               for p, q in zip(a.objects, b.objects, strict=True))


def same_occupancy(a: Occupancy, b: Occupancy) -> bool:
    """Whether two occupancies are identical, field by field."""
    arrays = ("occupied", "centroid_xy_m", "top_m", "last_seen_s", "hits")
    return (all(np.array_equal(getattr(a, k), getattr(b, k)) for k in arrays)
            and (a.origin_xy_m, a.res_m, a.stamp_s) == (b.origin_xy_m, b.res_m, b.stamp_s))


def same_lidar(a: list[LidarStep], b: list[LidarStep]) -> bool:
    """Whether two runs of ``run_lidar`` made the same reports, occupancies, objects (and map states)."""
    return len(a) == len(b) and all(
        p.report == q.report and same_occupancy(p.occupancy, q.occupancy) and same_objects(p.objects, q.objects)
        and (p.state is None or q.state is None or all(np.array_equal(p.state[k], q.state[k]) for k in p.state))
        for p, q in zip(a, b, strict=True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="demo_crossing")
    ap.add_argument("--duration-s", type=float, default=10.0, help="simulated seconds driven (50 sweeps, 40 frames)")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes over all sweeps and frames")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.repeats < 1 or args.duration_s < 0.5:
        ap.error("--repeats must be >= 1 and --duration-s >= 0.5")
    numba.set_num_threads(1)
    cv2.setNumThreads(1)

    rec = record(args.scenario, args.duration_s, args.seed)
    warm = Recording(sweeps=rec.sweeps[:2], frames=rec.frames[:1], floor=rec.floor[:1])
    for vm, sort, seg, grid in ((VoxelMap(), sort_occupancy, ColourSeedSegmenter(), FloorGrid()),
                                (ref.VoxelMap(), ref.sort_occupancy, ref.ColourSeedSegmenter(), ref.FloorGrid())):
        run_lidar(vm, sort, warm), run_segmentation(seg, warm), run_floor(grid, warm)  # kernels compiled or loaded
    new_t: dict[str, list[float]] = {"segment": [], "floor": []}
    ref_t: dict[str, list[float]] = {"segment": [], "floor": []}
    same: dict[str, bool] = {"lidar": True, "segment": True, "floor": True}
    for _ in range(args.repeats):
        # each stage over all its inputs in turn, shipped then reference, as the loops call them onboard
        new_l = run_lidar(VoxelMap(), sort_occupancy, rec, new_t)
        ref_l = run_lidar(ref.VoxelMap(), ref.sort_occupancy, rec, ref_t)
        new_m = run_segmentation(ColourSeedSegmenter(), rec, new_t["segment"])
        ref_m = run_segmentation(ref.ColourSeedSegmenter(), rec, ref_t["segment"])
        new_f = run_floor(FloorGrid(), rec, new_t["floor"])
        ref_f = run_floor(ref.FloorGrid(), rec, ref_t["floor"])
        same["lidar"] &= same_lidar(new_l, ref_l)
        same["segment"] &= all(np.array_equal(p, q) for p, q in zip(new_m, ref_m, strict=True))
        same["floor"] &= all(p[0] == q[0] and np.array_equal(p[1], q[1]) for p, q in zip(new_f, ref_f, strict=True))

    rate = {"update": RATES.lidar_hz, "occupancy_sort": RATES.lidar_hz, "marks": RATES.lidar_hz,
            "segment": RATES.camera_hz, "floor": RATES.camera_hz}
    metrics: dict[str, object] = {}
    per_sim_s = {"new": 0.0, "reference": 0.0}
    for stage, hz in rate.items():
        new, old = np.array(new_t[stage]), np.array(ref_t[stage])
        metrics[f"{stage}_ms"] = {"new": summary(new), "reference": summary(old),
                                  "speedup": float(np.median(old) / np.median(new))}
        per_sim_s["new"] += hz * float(np.median(new))
        per_sim_s["reference"] += hz * float(np.median(old))
    metrics["all_stages_ms_per_sim_s"] = {**per_sim_s, "speedup": per_sim_s["reference"] / per_sim_s["new"]}
    metrics["same_outputs"] = same
    metrics["points_per_sweep"] = summary(np.array([len(s[0].points_odom_m) for s in rec.sweeps], dtype=np.float64))
    emit({
        "benchmark": "perception",
        **provenance(),
        "config": {"scenario": args.scenario, "duration_s": args.duration_s, "repeats": args.repeats,
                   "seed": args.seed, "sweeps": len(rec.sweeps), "frames": len(rec.frames),
                   "image_px": list(rec.frames[0].image.shape[:2]), "numba_threads": numba.get_num_threads(),
                   "opencv_threads": cv2.getNumThreads(), "load_average_1min": os.getloadavg()[0]},
        "metrics": metrics,
    })


if __name__ == "__main__":
    main()
