"""Sensor messages the perception stages consume, shared by every robot backend (SI units).

Each message has ``validated()``, which whoever takes a message in calls before using it: it
returns the message (a LiDAR scan without its unusable points) or raises ``PerceptionInputError``
with one line that names the message, its stamp, the field and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, get_args

import numpy as np

from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError
from milo.spec import DpadButton

MAX_LIDAR_POINTS = 2_000_000
"""Most points one sweep may hold (a 128-beam spinning LiDAR gives ~260 k, the Go2's L1 ~21 k a second)."""
MAX_LIDAR_RANGE_M = 200.0
"""Returns farther than this from the sensor on any axis are dropped with the non-finite ones (the
Go2's L1 reaches 30 m; a driver's garbage value of 1e30 would overflow the map's indices)."""
STAMP_TOLERANCE_S = 1e-3
"""A point may be stamped this much after its sweep (float32 rounding of the drivers' offsets)."""


def _real(value: Any) -> float | None:
    """``value`` as a finite float, or None for anything else (bools, strings, nan, inf)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        return None
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        return None
    return number if math.isfinite(number) else None


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _stamp(what: str, value: Any) -> float:
    stamp = _real(value)
    if stamp is None:
        raise PerceptionInputError(f"{what}: stamp_s = {_shown(value)}: expected a finite time in seconds")
    return stamp


def _reals(what: str, name: str, values: Any, n: int, meaning: str) -> tuple[float, ...]:
    """``n`` finite numbers, or ``PerceptionInputError`` naming the field and the first bad value."""
    items = tuple(values) if isinstance(values, tuple | list | np.ndarray) else None
    if items is None or len(items) != n:
        raise PerceptionInputError(f"{what}: {name} = {_shown(values)}: expected {n} finite numbers ({meaning})")
    out = tuple(_real(v) for v in items)
    for k, v in enumerate(out):
        if v is None:
            raise PerceptionInputError(f"{what}: {name}[{k}] = {_shown(items[k])} is not finite: expected {n} finite "
                                       f"numbers ({meaning})")
    return out  # type: ignore[return-value]


def _array(what: str, name: str, value: Any) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise PerceptionInputError(f"{what}: {name} has dtype {a.dtype}: expected real numbers")
    return a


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
        """The scan without its non-finite points and those beyond ``MAX_LIDAR_RANGE_M``, or
        ``PerceptionInputError`` for a malformed one: a non-finite stamp or sensor origin, points
        not (N, 3) real numbers, more than ``MAX_LIDAR_POINTS``, ``point_dt_s`` not one per point,
        or a point measured after the sweep's stamp (out of order)."""
        stamp = _stamp("lidar scan", self.stamp_s)
        what = f"lidar scan at t={stamp:.3f} s"
        p = _array(what, "points_odom_m", self.points_odom_m)
        if p.ndim != 2 or p.shape[1] != 3:
            raise PerceptionInputError(f"{what}: expected (N, 3) points, got {p.shape}")
        if len(p) > MAX_LIDAR_POINTS:
            raise PerceptionInputError(f"{what}: {len(p):,} points: expected at most {MAX_LIDAR_POINTS:,} a sweep")
        dt = _array(what, "point_dt_s", self.point_dt_s)
        if dt.shape != (len(p),):
            raise PerceptionInputError(f"{what}: point_dt_s has shape {dt.shape}, expected ({len(p)},)")
        origin = _reals(what, "sensor_origin_m", self.sensor_origin_m, 3, "x, y, z in odom, m")
        late = np.isfinite(dt) & (dt > STAMP_TOLERANCE_S)
        if late.any():
            raise PerceptionInputError(f"{what}: {int(late.sum())} points with point_dt_s up to "
                                       f"{float(dt[late].max()):.3f} s after the stamp: expected offsets <= 0 "
                                       "(out of order)")
        with np.errstate(invalid="ignore", over="ignore"):
            near = (np.abs(p.astype(np.float64) - np.asarray(origin)) <= MAX_LIDAR_RANGE_M).all(axis=1)
        keep = near & np.isfinite(dt)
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

    def validated(self) -> CameraFrame:
        """The frame itself, or ``PerceptionInputError`` for a non-finite stamp, a camera that is not a
        ``PinholeCamera`` or an image that is not its (H, W, 3) uint8 frame."""
        stamp = _stamp("camera frame", self.stamp_s)
        if not isinstance(self.camera, PinholeCamera):
            raise PerceptionInputError(f"camera frame at t={stamp:.3f} s: camera is a {type(self.camera).__name__}: "
                                       "expected a PinholeCamera")
        try:
            self.camera.check_image(self.image)
        except PerceptionInputError as e:
            raise PerceptionInputError(f"{e} (at t={stamp:.3f} s)") from None
        return self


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

    def validated(self) -> HandleReading:
        """The reading itself, or ``PerceptionInputError`` naming the first value that is not a finite
        number (the joint's ranges are the calibration's, ``milo.perception.handle.estimate_handler``)."""
        stamp = _stamp("handle reading", self.stamp_s)
        _reals(f"handle reading at t={stamp:.3f} s", "(azimuth_rad, elevation_rad, length_m)",
               (self.azimuth_rad, self.elevation_rad, self.length_m), 3, "encoder angles in rad, length in m")
        if self.length_m <= 0:
            raise PerceptionInputError(f"handle reading at t={stamp:.3f} s: length_m = {_shown(self.length_m)}: "
                                       "expected a positive length")
        return self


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
        """The message itself, or ``PerceptionInputError`` naming the first value that is missing or
        not a finite number."""
        stamp = _stamp("odometry", self.stamp_s)
        what = f"odometry at t={stamp:.3f} s"
        _reals(what, "pose", self.pose, 3, "x_m, y_m, yaw_rad")
        _reals(what, "twist", self.twist, 3, "forward_mps, lateral_mps, yaw_radps")
        return self


@dataclass(frozen=True, kw_only=True)
class DpadPress:
    """One press of the handle's 5-way D-pad."""

    button: DpadButton
    """center | up | down | left | right."""
    stamp_s: float
    """Press time (backend clock)."""

    def validated(self) -> DpadPress:
        """The press itself, or ``PerceptionInputError`` for a non-finite stamp or an unknown button."""
        stamp = _stamp("d-pad press", self.stamp_s)
        buttons = get_args(DpadButton)
        if not isinstance(self.button, str) or self.button not in buttons:
            raise PerceptionInputError(f"d-pad press at t={stamp:.3f} s: button {_shown(self.button)}: expected one of "
                                       f"{list(buttons)}")
        return self
