"""The floor layer: walkable-ground masks projected onto the ground through the camera's homography and
accumulated in the ``odom`` frame, so ground seen earlier (now beside or behind the robot) stays
in the BEV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, pixel_to_body

UNSEEN, NOT_WALKABLE, WALKABLE = 0, 1, 2
"""Floor cell states."""

IGNORE = 255
"""Mask value of image pixels that must not update the floor (occluded by a detected object)."""


ANGLE_TOLERANCE_RAD = 1e-4
"""Bound on ``_bearing``'s error (its polynomial's is 1e-5 rad): within it of a bin edge, a cell's
occlusion bin is open between two."""


@njit(cache=True, inline="always")
def _bearing(dx, dy):
    """atan2(dy, dx) to about 1e-5 rad (Abramowitz and Stegun 4.4.49 on the octant)."""
    ax, ay = abs(dx), abs(dy)
    z = min(ax, ay) / max(ax, ay)
    z2 = z * z
    a = z * (0.9998660 + z2 * (-0.3302995 + z2 * (0.1801410 + z2 * (-0.0851330 + z2 * 0.0208351))))
    if ay > ax:
        a = 0.5 * math.pi - a
    if dx < 0:
        a = math.pi - a
    return -a if dy < 0 else a


@njit(cache=True, inline="always")
def _wrap(k, n):
    """``k % n``, without an integer division for ``k`` within ``n`` of [0, n)."""
    if k < 0 and k >= -n:
        return k + n
    if k >= n and k < 2 * n:
        return k - n
    return k if 0 <= k < n else k % n


@njit(cache=True, inline="always")
def _compare(dx, dy, limit_m):
    """The sign of hypot(dx, dy) - limit_m, exactly: from the squared distance unless that is within
    1e-12 of the limit's square (hypot is within an ulp of the true length)."""
    q = dx * dx + dy * dy
    lim = limit_m * limit_m
    if q < lim * (1.0 - 1e-12):
        return -1
    if q > lim * (1.0 + 1e-12):
        return 1
    d = math.hypot(dx, dy)
    return (d > limit_m) - (d < limit_m)


@njit(cache=True, nogil=True)
def _project(proj, state, x0, y0, res, c, s, px, py, cam_x, cam_y, axis_x, axis_y, axis_z_cam_z, min_depth_m,
             max_range_m, occluded, eye_x, eye_y, nearest, bin_rad, margin_m, rest):
    """Write the projected mask into the sub-window ``state`` where the cell's ground is in front of the
    camera (depth), within range, and not farther from the eye than the nearest occluder on its
    bearing bin plus ``margin_m``. The bearing comes from ``_bearing``; a cell within
    ``ANGLE_TOLERANCE_RAD`` of a bin edge whose two bins disagree (or on the bearing's branch cut) is
    left to the caller, its row and column in ``rest`` (rows first, then as many columns).
    Returns (cells written, cells left)."""
    h, w = proj.shape
    n_bins = len(nearest)
    tol = ANGLE_TOLERANCE_RAD / bin_rad
    half = len(rest) // 2
    written = 0
    left = 0
    for i in range(h):
        wy = y0 + i * res
        for j in range(w):
            v = proj[i, j]
            if v == IGNORE:
                continue
            wx = x0 + j * res
            bx = c * (wx - px) + s * (wy - py)
            by = -s * (wx - px) + c * (wy - py)
            if not axis_x * (bx - cam_x) + axis_y * (by - cam_y) - axis_z_cam_z > min_depth_m:
                continue
            if _compare(bx - cam_x, by - cam_y, max_range_m) >= 0:
                continue
            if occluded:
                dx, dy = wx - eye_x, wy - eye_y
                a, hidden = 0.0, False
                open_bin = dx == 0.0 and dy == 0.0
                if not open_bin:
                    a = _bearing(dx, dy)
                    open_bin = dx < 0 and abs(a) > math.pi - ANGLE_TOLERANCE_RAD
                if not open_bin:
                    t = (a + math.pi) / bin_rad
                    k = math.floor(t)
                    lo = _wrap(k - 1 if t - k <= tol else k, n_bins)
                    hi = _wrap(k + 1 if k + 1 - t <= tol else k, n_bins)
                    hidden = _compare(dx, dy, nearest[lo] + margin_m) > 0
                    open_bin = hi != lo and (_compare(dx, dy, nearest[hi] + margin_m) > 0) != hidden
                if open_bin:
                    rest[left], rest[half + left] = i, j
                    left += 1
                    continue
                if hidden:
                    continue
            state[i, j] = WALKABLE if v > 0 else NOT_WALKABLE
            written += 1
    return written, left


@dataclass(frozen=True, kw_only=True)
class FloorConfig:
    """Resolution, extent and trusted range of the floor layer."""

    res_m: float = 0.02
    """Cell size (the 4 m BEV's 2 cm pixel)."""
    window_m: float = 16.0
    """Side of the square window kept around the robot."""
    max_range_m: float = 5.0
    """Ground farther than this from the camera is not trusted (flat-ground error grows with range)."""
    min_depth_m: float = 0.2
    """Ground closer than this along the optical axis is ignored."""
    occlusion_bin_rad: float = math.radians(0.5)
    """Bearing bins of the LiDAR occlusion test: ground beyond the nearest obstacle in a bin is hidden."""
    occlusion_margin_m: float = 0.05
    """Ground up to this far beyond the nearest obstacle still counts as seen."""


class FloorGrid:
    """Accumulated walkable / not-walkable evidence on a window of the ground around the robot."""

    def __init__(self, config: FloorConfig | None = None) -> None:
        self.config = config or FloorConfig()
        n = int(round(self.config.window_m / self.config.res_m))
        self.state = np.zeros((n, n), dtype=np.uint8)
        """(n, n) cell states; row i covers y in [y0 + i*res, ...), column j covers x in [x0 + j*res, ...)."""
        self.origin_xy_m = (0.0, 0.0)
        self._started = False
        self._stamp_s = -math.inf

    def _recentre(self, xy: np.ndarray) -> None:
        cfg = self.config
        n = self.state.shape[0]
        half = 0.5 * cfg.window_m
        centre = np.asarray(self.origin_xy_m) + half
        if self._started and np.all(np.abs(xy - centre) < 0.25 * cfg.window_m):
            return
        target = np.floor((xy - half) / cfg.res_m) * cfg.res_m
        if self._started:
            sj, si = np.round((target - np.asarray(self.origin_xy_m)) / cfg.res_m).astype(int)
            out = np.zeros_like(self.state)
            src = self.state[max(si, 0):n + min(si, 0), max(sj, 0):n + min(sj, 0)]
            out[max(-si, 0):max(-si, 0) + src.shape[0], max(-sj, 0):max(-sj, 0) + src.shape[1]] = src
            self.state = out
        self.origin_xy_m = (float(target[0]), float(target[1]))
        self._started = True

    def update(self, mask: np.ndarray, camera: PinholeCamera, pose: np.ndarray, stamp_s: float,
               occluders_xy_m: np.ndarray | None = None) -> int:
        """Project an image mask (H, W) uint8 of 1 walkable / 0 not / ``IGNORE`` onto the floor seen from
        ``pose`` and overwrite the cells it covers. Ground hidden behind an obstacle (``occluders_xy_m``
        (N, 2) odom, e.g. LiDAR occupancy) is left alone: the image shows the obstacle there, not the
        floor. Returns the number of cells updated."""
        mask = np.asarray(mask)
        if mask.dtype != np.uint8 or mask.shape != camera.shape:
            raise PerceptionInputError(
                f"floor update: expected a {camera.shape} uint8 mask, got {mask.shape} {mask.dtype}")
        if stamp_s < self._stamp_s:
            raise TimestampError(
                f"floor update at t={stamp_s:.3f} s is older than the last one (t={self._stamp_s:.3f} s)")
        self._stamp_s = stamp_s
        pose = np.asarray(pose, dtype=np.float64)
        self._recentre(pose[:2])
        cfg = self.config
        res = cfg.res_m
        # window of cells that can be in view: the camera's horizontal field of view out to max_range_m
        c, s = math.cos(pose[2]), math.sin(pose[2])
        cam = camera.extrinsics.position_m
        eye = np.array([pose[0] + c * cam[0] - s * cam[1], pose[1] + s * cam[0] + c * cam[1]])
        half_fov = math.atan2(0.5 * camera.intrinsics.width_px, camera.intrinsics.fx_px)
        bearings = pose[2] + np.linspace(-half_fov, half_fov, 9)
        corners = np.vstack([eye, eye + cfg.max_range_m * np.column_stack([np.cos(bearings), np.sin(bearings)])])
        lo = np.floor((corners.min(axis=0) - np.asarray(self.origin_xy_m)) / res).astype(int)
        hi = np.ceil((corners.max(axis=0) - np.asarray(self.origin_xy_m)) / res).astype(int) + 1
        n = self.state.shape[0]
        j0, i0 = np.maximum(lo, 0)
        j1, i1 = np.minimum(hi, n)
        if i1 <= i0 or j1 <= j0:
            return 0
        x0 = self.origin_xy_m[0] + (j0 + 0.5) * res
        y0 = self.origin_xy_m[1] + (i0 + 0.5) * res
        # sub-window pixel (j, i) -> world (x, y) -> body ground point -> image pixel
        to_world = np.array([[res, 0.0, x0], [0.0, res, y0], [0.0, 0.0, 1.0]])
        to_body = np.array([[c, s, -(c * pose[0] + s * pose[1])], [-s, c, s * pose[0] - c * pose[1]], [0.0, 0.0, 1.0]])
        m = camera.ground_homography() @ to_body @ to_world
        size = (j1 - j0, i1 - i0)
        proj = cv2.warpPerspective(mask, m, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=IGNORE)
        axis = camera.extrinsics.rotation_body_from_camera()[:, 2]
        occluded = occluders_xy_m is not None and len(occluders_xy_m) > 0
        n_bins = int(math.ceil(2 * math.pi / cfg.occlusion_bin_rad))
        nearest = self._nearest_occluder(occluders_xy_m, eye, n_bins) if occluded else np.zeros(0)
        sub = self.state[i0:i1, j0:j1]
        rest = np.empty(2 * proj.size, dtype=np.int64)
        updated, n_rest = _project(proj, sub, x0, y0, res, c, s, float(pose[0]), float(pose[1]), float(cam[0]),
                                   float(cam[1]), float(axis[0]), float(axis[1]), float(axis[2] * cam[2]),
                                   cfg.min_depth_m, cfg.max_range_m, occluded, float(eye[0]), float(eye[1]), nearest,
                                   cfg.occlusion_bin_rad, cfg.occlusion_margin_m, rest)
        if n_rest:
            # cells whose occlusion bin the kernel's approximate bearing left open: NumPy's arctan2 decides
            i, j = rest[:n_rest], rest[proj.size:proj.size + n_rest]
            dx, dy = x0 + j * res - eye[0], y0 + i * res - eye[1]
            b = (np.floor((np.arctan2(dy, dx) + math.pi) / cfg.occlusion_bin_rad).astype(np.int64)) % n_bins
            seen = ~(np.hypot(dx, dy) > nearest[b] + cfg.occlusion_margin_m)
            sub[i[seen], j[seen]] = np.where(proj[i[seen], j[seen]] > 0, WALKABLE, NOT_WALKABLE)
            updated += int(seen.sum())
        return updated

    def _nearest_occluder(self, occluders_xy_m: np.ndarray, eye_xy: np.ndarray, n_bins: int) -> np.ndarray:
        """Distance from ``eye_xy`` to the nearest occluder on each bearing bin (inf: none)."""
        cfg = self.config
        occ = np.asarray(occluders_xy_m, dtype=np.float64).reshape(-1, 2) - eye_xy
        nearest = np.full(n_bins, np.inf)
        b = (np.floor((np.arctan2(occ[:, 1], occ[:, 0]) + math.pi) / cfg.occlusion_bin_rad).astype(np.int64)) % n_bins
        r = np.hypot(occ[:, 0], occ[:, 1])
        for shift in (-1, 0, 1):  # occluders are sampled points: let each cover its neighbouring bins too
            np.minimum.at(nearest, (b + shift) % n_bins, r)
        return nearest

    def sample(self, pose: np.ndarray, viewport_m: float = DEFAULT_VIEWPORT_M,
               size_px: int = BEV_SIZE_PX) -> np.ndarray:
        """(size_px, size_px) cell states under the BEV pixel centres of a robot at ``pose``."""
        pose = np.asarray(pose, dtype=np.float64)
        r, q = np.mgrid[0:size_px, 0:size_px]
        bx, by = pixel_to_body(r, q, viewport_m, size_px)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        wx = pose[0] + c * bx - s * by
        wy = pose[1] + s * bx + c * by
        j = np.floor((wx - self.origin_xy_m[0]) / self.config.res_m).astype(np.int64)
        i = np.floor((wy - self.origin_xy_m[1]) / self.config.res_m).astype(np.int64)
        n = self.state.shape[0]
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        out = np.zeros((size_px, size_px), dtype=np.uint8)
        out[inside] = self.state[i[inside], j[inside]]
        return out
