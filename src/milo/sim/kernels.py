"""Numba CPU kernels: label rendering, RGB frame stacking and reward features for a batch of envs.

Two passes per image, chosen by measurement (README, "Simulator speed"): a map pass samples the
rasterised ground (walkable / wall / off-road, Perlin gaps) for every pixel, then each entity is
painted only inside its own bounding box, class by class in the BEV paint order. The same
``render_labels`` draws the observation and the reward patch, so both mean the same thing.

Entity arrays (per env, padded):
- ``obstacles`` (N, O, 6): kind (0 box, 1 cylinder), cx, cy, yaw, a, b. A box has half sizes
  a (along its yaw) and b; a cylinder has radius a. ``n_obstacles`` (N,) counts the valid rows.
- ``peds`` (N, P, 3): x, y, radius; radius 0 means absent.
- ``handlers`` (N, 3): x, y, radius.
- ``poses`` (N, 3): robot x, y, yaw; the footprint is ``half_length`` x ``half_width``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from milo.bev.draw import paint_box, paint_disc
from milo.spec import PALETTE, Label

OFFROAD = np.uint8(Label.OFFROAD)
WALKABLE = np.uint8(Label.WALKABLE)
WALL = np.uint8(Label.WALL)
OBJECT = np.uint8(Label.OBJECT)
PEDESTRIAN = np.uint8(Label.PEDESTRIAN)
HANDLER = np.uint8(Label.HANDLER)
ROBOT = np.uint8(Label.ROBOT)


def _channel_masks(channel: int) -> tuple[int, int, int, int]:
    """(value_a, labels_a, value_b, labels_b): a palette channel as two label bit sets.

    Colouring by bit tests instead of a table lookup lets LLVM vectorise the colour pass
    (measured 7x faster); every palette channel takes at most two non-zero values.
    """
    pairs = []
    for value in np.unique(PALETTE[:, channel]):
        if value:
            pairs.append((int(value), int(sum(1 << int(k) for k in np.flatnonzero(PALETTE[:, channel] == value)))))
    if len(pairs) > 2:
        raise ValueError(f"palette channel {channel} has more than two non-zero values")
    pairs += [(0, 0)] * (2 - len(pairs))
    return (*pairs[0], *pairs[1])


_MASK_R = _channel_masks(0)
_MASK_G = _channel_masks(1)
_MASK_B = _channel_masks(2)
FIX_BITS = 16
FIX_ONE = float(1 << FIX_BITS)

GROUND_GAP = np.uint8(7)
"""Map cell value of walkable ground hidden by a segmentation gap (Perlin noise)."""
OBS_GROUND_LUT = np.array([OFFROAD, WALKABLE, WALL, OFFROAD, OFFROAD, OFFROAD, OFFROAD, OFFROAD], np.uint8)
"""Map cell -> observation label: gaps look off-road, as a segmentation hole would."""
TRUE_GROUND_LUT = np.array([OFFROAD, WALKABLE, WALL, OFFROAD, OFFROAD, OFFROAD, OFFROAD, WALKABLE], np.uint8)
"""Map cell -> true label: gaps are walkable ground (rewards, evaluation)."""


@njit(cache=True, parallel=True)
def bake_gaps(grid, gaps, row_offset, col_offset):
    """Mark walkable cells of ``grid`` where the tileable mask ``gaps`` (S, S; S a power of two),
    sampled at (i + row_offset, j + col_offset), is set, as ``GROUND_GAP``."""
    h, w = grid.shape
    size = gaps.shape[0]
    m = size - 1
    for i in prange(h):
        grow = gaps[(i + row_offset) & m]
        row = grid[i]
        # walk the row in runs where the tile index is contiguous, so the inner loop vectorises
        j = 0
        while j < w:
            k0 = (j + col_offset) & m
            run = min(w - j, size - k0)
            for k in range(run):
                if row[j + k] == WALKABLE and grow[k0 + k]:
                    row[j + k] = GROUND_GAP
            j += run


@njit(cache=True)
def render_labels(
    out, grid, origin_x, origin_y, grid_res, ground_lut,
    cx, cy, yaw, res, obstacles, n_obstacles, peds, handler, pose, half_length, half_width, draw_agents,
):
    """Labels of the square view ``out`` (H, W) centred on (cx, cy), facing ``yaw``, ``res`` m/px.

    ``ground_lut`` maps map cell values (``GROUND_*``) to labels: the observation shows gap cells
    as off-road, the reward patch as the walkable ground they are. ``draw_agents`` paints the
    handler and the robot footprint on top.
    """
    h, w = out.shape
    gh, gw = grid.shape
    cos_v, sin_v = math.cos(yaw), math.sin(yaw)
    inv = 1.0 / grid_res
    bx0, by0 = (h * 0.5 - 0.5) * res, (w * 0.5 - 0.5) * res
    # Map-pixel coordinates of pixel (0, 0) and their steps per row and column, in 16.16 fixed
    # point: integer stepping is ~1.5x faster than converting floats per pixel, and the drift
    # over 200 px stays below 0.01 map px. ``reference_labels`` reproduces it exactly.
    j0 = int(math.floor((cx + cos_v * bx0 - sin_v * by0 - origin_x) * inv * FIX_ONE))
    i0 = int(math.floor((cy + sin_v * bx0 + cos_v * by0 - origin_y) * inv * FIX_ONE))
    djr = int(round(-cos_v * res * inv * FIX_ONE))
    dir_ = int(round(-sin_v * res * inv * FIX_ONE))
    djc = int(round(sin_v * res * inv * FIX_ONE))
    dic = int(round(-cos_v * res * inv * FIX_ONE))
    jmax = gw << FIX_BITS
    imax = gh << FIX_BITS
    for r in range(h):
        jj = j0 + r * djr
        ii = i0 + r * dir_
        for c in range(w):
            lab = OFFROAD
            if jj >= 0 and ii >= 0 and jj < jmax and ii < imax:
                j = jj >> FIX_BITS
                i = ii >> FIX_BITS
                lab = ground_lut[grid[i, j]]
            out[r, c] = lab
            jj += djc
            ii += dic
    for k in range(n_obstacles):
        o = obstacles[k]
        if o[0] == 0.0:
            paint_box(out, cx, cy, cos_v, sin_v, res, o[1], o[2], o[3], o[4], o[5], OBJECT)
        else:
            paint_disc(out, cx, cy, cos_v, sin_v, res, o[1], o[2], o[4], OBJECT)
    for k in range(peds.shape[0]):
        if peds[k, 2] > 0.0:
            paint_disc(out, cx, cy, cos_v, sin_v, res, peds[k, 0], peds[k, 1], peds[k, 2], PEDESTRIAN)
    if draw_agents:
        paint_disc(out, cx, cy, cos_v, sin_v, res, handler[0], handler[1], handler[2], HANDLER)
        paint_box(out, cx, cy, cos_v, sin_v, res, pose[0], pose[1], pose[2], half_length, half_width, ROBOT)


@njit(cache=True, inline="always")
def _colour_plane(dst, labels, masks):
    va, ma, vb, mb = masks
    for k in range(labels.shape[0]):
        bit = 1 << labels[k]
        dst[k] = (va & -((bit & ma) != 0)) | (vb & -((bit & mb) != 0))


@njit(cache=True, parallel=True)
def render_batch(
    obs_out, obs_prev, shift, grids, grid_origins, grid_res, env_grid,
    poses, obstacles, n_obstacles, peds, handlers, half_length, half_width, res, view_offset_m,
):
    """Render each env's ego BEV into channels 6..8 of ``obs_out`` (N, 9, H, W).

    With ``shift`` the older frames come from ``obs_prev`` channels 3..8; without it (a reset)
    the new frame fills all three slots. The view is centred ``view_offset_m`` (body x and y)
    from the robot: 0 for the contract's 200 px, a fraction of a pixel for coarser renders so
    that they sample exactly the pixel centres of a 200 px render (``SimConfig.obs_size_px``).
    """
    n, _, h, w = obs_out.shape
    for e in prange(n):
        labels = np.empty((h, w), dtype=np.uint8)
        g = env_grid[e]
        yaw = poses[e, 2]
        vx = poses[e, 0] + math.cos(yaw) * view_offset_m - math.sin(yaw) * view_offset_m
        vy = poses[e, 1] + math.sin(yaw) * view_offset_m + math.cos(yaw) * view_offset_m
        render_labels(
            labels, grids[g], grid_origins[g, 0], grid_origins[g, 1], grid_res, OBS_GROUND_LUT,
            vx, vy, yaw, res,
            obstacles[e], n_obstacles[e], peds[e], handlers[e], poses[e], half_length, half_width, True,
        )
        # flat 1-D loops: numba's strided slice assignment is ~5x slower than this memcpy
        dst = obs_out[e].reshape(-1)
        plane = h * w
        if shift:
            src = obs_prev[e].reshape(-1)
            for k in range(6 * plane):
                dst[k] = src[k + 3 * plane]
        flat = labels.reshape(-1)
        _colour_plane(dst[6 * plane: 7 * plane], flat, _MASK_R)
        _colour_plane(dst[7 * plane: 8 * plane], flat, _MASK_G)
        _colour_plane(dst[8 * plane: 9 * plane], flat, _MASK_B)
        if not shift:
            for k in range(6 * plane):
                dst[k] = dst[6 * plane + k % (3 * plane)]


@njit(cache=True, parallel=True)
def reward_features(
    collisions, occupancy, patch_px, patch_res, grids, grid_origins, grid_res, env_grid,
    poses, obstacles, n_obstacles, peds, handlers, half_length, half_width, inner_radius, outer_radius,
):
    """Collision flags (N, 8) and danger-zone occupancies (N, 2) from a label patch per env.

    The patch (``patch_px`` square at ``patch_res``) is centred on the robot-handler midpoint
    and drawn without gaps (off-road means off the true path, not a segmentation hole) and
    without the agents. Robot/handler collide with a class when a patch pixel inside their
    footprint carries it; occupancy = occupied pixels in the circle / pixels in the circle.
    """
    n = poses.shape[0]
    for e in prange(n):
        labels = np.empty((patch_px, patch_px), dtype=np.uint8)
        mx = 0.5 * (poses[e, 0] + handlers[e, 0])
        my = 0.5 * (poses[e, 1] + handlers[e, 1])
        yaw = poses[e, 2]
        g = env_grid[e]
        render_labels(
            labels, grids[g], grid_origins[g, 0], grid_origins[g, 1], grid_res, TRUE_GROUND_LUT,
            mx, my, yaw, patch_res, obstacles[e], n_obstacles[e], peds[e], handlers[e], poses[e],
            half_length, half_width, False,
        )
        cos_v, sin_v = math.cos(yaw), math.sin(yaw)
        rx, ry = poses[e, 0] - mx, poses[e, 1] - my
        hx, hy, hr = handlers[e, 0] - mx, handlers[e, 1] - my, handlers[e, 2]
        flags = np.zeros(8, dtype=np.uint8)
        inner_n = 0
        inner_occ = 0
        outer_n = 0
        outer_occ = 0
        rbx = cos_v * rx + sin_v * ry
        rby = -sin_v * rx + cos_v * ry
        half = patch_px * 0.5
        for r in range(patch_px):
            bx = (half - r - 0.5) * patch_res
            for c in range(patch_px):
                by = (half - c - 0.5) * patch_res
                lab = labels[r, c]
                occ = lab == WALL or lab == OBJECT or lab == PEDESTRIAN
                d2 = bx * bx + by * by
                if d2 <= outer_radius * outer_radius:
                    outer_n += 1
                    outer_occ += occ
                    if d2 <= inner_radius * inner_radius:
                        inner_n += 1
                        inner_occ += occ
                # robot footprint: the patch shares the robot's heading
                if abs(bx - rbx) <= half_length and abs(by - rby) <= half_width:
                    flags[0] |= lab == OFFROAD
                    flags[1] |= lab == WALL
                    flags[2] |= lab == OBJECT
                    flags[3] |= lab == PEDESTRIAN
                wx = cos_v * bx - sin_v * by - hx
                wy = sin_v * bx + cos_v * by - hy
                if wx * wx + wy * wy <= hr * hr:
                    flags[4] |= lab == OFFROAD
                    flags[5] |= lab == WALL
                    flags[6] |= lab == OBJECT
                    flags[7] |= lab == PEDESTRIAN
        collisions[e] = flags
        occupancy[e, 0] = inner_occ / max(inner_n, 1)
        occupancy[e, 1] = outer_occ / max(outer_n, 1)
