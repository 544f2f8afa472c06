"""BEV drawing primitives shared by the simulator's renderer and the onboard fusion.

A view is a label image ``out`` (H, W) centred on world point (cx, cy), facing the yaw whose
cosine and sine are given, ``res`` metres per pixel (``milo.spec`` conventions). A pixel takes a
shape's label when its centre lies inside the shape, boundary included; each shape is tested
only inside its own bounding box. One implementation, so that a shape covers exactly the same
pixels in the simulator and on the robot.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def _bbox(out_h, out_w, cx, cy, cos_v, sin_v, res, ex, ey, radius):
    """Pixel-row/col bounds of a disc of ``radius`` around world point (ex, ey) in a view."""
    dx, dy = ex - cx, ey - cy
    bx = cos_v * dx + sin_v * dy
    by = -sin_v * dx + cos_v * dy
    row = out_h * 0.5 - bx / res
    col = out_w * 0.5 - by / res
    rpx = radius / res + 1.0
    r0 = max(0, int(math.floor(row - rpx)))
    r1 = min(out_h, int(math.ceil(row + rpx)) + 1)
    c0 = max(0, int(math.floor(col - rpx)))
    c1 = min(out_w, int(math.ceil(col + rpx)) + 1)
    return r0, r1, c0, c1


@njit(cache=True)
def paint_box(out, cx, cy, cos_v, sin_v, res, ex, ey, eyaw, a, b, label):
    """Paint the box centred (ex, ey), yaw ``eyaw``, half sizes a x b, into the view ``out``."""
    h, w = out.shape
    r0, r1, c0, c1 = _bbox(h, w, cx, cy, cos_v, sin_v, res, ex, ey, math.hypot(a, b))
    ce, se = math.cos(eyaw), math.sin(eyaw)
    # world position of pixel (r, c) centre is affine in (r, c): p = p00 + r*dr + c*dc
    bx0, by0 = (h * 0.5 - 0.5) * res, (w * 0.5 - 0.5) * res
    wx0 = cx + cos_v * bx0 - sin_v * by0 - ex
    wy0 = cy + sin_v * bx0 + cos_v * by0 - ey
    drx, dry = -cos_v * res, -sin_v * res
    dcx, dcy = sin_v * res, -cos_v * res
    for r in range(r0, r1):
        for c in range(c0, c1):
            dx = wx0 + r * drx + c * dcx
            dy = wy0 + r * dry + c * dcy
            lx = ce * dx + se * dy
            ly = -se * dx + ce * dy
            if abs(lx) <= a and abs(ly) <= b:
                out[r, c] = label


@njit(cache=True)
def paint_disc(out, cx, cy, cos_v, sin_v, res, ex, ey, radius, label):
    """Paint the disc of ``radius`` centred (ex, ey) into the view ``out``."""
    h, w = out.shape
    r0, r1, c0, c1 = _bbox(h, w, cx, cy, cos_v, sin_v, res, ex, ey, radius)
    bx0, by0 = (h * 0.5 - 0.5) * res, (w * 0.5 - 0.5) * res
    wx0 = cx + cos_v * bx0 - sin_v * by0 - ex
    wy0 = cy + sin_v * bx0 + cos_v * by0 - ey
    drx, dry = -cos_v * res, -sin_v * res
    dcx, dcy = sin_v * res, -cos_v * res
    r2 = radius * radius
    for r in range(r0, r1):
        for c in range(c0, c1):
            dx = wx0 + r * drx + c * dcx
            dy = wy0 + r * dry + c * dcy
            if dx * dx + dy * dy <= r2:
                out[r, c] = label
