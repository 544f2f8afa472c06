"""Sensor messages the perception stages consume, shared by every robot backend (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError
from milo.world.model import DpadButton


@dataclass(frozen=True, kw_only=True)
class LidarScan:
    """One LiDAR sweep in the ``odom`` frame, as the driver reports it.

    Drivers place every point with the pose at ``stamp_s`` although the sweep took
    ``sweep_s``; ``point_dt_s`` says when each point was really measured, so the voxel map can
    undo that motion distortion.
    """

    points_odom_m: np.ndarray
    """(N, 3) float32 points x, y, z in the odom frame."""
    point_dt_s: np.ndarray
    """(N,) float32 measurement time of each point relative to ``stamp_s`` (<= 0)."""
    stamp_s: float
    """Time of the sweep's end, when the reporting pose was taken."""
    sensor_origin_m: tuple[float, float, float]
    """LiDAR optical centre in odom at ``stamp_s``, for the map's visibility (free-space) checks."""

    def validated(self) -> LidarScan:
        """Return the scan with non-finite points dropped; raise if it is malformed."""
        p = np.asarray(self.points_odom_m)
        if p.ndim != 2 or p.shape[1] != 3:
            raise PerceptionInputError(f"lidar scan at t={self.stamp_s:.3f} s: expected (N, 3) points, got {p.shape}")
        dt = np.asarray(self.point_dt_s)
        if dt.shape != (len(p),):
            raise PerceptionInputError(
                f"lidar scan at t={self.stamp_s:.3f} s: point_dt_s has shape {dt.shape}, expected ({len(p)},)"
            )
        if not np.isfinite(self.stamp_s):
            raise PerceptionInputError(f"lidar scan: stamp {self.stamp_s!r} is not finite")
        keep = np.isfinite(p).all(axis=1) & np.isfinite(dt)
        if keep.all():
            return self
        return LidarScan(points_odom_m=p[keep], point_dt_s=dt[keep], stamp_s=self.stamp_s,
                         sensor_origin_m=self.sensor_origin_m)


@dataclass(frozen=True, kw_only=True)
class CameraFrame:
    """One rectified RGB frame with the camera that took it."""

    image: np.ndarray
    """(H, W, 3) uint8 RGB."""
    camera: PinholeCamera
    """Intrinsics and extrinsics of the rectified image."""
    stamp_s: float
    """Capture time."""


@dataclass(frozen=True, kw_only=True)
class HandleReading:
    """Raw handle encoders and the telescopic length, as read at ``stamp_s``."""

    azimuth_rad: float
    """Azimuth encoder angle (0 = handle straight ahead, pi = straight back, negative = right)."""
    elevation_rad: float
    """Elevation encoder angle above horizontal."""
    length_m: float
    """Handle length set on the telescopic tube."""
    stamp_s: float
    """Read time."""


@dataclass(frozen=True, kw_only=True)
class Odometry:
    """The robot's planar pose in ``odom`` and its body-frame twist, as the backend reports them."""

    pose: tuple[float, float, float]
    """x_m, y_m, yaw_rad in the odom frame."""
    twist: tuple[float, float, float]
    """Body-frame forward_mps, lateral_mps, yaw_radps."""
    stamp_s: float
    """Measurement time (backend clock)."""

    def validated(self) -> Odometry:
        """The message itself, or ``PerceptionInputError`` naming the first non-finite value."""
        for name, values in (("pose", self.pose), ("twist", self.twist), ("stamp_s", (self.stamp_s,))):
            for k, v in enumerate(values):
                if not math.isfinite(v):
                    raise PerceptionInputError(f"odometry at t={self.stamp_s!r} s: {name}[{k}] = {v!r} is not finite")
        return self


@dataclass(frozen=True, kw_only=True)
class DpadPress:
    """One press of the handle's 5-way D-pad."""

    button: DpadButton
    """center | up | down | left | right."""
    stamp_s: float
    """Press time (backend clock)."""
