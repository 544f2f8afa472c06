"""Plain NumPy reference of the simulator's label renderer (``milo.sim.kernels.render_labels``).

It is the specification the fast kernels are checked against pixel for pixel (tests) and the
baseline the simulator benchmark reports its speed-up over. It follows the kernel's arithmetic
step by step (16.16 fixed-point map sampling, the same float expressions for entities) so that
the two agree exactly, but every entity is tested against every pixel of the image.
"""

from __future__ import annotations

import math

import numpy as np

from milo.sim.kernels import FIX_BITS, FIX_ONE
from milo.spec import PALETTE, Label


def _pixel_offsets(size: int, cx: float, cy: float, cos_v: float, sin_v: float, res: float, ex: float, ey: float):
    """World offsets (dx, dy) of every pixel centre from (ex, ey), as the kernel computes them."""
    bx0, by0 = (size * 0.5 - 0.5) * res, (size * 0.5 - 0.5) * res
    wx0 = cx + cos_v * bx0 - sin_v * by0 - ex
    wy0 = cy + sin_v * bx0 + cos_v * by0 - ey
    drx, dry = -cos_v * res, -sin_v * res
    dcx, dcy = sin_v * res, -cos_v * res
    r = np.arange(size, dtype=np.float64)[:, None]
    c = np.arange(size, dtype=np.float64)[None, :]
    return wx0 + r * drx + c * dcx, wy0 + r * dry + c * dcy


def reference_labels(
    size: int, grid: np.ndarray, origin_xy: tuple[float, float], grid_res: float, ground_lut: np.ndarray,
    cx: float, cy: float, yaw: float, res: float, obstacles: np.ndarray, peds: np.ndarray,
    handler: np.ndarray, pose: np.ndarray, half_length: float, half_width: float, draw_agents: bool,
) -> np.ndarray:
    """(size, size) labels; arguments as ``render_labels`` (obstacles trimmed to the valid rows)."""
    cos_v, sin_v = math.cos(yaw), math.sin(yaw)
    inv = 1.0 / grid_res
    b0 = (size * 0.5 - 0.5) * res
    j0 = math.floor((cx + cos_v * b0 - sin_v * b0 - origin_xy[0]) * inv * FIX_ONE)
    i0 = math.floor((cy + sin_v * b0 + cos_v * b0 - origin_xy[1]) * inv * FIX_ONE)
    djr, dir_ = round(-cos_v * res * inv * FIX_ONE), round(-sin_v * res * inv * FIX_ONE)
    djc, dic = round(sin_v * res * inv * FIX_ONE), round(-cos_v * res * inv * FIX_ONE)
    r = np.arange(size, dtype=np.int64)[:, None]
    c = np.arange(size, dtype=np.int64)[None, :]
    jj = j0 + r * djr + c * djc
    ii = i0 + r * dir_ + c * dic
    gh, gw = grid.shape
    inside = (jj >= 0) & (ii >= 0) & (jj < (gw << FIX_BITS)) & (ii < (gh << FIX_BITS))
    out = np.zeros((size, size), dtype=np.uint8)
    out[inside] = ground_lut[grid[ii[inside] >> FIX_BITS, jj[inside] >> FIX_BITS]]

    def box(ex: float, ey: float, eyaw: float, a: float, b: float, label: int) -> None:
        dx, dy = _pixel_offsets(size, cx, cy, cos_v, sin_v, res, ex, ey)
        ce, se = math.cos(eyaw), math.sin(eyaw)
        lx, ly = ce * dx + se * dy, -se * dx + ce * dy
        out[(np.abs(lx) <= a) & (np.abs(ly) <= b)] = label

    def disc(ex: float, ey: float, radius: float, label: int) -> None:
        dx, dy = _pixel_offsets(size, cx, cy, cos_v, sin_v, res, ex, ey)
        out[dx * dx + dy * dy <= radius * radius] = label

    for o in obstacles:
        if o[0] == 0.0:
            box(o[1], o[2], o[3], o[4], o[5], Label.OBJECT)
        else:
            disc(o[1], o[2], o[4], Label.OBJECT)
    for p in peds:
        if p[2] > 0.0:
            disc(p[0], p[1], p[2], Label.PEDESTRIAN)
    if draw_agents:
        disc(handler[0], handler[1], handler[2], Label.HANDLER)
        box(pose[0], pose[1], pose[2], half_length, half_width, Label.ROBOT)
    return out


def reference_frame(labels: np.ndarray) -> np.ndarray:
    """(3, H, W) RGB planes of a label image (the observation's newest frame)."""
    return np.moveaxis(PALETTE[labels], -1, 0)
