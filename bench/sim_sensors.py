"""Synthetic sensor cost: ``SimSensors.camera_frame`` (900 x 400) and ``SimSensors.lidar`` (720 x 64
rays) along a scenario's drive, against the per-ray implementation they replaced
(``bench/reference_sim_sensors.py``), measured in the same run, repeats interleaved.

    milo bench sim_sensors [--scenario demo_crossing] [--frames 20] [--repeats 5] [--reference-frames 4]
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np
from _common import emit, provenance, summary
from reference_sim_sensors import ReferenceSimSensors

from milo.eval.perception import PerceptionEvalConfig, follower_for
from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario


def timed_ms(fn, calls: list) -> list[float]:
    """Milliseconds of ``fn(*args)`` for each argument tuple in ``calls``."""
    out = []
    for args in calls:
        t0 = time.perf_counter()
        fn(*args)
        out.append(1e3 * (time.perf_counter() - t0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="demo_crossing")
    ap.add_argument("--frames", type=int, default=20, help="camera frames and LiDAR sweeps per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reference-frames", type=int, default=4, help="of each, by the reference, per repeat")
    args = ap.parse_args()

    world = load_scenario(args.scenario)
    sensors = SimSensors(world=world, seed=0)
    follow = follower_for(world, PerceptionEvalConfig())
    times = [2.0 + 0.25 * k for k in range(args.frames)]
    cam_calls = [(follow.pose(t), t) for t in times]
    lidar_calls = [(follow.pose(t), t, follow.twist(t)) for t in times]
    reference = ReferenceSimSensors(sensors)
    ref_cam_calls = cam_calls[:args.reference_frames]
    ref_lidar_calls = lidar_calls[:args.reference_frames]
    timed_ms(sensors.camera_frame, cam_calls[:1])  # warm-up: JIT compilation, raster, noise table
    timed_ms(sensors.lidar, lidar_calls[:1])
    timed_ms(reference.camera_frame, ref_cam_calls[:1])
    timed_ms(reference.lidar, ref_lidar_calls[:1])

    camera, lidar, ref_camera, ref_lidar = [], [], [], []
    for _ in range(args.repeats):
        camera += timed_ms(sensors.camera_frame, cam_calls)
        lidar += timed_ms(sensors.lidar, lidar_calls)
        ref_camera += timed_ms(reference.camera_frame, ref_cam_calls)
        ref_lidar += timed_ms(reference.lidar, ref_lidar_calls)
    points = np.array([len(sensors.lidar(*c).points_odom_m) for c in lidar_calls], dtype=np.float64)
    cam, lid, rcam, rlid = (np.array(v) for v in (camera, lidar, ref_camera, ref_lidar))
    h, w = sensors.camera.shape
    emit({
        "benchmark": "sim_sensors",
        **provenance(),
        "config": {"scenario": world.name, "frames": args.frames, "repeats": args.repeats,
                   "reference_frames": args.reference_frames, "camera_px": [w, h],
                   "lidar_rays_per_sweep": sensors.lidar_config.azimuth_steps * sensors.lidar_config.rings,
                   "camera_column_step_rad": sensors.scene.camera_column_step_rad,
                   "numba_threads": numba.get_num_threads()},
        "metrics": {
            "camera_frame_ms": summary(cam),
            "lidar_sweep_ms": summary(lid),
            "reference_camera_frame_ms": summary(rcam),
            "reference_lidar_sweep_ms": summary(rlid),
            "camera_speedup_vs_reference": float(np.median(rcam) / np.median(cam)),
            "lidar_speedup_vs_reference": float(np.median(rlid) / np.median(lid)),
            "lidar_points_per_sweep": summary(points),
            "meets_camera_30_ms": bool(np.median(cam) <= 30.0),
        },
    })


if __name__ == "__main__":
    main()
