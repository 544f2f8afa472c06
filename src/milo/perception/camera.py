"""Camera model: pinhole intrinsics, mounting extrinsics, fisheye rectification and the flat-ground
homography used to project image masks and box bottoms onto the floor.

Frames: the camera frame is OpenCV's (x right, y down, z forward); the body frame is REP 103
(x forward, y left, z up, metres, origin on the ground under the robot centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from milo.perception.errors import PerceptionInputError


@dataclass(frozen=True, kw_only=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the rectified image (pixels)."""

    width_px: int = 900
    """Image width after rectification (the paper's ~900 x 400)."""
    height_px: int = 400
    """Image height after rectification."""
    fx_px: float = 450.0
    """Focal length along x: 450 px gives a 90 degree horizontal field of view at 900 px."""
    fy_px: float = 450.0
    """Focal length along y."""
    cx_px: float = 450.0
    """Principal point column."""
    cy_px: float = 200.0
    """Principal point row."""

    @property
    def matrix(self) -> np.ndarray:
        """The 3 x 3 camera matrix K."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, kw_only=True)
class CameraExtrinsics:
    """Where the camera sits on the robot (body frame) and how it is tilted."""

    position_m: tuple[float, float, float] = (0.30, 0.0, 0.36)
    """Optical centre in the body frame (x forward, y left, z up above the ground)."""
    pitch_down_rad: float = math.radians(15.0)
    """Downward tilt of the optical axis below horizontal."""

    def rotation_body_from_camera(self) -> np.ndarray:
        """3 x 3 rotation whose columns are the camera's x (right), y (down), z (forward) axes in the body frame."""
        c, s = math.cos(self.pitch_down_rad), math.sin(self.pitch_down_rad)
        forward = np.array([c, 0.0, -s])
        right = np.array([0.0, -1.0, 0.0])
        down = np.cross(forward, right)
        return np.stack([right, down, forward], axis=1)


@dataclass(frozen=True, kw_only=True)
class PinholeCamera:
    """A rectified pinhole camera mounted on the robot."""

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    """Intrinsics of the rectified image."""
    extrinsics: CameraExtrinsics = field(default_factory=CameraExtrinsics)
    """Mounting pose on the body."""

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the image in pixels."""
        return self.intrinsics.height_px, self.intrinsics.width_px

    def check_image(self, image: np.ndarray) -> np.ndarray:
        """Return ``image`` if it is an (H, W, 3) uint8 frame of this camera, else raise."""
        image = np.asarray(image)
        h, w = self.shape
        if image.dtype != np.uint8 or image.shape != (h, w, 3):
            raise PerceptionInputError(
                f"camera frame: expected ({h}, {w}, 3) uint8, got {image.shape} {image.dtype}"
            )
        return image

    def pixel_rays_body(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """Unit ray directions (..., 3) in the body frame through pixel coordinates (u right, v down)."""
        k = self.intrinsics
        x = (np.asarray(u_px, dtype=np.float64) - k.cx_px) / k.fx_px
        y = (np.asarray(v_px, dtype=np.float64) - k.cy_px) / k.fy_px
        d = np.stack([x, y, np.ones_like(x)], axis=-1) @ self.extrinsics.rotation_body_from_camera().T
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def project_body(self, points_body_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body-frame points (N, 3) -> pixel coordinates (N, 2) and a mask of points in front of the camera."""
        p = np.asarray(points_body_m, dtype=np.float64).reshape(-1, 3)
        rot = self.extrinsics.rotation_body_from_camera()
        cam = (p - np.asarray(self.extrinsics.position_m)) @ rot
        front = cam[:, 2] > 1e-3
        z = np.where(front, cam[:, 2], 1.0)
        k = self.intrinsics
        uv = np.stack([k.fx_px * cam[:, 0] / z + k.cx_px, k.fy_px * cam[:, 1] / z + k.cy_px], axis=1)
        return uv, front

    def depth_body(self, points_body_m: np.ndarray) -> np.ndarray:
        """Depth along the optical axis (N,) of body-frame points, metres (what a depth network predicts)."""
        p = np.asarray(points_body_m, dtype=np.float64).reshape(-1, 3)
        rot = self.extrinsics.rotation_body_from_camera()
        return (p - np.asarray(self.extrinsics.position_m)) @ rot[:, 2]

    def ground_homography(self) -> np.ndarray:
        """3 x 3 homography taking body-frame ground points (x, y, 1) on z = 0 to image pixels (u, v, 1)."""
        rot_cb = self.extrinsics.rotation_body_from_camera().T
        t = -rot_cb @ np.asarray(self.extrinsics.position_m)
        return self.intrinsics.matrix @ np.stack([rot_cb[:, 0], rot_cb[:, 1], t], axis=1)

    def image_to_ground(self, u_px: np.ndarray, v_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels -> body-frame ground points (N, 2) under the flat-ground assumption, and a validity mask.

        A pixel is valid when its ray goes down and meets the floor in front of the camera.
        """
        d = self.pixel_rays_body(u_px, v_px).reshape(-1, 3)
        o = np.asarray(self.extrinsics.position_m)
        down = d[:, 2] < -1e-6
        t = np.where(down, -o[2] / np.where(down, d[:, 2], -1.0), 0.0)
        return o[:2] + t[:, None] * d[:, :2], down


@dataclass(frozen=True, kw_only=True)
class FisheyeModel:
    """A raw fisheye camera (OpenCV's equidistant model) and the pinhole view it is rectified to."""

    matrix: np.ndarray
    """3 x 3 camera matrix of the raw image."""
    distortion: np.ndarray
    """(4,) fisheye coefficients k1..k4."""
    raw_size_px: tuple[int, int] = (1280, 720)
    """(width, height) of the raw image (the Go2 streams 1280 x 720)."""


class FisheyeRectifier:
    """Undistorts raw fisheye frames into the rectified pinhole camera with one precomputed remap."""

    def __init__(self, fisheye: FisheyeModel, target: PinholeCamera) -> None:
        self.fisheye = fisheye
        self.target = target
        k = target.intrinsics
        self._map1, self._map2 = cv2.fisheye.initUndistortRectifyMap(
            np.asarray(fisheye.matrix, dtype=np.float64),
            np.asarray(fisheye.distortion, dtype=np.float64).reshape(4, 1),
            np.eye(3), k.matrix, (k.width_px, k.height_px), cv2.CV_16SC2,
        )

    def rectify(self, raw: np.ndarray) -> np.ndarray:
        """Raw (H, W, 3) uint8 frame -> rectified (height_px, width_px, 3) uint8 frame."""
        raw = np.asarray(raw)
        w, h = self.fisheye.raw_size_px
        if raw.dtype != np.uint8 or raw.shape != (h, w, 3):
            raise PerceptionInputError(f"raw fisheye frame: expected ({h}, {w}, 3) uint8, got {raw.shape} {raw.dtype}")
        return cv2.remap(raw, self._map1, self._map2, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
