"""A realistic onboard stream for the recorder: LiDAR 5 Hz x 32k points, camera 4 Hz 900 x 400, odometry
and handle 18 Hz, BEV 4 Hz, commands 10 Hz, a state change and an event each second.

Run as a script (``python realistic_stream.py OUT.mcap DURATION_S``) it records the stream in real
time and prints each stamp once it has been handed to the recorder: the SIGKILL test kills it mid-run.
"""

from __future__ import annotations

import heapq
import math
import sys
import time
from collections.abc import Iterator

import numpy as np

from milo.perception.camera import PinholeCamera
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry
from milo.runtime.record import Recorder
from milo.spec import BEV_SIZE_PX, Label

RATES_HZ = {"lidar": 5.0, "camera": 4.0, "odometry": 18.0, "handle": 18.0, "bev": 4.0, "command": 10.0,
            "state": 1.0, "event": 1.0}
LIDAR_POINTS = 32_000
CAMERA = PinholeCamera()


def schedule(duration_s: float) -> Iterator[tuple[float, str, int]]:
    """(stamp, stream, index) of every message before ``duration_s``, in stamp order."""
    def stream(name: str, hz: float) -> Iterator[tuple[float, str, int]]:
        for k in range(math.floor(duration_s * hz) + 1):
            if k / hz < duration_s:
                yield k / hz, name, k
    return heapq.merge(*(stream(n, hz) for n, hz in RATES_HZ.items()))


class Stream:
    """Messages with sensor-like content (noisy float32 points, a textured noisy image)."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.rng = rng
        az = rng.uniform(-math.pi, math.pi, LIDAR_POINTS)
        el = rng.uniform(-0.6, 0.6, LIDAR_POINTS)
        self.dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
        self.point_dt_s = np.sort(rng.uniform(-0.2, 0.0, LIDAR_POINTS)).astype(np.float32)
        h, w = CAMERA.shape
        v, u = np.mgrid[0:h, 0:w]
        base = np.stack([90 + 60 * np.sin(u / 37.0), 100 + 40 * np.cos(v / 23.0), 120 + 0.1 * u], axis=-1)
        self.images = [np.clip(base + rng.normal(0, 3.0, base.shape) + 20 * k, 0, 255).astype(np.uint8)
                       for k in range(4)]
        self.labels = np.full((BEV_SIZE_PX, BEV_SIZE_PX), int(Label.WALKABLE), np.uint8)
        self.labels[:, :30] = Label.WALL
        self.labels[95:105, 90:110] = Label.ROBOT

    def lidar(self, t_s: float) -> LidarScan:
        ranges = self.rng.uniform(0.3, 10.0, LIDAR_POINTS)[:, None]
        origin = (0.9 * t_s, 0.0, 0.3)
        pts = (np.asarray(origin) + ranges * self.dirs).astype(np.float32)
        return LidarScan(points_odom_m=pts, point_dt_s=self.point_dt_s, stamp_s=t_s, sensor_origin_m=origin)

    def emit(self, rec: Recorder, t_s: float, stream: str, k: int) -> None:
        """Hand message ``k`` of ``stream`` to the recorder."""
        if stream == "lidar":
            rec.lidar(self.lidar(t_s))
        elif stream == "camera":
            rec.camera(CameraFrame(image=self.images[k % len(self.images)], camera=CAMERA, stamp_s=t_s))
        elif stream == "odometry":
            pose = (0.9 * t_s, 0.01 * k, 0.02 * math.sin(t_s))
            rec.odometry(Odometry(pose=pose, twist=(0.9, 0.0, 0.01), stamp_s=t_s))
        elif stream == "handle":
            rec.handle(HandleReading(azimuth_rad=-2.4, elevation_rad=0.6, length_m=1.0, stamp_s=t_s))
        elif stream == "bev":
            rec.bev(t_s, np.roll(self.labels, k, axis=0), ())
        elif stream == "command":
            rec.command(t_s, (0.2, 0.1, 0.05), (0.2, 0.0, 0.05), ["lateral clipped"])
        elif stream == "state":
            rec.state(t_s, {"mode": "walking", "speed_mps": 0.9, "turn": "none"})
            rec.dpad(DpadPress(button="up", stamp_s=t_s))
        elif stream == "event":
            rec.event(t_s, f"second {k}")


def record_real_time(path: str, duration_s: float, *, announce: bool = False) -> None:
    """Record the stream in real time into ``path``; print each stamp once handed over if ``announce``."""
    stream = Stream()
    with Recorder(path) as rec:
        rec.config({"backend": {"backend": "test"}, "starts_paused": True})
        t0 = time.monotonic()
        for t_s, name, k in schedule(duration_s):
            dt = t0 + t_s - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            stream.emit(rec, t_s, name, k)
            if announce:
                print(f"{name} {t_s!r}", flush=True)


if __name__ == "__main__":
    record_real_time(sys.argv[1], float(sys.argv[2]), announce=True)
