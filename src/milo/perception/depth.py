"""Pedestrian distance from monocular depth (paper appendix "Pedestrian Depth Estimation").

A depth network (Depth Anything V2 metric, ``milo.perception.models``) predicts depth along
the optical axis; its scale and offset are calibrated against LiDAR points projected into the
image, and a pedestrian's distance is read from the closest 10 % of the depth values in its
box.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from milo.geometry import body_to_world
from milo.perception.camera import PinholeCamera
from milo.perception.detection import Detection
from milo.perception.errors import PerceptionInputError
from milo.perception.objects import PedestrianEstimate


class DepthEstimator(Protocol):
    """Anything that predicts a metric depth map from a rectified RGB frame."""

    name: str
    """Short name used in reports."""

    def predict(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) float32 depth along the optical axis, metres."""
        ...


@dataclass(frozen=True, kw_only=True)
class DepthCalibration:
    """Affine correction ``depth = scale * predicted + offset_m`` fitted against LiDAR."""

    scale: float = 1.0
    """Multiplier of the predicted depth."""
    offset_m: float = 0.0
    """Added after scaling."""
    residual_m: float = float("nan")
    """Median absolute error of the fit on its own points."""

    def apply(self, depth_m: np.ndarray) -> np.ndarray:
        """Calibrated depth map."""
        return self.scale * np.asarray(depth_m, dtype=np.float32) + self.offset_m


def calibrate_depth(depth_m: np.ndarray, camera: PinholeCamera, points_body_m: np.ndarray,
                    min_points: int = 20) -> DepthCalibration:
    """Fit scale and offset of a predicted depth map to LiDAR points (N, 3) in the body frame.

    Each point is projected into the image; its true depth along the optical axis is compared to
    the prediction at its pixel (a robust fit: least squares, then again on the points within
    twice the median error).
    """
    depth_m = np.asarray(depth_m, dtype=np.float64)
    if depth_m.shape != camera.shape:
        raise PerceptionInputError(f"depth calibration: depth map {depth_m.shape} does not match camera {camera.shape}")
    uv, front = camera.project_body(points_body_m)
    h, w = camera.shape
    u, v = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    if ok.sum() < min_points:
        raise PerceptionInputError(f"depth calibration: {int(ok.sum())} LiDAR points in view, need {min_points}")
    pred = depth_m[v[ok], u[ok]]
    true = camera.depth_body(np.asarray(points_body_m)[ok])
    a = np.column_stack([pred, np.ones_like(pred)])
    sol, *_ = np.linalg.lstsq(a, true, rcond=None)
    err = np.abs(a @ sol - true)
    keep = err <= 2.0 * np.median(err) + 1e-6
    if keep.sum() >= min_points // 2:
        sol, *_ = np.linalg.lstsq(a[keep], true[keep], rcond=None)
    err = np.abs(a @ sol - true)
    return DepthCalibration(scale=float(sol[0]), offset_m=float(sol[1]), residual_m=float(np.median(err)))


def box_depth(depth_m: np.ndarray, box_px: tuple[float, float, float, float], closest_fraction: float = 0.1) -> float:
    """Depth of what a box holds: the mean of its closest ``closest_fraction`` of depth values."""
    h, w = depth_m.shape
    u0, v0, u1, v1 = (int(round(c)) for c in box_px)
    patch = depth_m[max(v0, 0):min(v1, h), max(u0, 0):min(u1, w)]
    vals = patch[np.isfinite(patch) & (patch > 0)].ravel()
    if len(vals) == 0:
        return float("nan")
    k = max(1, int(round(closest_fraction * len(vals))))
    return float(np.partition(vals, k - 1)[:k].mean())


def depth_pedestrian(camera: PinholeCamera, depth_m: np.ndarray, det: Detection, pose: np.ndarray,
                     radius_m: float) -> PedestrianEstimate | None:
    """A pedestrian's centre from its box and a calibrated depth map: the box centre's ray scaled to the
    box depth (the person's front), moved back by one radius."""
    z = box_depth(depth_m, det.box_px)
    if not np.isfinite(z):
        return None
    u0, v0, u1, v1 = det.box_px
    ray = camera.pixel_rays_body(np.array([0.5 * (u0 + u1)]), np.array([0.5 * (v0 + v1)]))[0]
    axis = camera.extrinsics.rotation_body_from_camera()[:, 2]
    front = np.asarray(camera.extrinsics.position_m) + ray * (z / max(float(ray @ axis), 1e-6))
    horiz = ray[:2] / max(float(np.linalg.norm(ray[:2])), 1e-9)
    xy = body_to_world(pose, front[:2] + horiz * radius_m)
    return PedestrianEstimate(xy_m=(float(xy[0]), float(xy[1])), radius_m=radius_m, source="depth")
