"""Painting odom-frame shapes into the BEV label image of a robot pose.

Pixel (row, col) takes a shape's label when the pixel centre (``spec.pixel_to_body(row, col)``
taken to odom) lies inside the shape, boundary included: the simulator's rule, evaluated with
the simulator's arithmetic, so a shape painted here covers exactly the pixels the simulator
gives it, boundary pixels included.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, metres_per_px


@njit(cache=True)
def _pixel_frame(h, w, cx, cy, cos_v, sin_v, res):
    # world position of pixel (r, c) centre is affine in (r, c): p = p00 + r * dr + c * dc, computed with the
    # same operations as milo.sim.kernels so that pixels on a shape's boundary fall the same way
    bx0, by0 = (h * 0.5 - 0.5) * res, (w * 0.5 - 0.5) * res
    return (cx + cos_v * bx0 - sin_v * by0, cy + sin_v * bx0 + cos_v * by0,
            -cos_v * res, -sin_v * res, sin_v * res, -cos_v * res)


@njit(cache=True)
def _bounds(h, w, cx, cy, cos_v, sin_v, res, ex, ey, radius):
    dx, dy = ex - cx, ey - cy
    row = h * 0.5 - (cos_v * dx + sin_v * dy) / res
    col = w * 0.5 - (-sin_v * dx + cos_v * dy) / res
    rpx = radius / res + 1.0
    return (max(0, int(math.floor(row - rpx))), min(h, int(math.ceil(row + rpx)) + 1),
            max(0, int(math.floor(col - rpx))), min(w, int(math.ceil(col + rpx)) + 1))


@njit(cache=True)
def _paint_boxes(out, view, res, boxes, label):
    h, w = out.shape
    cx, cy, yaw = view[0], view[1], view[2]
    cos_v, sin_v = math.cos(yaw), math.sin(yaw)
    px0, py0, drx, dry, dcx, dcy = _pixel_frame(h, w, cx, cy, cos_v, sin_v, res)
    for k in range(boxes.shape[0]):
        ex, ey, eyaw, a, b = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3], boxes[k, 4]
        r0, r1, c0, c1 = _bounds(h, w, cx, cy, cos_v, sin_v, res, ex, ey, math.hypot(a, b))
        ce, se = math.cos(eyaw), math.sin(eyaw)
        wx0, wy0 = px0 - ex, py0 - ey
        for r in range(r0, r1):
            for c in range(c0, c1):
                dx = wx0 + r * drx + c * dcx
                dy = wy0 + r * dry + c * dcy
                if abs(ce * dx + se * dy) <= a and abs(-se * dx + ce * dy) <= b:
                    out[r, c] = label


@njit(cache=True)
def _paint_discs(out, view, res, discs, label):
    h, w = out.shape
    cx, cy, yaw = view[0], view[1], view[2]
    cos_v, sin_v = math.cos(yaw), math.sin(yaw)
    px0, py0, drx, dry, dcx, dcy = _pixel_frame(h, w, cx, cy, cos_v, sin_v, res)
    for k in range(discs.shape[0]):
        ex, ey, rad = discs[k, 0], discs[k, 1], discs[k, 2]
        r0, r1, c0, c1 = _bounds(h, w, cx, cy, cos_v, sin_v, res, ex, ey, rad)
        wx0, wy0 = px0 - ex, py0 - ey
        r2 = rad * rad
        for r in range(r0, r1):
            for c in range(c0, c1):
                dx = wx0 + r * drx + c * dcx
                dy = wy0 + r * dry + c * dcy
                if dx * dx + dy * dy <= r2:
                    out[r, c] = label


def paint_boxes(labels: np.ndarray, pose: np.ndarray, boxes_odom: np.ndarray, label: int,
                viewport_m: float = DEFAULT_VIEWPORT_M) -> None:
    """Paint oriented boxes (N, 5) = odom x, y, yaw, half length, half width (metres, radians) in place,
    into the BEV of a robot at ``pose`` (x, y, yaw)."""
    boxes = np.ascontiguousarray(np.asarray(boxes_odom, dtype=np.float64).reshape(-1, 5))
    view = np.asarray(pose, dtype=np.float64)
    _paint_boxes(labels, view, metres_per_px(viewport_m, labels.shape[0]), boxes, np.uint8(label))


def paint_discs(labels: np.ndarray, pose: np.ndarray, discs_odom: np.ndarray, label: int,
                viewport_m: float = DEFAULT_VIEWPORT_M) -> None:
    """Paint discs (N, 3) = odom x, y, radius (metres) in place, into the BEV of a robot at ``pose``."""
    discs = np.ascontiguousarray(np.asarray(discs_odom, dtype=np.float64).reshape(-1, 3))
    view = np.asarray(pose, dtype=np.float64)
    _paint_discs(labels, view, metres_per_px(viewport_m, labels.shape[0]), discs, np.uint8(label))


def empty_bev(size_px: int = BEV_SIZE_PX) -> np.ndarray:
    """A BEV label image with every pixel off-road / unknown."""
    return np.zeros((size_px, size_px), dtype=np.uint8)
