"""LiDAR voxel map update time: synthetic Go2 sweeps of a scenario (>= 30 k points each) folded into
``milo.perception.voxel.VoxelMap`` (deskew, bin, add, free-space carving, ageing), against a plain
Python-dict voxel map measured in the same run as the reference.

    milo bench voxel [--scenario demo_crossing] [--scans 25] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import emit, provenance, summary

from milo.eval.perception import PerceptionEvalConfig, follower_for
from milo.perception.voxel import VoxelMap, VoxelMapConfig, motion_correct
from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario


def dict_reference(scans: list, poses: list, twists: list, voxel_m: float) -> float:
    """Seconds per sweep of a dict voxel map (count and point sum per voxel) with the same deskewing."""
    store: dict[tuple[int, int, int], list[float]] = {}
    t0 = time.perf_counter()
    for scan, pose, twist in zip(scans, poses, twists, strict=True):
        pts = motion_correct(scan.points_odom_m, scan.point_dt_s, pose, twist)
        for key, p in zip(map(tuple, np.floor(pts / voxel_m).astype(np.int64).tolist()), pts.tolist(), strict=True):
            v = store.get(key)
            if v is None:
                store[key] = [1.0, *p]
            else:
                v[0] += 1.0
                v[1] += p[0]
                v[2] += p[1]
                v[3] += p[2]
    return (time.perf_counter() - t0) / len(scans)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="demo_crossing")
    ap.add_argument("--scans", type=int, default=25, help="sweeps per repeat (5 Hz: 25 = 5 s of driving)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference-scans", type=int, default=5)
    args = ap.parse_args()

    world = load_scenario(args.scenario)
    sensors = SimSensors(world=world, seed=0)
    follow = follower_for(world, PerceptionEvalConfig())
    times = [0.2 * (k + 1) for k in range(args.scans)]
    poses = [follow.pose(t) for t in times]
    twists = [follow.twist(t) for t in times]
    scans = [sensors.lidar(p, t, w) for p, t, w in zip(poses, times, twists, strict=True)]
    points = np.array([len(s.points_odom_m) for s in scans])

    update_ms, occupancy_ms = [], []
    cfg = VoxelMapConfig()
    VoxelMap(cfg).update(scans[0], poses[0], twists[0])  # warm-up
    for _ in range(args.repeats):
        vm = VoxelMap(cfg)
        for scan, pose, twist in zip(scans, poses, twists, strict=True):
            t0 = time.perf_counter()
            vm.update(scan, pose, twist)
            t1 = time.perf_counter()
            vm.occupancy()
            t2 = time.perf_counter()
            update_ms.append(1e3 * (t1 - t0))
            occupancy_ms.append(1e3 * (t2 - t1))
    n_ref = min(args.reference_scans, len(scans))
    ref_ms = 1e3 * dict_reference(scans[:n_ref], poses[:n_ref], twists[:n_ref], cfg.voxel_m)
    update = np.array(update_ms)
    emit({
        "benchmark": "voxel",
        **provenance(),
        "config": {"scenario": world.name, "scans": args.scans, "repeats": args.repeats, "voxel_m": cfg.voxel_m,
                   "window_xy_m": cfg.window_xy_m, "lidar_rays_per_sweep": sensors.lidar_config.azimuth_steps
                   * sensors.lidar_config.rings},
        "metrics": {
            "points_per_update": summary(points.astype(np.float64)),
            "update_ms": summary(update),
            "occupancy_ms": summary(np.array(occupancy_ms)),
            "update_points_per_s": float(np.median(points) / (np.median(update) / 1e3)),
            "dict_reference_update_ms": ref_ms,
            "speedup_vs_dict_reference": float(ref_ms / np.median(update)),
            "meets_30k_points_in_20_ms": bool(np.median(points) >= 30_000 and np.median(update) <= 20.0),
        },
    })


if __name__ == "__main__":
    main()
