"""Painting shapes given in the robot's body frame into a BEV label image.

Pixel (row, col) takes a shape's label when the pixel centre ``spec.pixel_to_body(row, col)``
lies inside the shape (boundary included): the rule the simulator's kernels use, so a shape
painted here covers exactly the pixels the simulator would give it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, metres_per_px


@njit(cache=True)
def _paint_boxes(out, res, boxes, label):
    h, w = out.shape
    for k in range(boxes.shape[0]):
        x, y, yaw, a, b = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3], boxes[k, 4]
        reach = math.hypot(a, b) / res + 1.0
        row, col = h * 0.5 - x / res, w * 0.5 - y / res
        r0, r1 = max(0, int(math.floor(row - reach))), min(h, int(math.ceil(row + reach)) + 1)
        c0, c1 = max(0, int(math.floor(col - reach))), min(w, int(math.ceil(col + reach)) + 1)
        c, s = math.cos(yaw), math.sin(yaw)
        for r in range(r0, r1):
            px = (h * 0.5 - (r + 0.5)) * res - x
            for q in range(c0, c1):
                py = (w * 0.5 - (q + 0.5)) * res - y
                if abs(c * px + s * py) <= a and abs(-s * px + c * py) <= b:
                    out[r, q] = label


@njit(cache=True)
def _paint_discs(out, res, discs, label):
    h, w = out.shape
    for k in range(discs.shape[0]):
        x, y, rad = discs[k, 0], discs[k, 1], discs[k, 2]
        reach = rad / res + 1.0
        row, col = h * 0.5 - x / res, w * 0.5 - y / res
        r0, r1 = max(0, int(math.floor(row - reach))), min(h, int(math.ceil(row + reach)) + 1)
        c0, c1 = max(0, int(math.floor(col - reach))), min(w, int(math.ceil(col + reach)) + 1)
        for r in range(r0, r1):
            px = (h * 0.5 - (r + 0.5)) * res - x
            for q in range(c0, c1):
                py = (w * 0.5 - (q + 0.5)) * res - y
                if px * px + py * py <= rad * rad:
                    out[r, q] = label


def paint_boxes(labels: np.ndarray, boxes_body: np.ndarray, label: int, viewport_m: float = DEFAULT_VIEWPORT_M) -> None:
    """Paint oriented boxes (N, 5) = body x, y, yaw, half length, half width (metres, radians) in place."""
    boxes = np.ascontiguousarray(np.asarray(boxes_body, dtype=np.float64).reshape(-1, 5))
    _paint_boxes(labels, metres_per_px(viewport_m, labels.shape[0]), boxes, np.uint8(label))


def paint_discs(labels: np.ndarray, discs_body: np.ndarray, label: int, viewport_m: float = DEFAULT_VIEWPORT_M) -> None:
    """Paint discs (N, 3) = body x, y, radius (metres) in place."""
    discs = np.ascontiguousarray(np.asarray(discs_body, dtype=np.float64).reshape(-1, 3))
    _paint_discs(labels, metres_per_px(viewport_m, labels.shape[0]), discs, np.uint8(label))


def empty_bev(size_px: int = BEV_SIZE_PX) -> np.ndarray:
    """A BEV label image with every pixel off-road / unknown."""
    return np.zeros((size_px, size_px), dtype=np.uint8)
