"""Handle encoders -> the handler's 3-D position in the body frame and its circle in the BEV."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from milo.geometry import GO2, RobotGeometry, handle_to_handler_body
from milo.perception.errors import PerceptionInputError
from milo.perception.types import HandleReading


@dataclass(frozen=True, kw_only=True)
class HandleCalibration:
    """Encoder zero offsets and the range of physically possible readings."""

    azimuth_zero_rad: float = 0.0
    """Azimuth encoder reading with the handle straight ahead (subtracted from every reading)."""
    elevation_zero_rad: float = 0.0
    """Elevation encoder reading with the handle horizontal (subtracted from every reading)."""
    min_rear_azimuth_rad: float = math.radians(60.0)
    """The handle cannot point more forward than this from straight ahead (it would cross the body)."""
    elevation_range_rad: tuple[float, float] = (math.radians(-10.0), math.radians(80.0))
    """Elevations the joint allows."""
    length_tolerance_m: float = 0.02
    """Slack on the geometry's telescopic length range."""


@dataclass(frozen=True, kw_only=True)
class HandlerEstimate:
    """Where the handler is, from one handle reading."""

    tip_body_m: tuple[float, float, float]
    """Handle tip (the hand) in the body frame, metres."""
    xy_body_m: tuple[float, float]
    """The tip projected to the ground: the centre of the handler's BEV circle."""
    radius_m: float
    """Radius of the handler's BEV circle."""
    stamp_s: float
    """Time of the reading."""


def estimate_handler(reading: HandleReading, calibration: HandleCalibration | None = None,
                     geometry: RobotGeometry = GO2) -> HandlerEstimate:
    """Calibrated encoder angles and handle length -> handler position; raises ``PerceptionInputError``
    on a reading that is not finite or outside the joint's range, naming the offending value."""
    cal = calibration or HandleCalibration()
    values = {"azimuth_rad": reading.azimuth_rad, "elevation_rad": reading.elevation_rad, "length_m": reading.length_m}
    for name, v in values.items():
        if not math.isfinite(v):
            raise PerceptionInputError(f"handle reading at t={reading.stamp_s:.3f} s: {name} = {v!r} is not finite")
    az = math.remainder(reading.azimuth_rad - cal.azimuth_zero_rad, 2.0 * math.pi)
    el = reading.elevation_rad - cal.elevation_zero_rad
    lo, hi = geometry.handle_length_range_m
    tol = cal.length_tolerance_m
    if not lo - tol <= reading.length_m <= hi + tol:
        raise PerceptionInputError(
            f"handle reading at t={reading.stamp_s:.3f} s: length {reading.length_m:.3f} m outside [{lo}, {hi}] m")
    if abs(az) < cal.min_rear_azimuth_rad:
        raise PerceptionInputError(
            f"handle reading at t={reading.stamp_s:.3f} s: calibrated azimuth {az:.3f} rad points forward "
            f"(|azimuth| must be >= {cal.min_rear_azimuth_rad:.3f} rad); check the encoder zero offset")
    if not cal.elevation_range_rad[0] <= el <= cal.elevation_range_rad[1]:
        raise PerceptionInputError(
            f"handle reading at t={reading.stamp_s:.3f} s: calibrated elevation {el:.3f} rad outside "
            f"[{cal.elevation_range_rad[0]:.3f}, {cal.elevation_range_rad[1]:.3f}] rad")
    xy = handle_to_handler_body(az, el, reading.length_m, geometry)
    z = geometry.handle_mount_height_m + reading.length_m * math.sin(el)
    return HandlerEstimate(tip_body_m=(float(xy[0]), float(xy[1]), z), xy_body_m=(float(xy[0]), float(xy[1])),
                           radius_m=geometry.handler_radius_m, stamp_s=reading.stamp_s)


def handler_disc(estimate: HandlerEstimate) -> np.ndarray:
    """(1, 3) body-frame disc (x, y, radius) for painting into the BEV."""
    return np.array([[estimate.xy_body_m[0], estimate.xy_body_m[1], estimate.radius_m]])
