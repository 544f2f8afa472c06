"""Painting odom-frame shapes into the BEV label image of a robot pose.

Pixel (row, col) takes a shape's label when the pixel centre (``spec.pixel_to_body(row, col)``
taken to odom) lies inside the shape, boundary included: the simulator's rule, with the
simulator's own primitives (``milo.bev.draw``), so a shape painted here covers exactly the
pixels the simulator gives it, boundary pixels included.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from milo.bev.draw import paint_box, paint_disc
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, metres_per_px


@njit(cache=True)
def _paint_boxes(out, view, res, boxes, label):
    cos_v, sin_v = math.cos(view[2]), math.sin(view[2])
    for k in range(boxes.shape[0]):
        paint_box(out, view[0], view[1], cos_v, sin_v, res, boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3],
                  boxes[k, 4], label)


@njit(cache=True)
def _paint_discs(out, view, res, discs, label):
    cos_v, sin_v = math.cos(view[2]), math.sin(view[2])
    for k in range(discs.shape[0]):
        paint_disc(out, view[0], view[1], cos_v, sin_v, res, discs[k, 0], discs[k, 1], discs[k, 2], label)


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
