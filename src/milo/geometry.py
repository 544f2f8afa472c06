"""Robot and handler geometry, velocity limits and frame transforms: the one place they live.

Frames follow ROS REP 103: body x forward, y left, z up, yaw counter-clockwise positive.
Poses are (x_m, y_m, yaw_rad) in the ``odom`` world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class RobotGeometry:
    """Go2 body, handle and handler dimensions (defaults from the paper and DESIGN.md)."""

    length_m: float = 0.70
    """Footprint length along body x."""
    width_m: float = 0.31
    """Footprint width along body y."""
    handler_radius_m: float = 0.25
    """The handler is a circle of this radius on the ground."""
    handle_mount_xy_m: tuple[float, float] = (-0.10, 0.0)
    """Body-frame position of the 2-DoF handle joint, projected to the ground."""
    handle_mount_height_m: float = 0.40
    """Height of the handle joint above the ground."""
    handle_length_range_m: tuple[float, float] = (0.8, 1.2)
    """Telescopic handle length range."""

    @property
    def half_length_m(self) -> float:
        return 0.5 * self.length_m

    @property
    def half_width_m(self) -> float:
        return 0.5 * self.width_m


@dataclass(frozen=True, kw_only=True)
class VelocityLimits:
    """Commanded velocity envelope of the Go2 as used by the policy's action scaling."""

    target_forward_mps: float = 0.9
    """Default walking speed; the policy's forward action is added to it."""
    forward_action_scale_mps: float = 0.5
    """Forward speed change per unit of the forward action (so speed is 0.4..1.4 m/s at 0.9)."""
    max_lateral_mps: float = 1.5
    max_yaw_radps: float = 0.5


@dataclass(frozen=True, kw_only=True)
class Go2Dynamics:
    """How fast the Go2's body follows a velocity command (the simulated robot's actuator).

    Not measured on a robot here: a walking Go2 reaches a 1 m/s command in about half a second and
    stops from it in about a third, which these limits give; the real robot applies its own ramp.
    """

    max_accel_mps2: float = 2.0
    """Largest change of the forward and of the lateral speed per second, speeding up."""
    max_decel_mps2: float = 3.0
    """Largest change per second when a speed shrinks toward zero (stopping)."""
    max_yaw_accel_radps2: float = 4.0
    """Largest change of the yaw rate per second."""
    command_hold_s: float = 1.0
    """The robot keeps executing the last Move request this long, then stops on its own."""


GO2 = RobotGeometry()
"""Default geometry: a Go2 Air/Pro with the Milo handle."""

LIMITS = VelocityLimits()
"""Default velocity limits."""

GO2_DYNAMICS = Go2Dynamics()
"""Default acceleration limits and command hold of the simulated Go2."""


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def rot2(yaw_rad: float) -> np.ndarray:
    """2-D rotation matrix taking body-frame vectors to the world frame."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def bezier(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` samples, evenly spaced in the curve parameter, of the Bezier curve with control
    ``points`` (K, 2), any degree (scenario paths, generated roads, the costmap's candidates)."""
    p = np.asarray(points, dtype=np.float64)
    k = len(p) - 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    coeff = np.array([math.comb(k, i) for i in range(k + 1)], dtype=np.float64)
    basis = coeff * t ** np.arange(k + 1) * (1.0 - t) ** (k - np.arange(k + 1))
    return basis @ p


def body_to_world(pose: np.ndarray, xy_body: np.ndarray) -> np.ndarray:
    """Body-frame points -> world frame: (..., 2) points of one pose (x, y, yaw), or, for poses
    (..., 3), points (..., 2) broadcast against them (each point in its own pose's frame).

    The one 2-D rotation of the project; a vector (a velocity) rotates with a pose at the origin.
    """
    pose = np.asarray(pose, dtype=np.float64)
    xy = np.asarray(xy_body, dtype=np.float64)
    if pose.ndim == 1:
        return xy @ rot2(pose[2]).T + pose[:2]
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([pose[..., 0] + c * xy[..., 0] - s * xy[..., 1],
                     pose[..., 1] + s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def world_to_body(pose: np.ndarray, xy_world: np.ndarray) -> np.ndarray:
    """Inverse of ``body_to_world``: world-frame points (..., 2) -> the body frame of one pose, or of
    poses (..., 3) broadcast against them."""
    pose = np.asarray(pose, dtype=np.float64)
    xy = np.asarray(xy_world, dtype=np.float64)
    if pose.ndim == 1:
        return (xy - pose[:2]) @ rot2(pose[2])
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    dx, dy = xy[..., 0] - pose[..., 0], xy[..., 1] - pose[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def handle_to_handler_body(
    azimuth_rad: np.ndarray | float,
    elevation_rad: np.ndarray | float,
    length_m: np.ndarray | float,
    geometry: RobotGeometry = GO2,
) -> np.ndarray:
    """Handle angles and length -> handler (x, y) in the body frame: the tip projected to the ground.

    ``azimuth_rad`` is the handle's heading in the body frame (0 = straight ahead, pi = straight
    back, negative = to the right), ``elevation_rad`` its angle above horizontal.
    """
    reach = np.asarray(length_m) * np.cos(elevation_rad)
    mx, my = geometry.handle_mount_xy_m
    return np.stack([mx + reach * np.cos(azimuth_rad), my + reach * np.sin(azimuth_rad)], axis=-1)


def handler_to_handle_angles(
    xy_body_m: np.ndarray, length_m: float, geometry: RobotGeometry = GO2
) -> tuple[float, float]:
    """Inverse of ``handle_to_handler_body``: the (azimuth_rad, elevation_rad) that put the tip of a
    handle of ``length_m`` above the body-frame ground point ``xy_body_m`` (as the encoders read them).

    Raises ``ValueError`` when the point is farther from the joint than the handle reaches.
    """
    mx, my = geometry.handle_mount_xy_m
    dx, dy = float(xy_body_m[0]) - mx, float(xy_body_m[1]) - my
    reach = math.hypot(dx, dy)
    if reach > length_m * (1.0 + 1e-9):
        raise ValueError(f"handler at ({xy_body_m[0]:.3f}, {xy_body_m[1]:.3f}) m is {reach:.3f} m from the handle "
                         f"joint, beyond the {length_m:.3f} m handle")
    return math.atan2(dy, dx), math.acos(min(reach / length_m, 1.0))


def action_to_twist(actions: np.ndarray, speed_mps: np.ndarray | float,
                    limits: VelocityLimits = LIMITS) -> np.ndarray:
    """Normalised policy actions (N, ..., 3) -> body twists (vx m/s, vy m/s, wz rad/s).

    The policy's scaling (paper): forward = target speed + action x scale, lateral and yaw =
    action x their limits; the whole twist is then scaled by ``speed_mps`` (N,) over the target
    speed, so the D-pad's speed request slows every motion alike.
    """
    actions = np.asarray(actions, dtype=np.float64)
    speed = np.asarray(speed_mps, dtype=np.float64)
    scale = (speed / limits.target_forward_mps).reshape(speed.shape + (1,) * (actions.ndim - speed.ndim))
    twist = np.stack([
        limits.target_forward_mps + actions[..., 0] * limits.forward_action_scale_mps,
        actions[..., 1] * limits.max_lateral_mps,
        actions[..., 2] * limits.max_yaw_radps,
    ], axis=-1)
    return twist * scale


def integrate_twist(pose: np.ndarray, twist: np.ndarray, dt_s: float) -> np.ndarray:
    """Advance poses (..., 3) by body-frame twists (..., 3) = (vx, vy, wz) held for ``dt_s``.

    Midpoint-heading integration: exact for pure translation, second-order for turning.
    """
    pose = np.asarray(pose, dtype=np.float64)
    twist = np.asarray(twist, dtype=np.float64)
    yaw_mid = pose[..., 2] + 0.5 * twist[..., 2] * dt_s
    c, s = np.cos(yaw_mid), np.sin(yaw_mid)
    out = np.empty_like(pose)
    out[..., 0] = pose[..., 0] + (c * twist[..., 0] - s * twist[..., 1]) * dt_s
    out[..., 1] = pose[..., 1] + (s * twist[..., 0] + c * twist[..., 1]) * dt_s
    out[..., 2] = wrap_angle(pose[..., 2] + twist[..., 2] * dt_s)
    return out


def distance_to_occupied_px(occupied: np.ndarray) -> np.ndarray:
    """(H, W) float32 Euclidean distance, in pixels, from every pixel centre to the nearest
    ``occupied`` (H, W) pixel's centre; 0 on occupied pixels, inf everywhere if none is.

    OpenCV's exact transform (``DIST_MASK_PRECISE``) returns values that differ in their last bits
    from one call to the next on the same image, which made planner rollouts, and so a seeded
    evaluation, irreproducible. Squared distances between pixel centres are integers, so rounding
    the square restores the exact value, the same on every call.
    """
    import cv2  # lazily: geometry is imported everywhere, this by few

    occupied = np.asarray(occupied, dtype=bool)
    if occupied.ndim != 2:
        raise ValueError(f"occupied must be an (H, W) mask, got shape {occupied.shape}")
    if not occupied.any():
        return np.full(occupied.shape, np.inf, dtype=np.float32)
    dt = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.sqrt(np.rint(np.square(dt, dtype=np.float64))).astype(np.float32)
