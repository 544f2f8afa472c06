"""The bird's-eye-view (BEV) contract shared by the simulator and the onboard fusion.

Everything that decides what a BEV pixel means lives here and nowhere else: image size,
viewports, the pixel <-> body-frame mapping, the label set, its paint order and its palette.
The simulator renders through these functions and the onboard fusion paints through them, so
a policy trained on one sees byte-identical conventions on the other.

Conventions (robot body frame: x forward, y left, metres):
- the robot centre is the image centre, the robot faces up (row 0 is ahead),
- image columns increase to the robot's right,
- pixel (row, col) covers the square whose centre is ``pixel_to_body(row, col)``.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Literal

import numpy as np

BEV_SIZE_PX: int = 200
"""Side of the square BEV image, in pixels."""

VIEWPORTS_M: tuple[float, ...] = (4.0, 8.0)
"""Selectable viewport sides in metres (4 m -> 2 cm/px, 8 m -> 4 cm/px)."""

DEFAULT_VIEWPORT_M: float = 4.0
"""Viewport used unless another is selected (the paper used 4 m in every experiment)."""

FRAME_STACK: int = 3
"""Frames stacked on the channel axis, oldest first."""

PALETTE_VERSION: int = 1
"""Bump whenever ``PALETTE`` or ``Label`` changes; policy files record it."""

MAP_RES_M: float = 0.04
"""Cell side of the simulator's ground map (``milo.world.raster``): 4 cm, finer than the robot's
10 cm voxels; 2 cm costs 4x the memory and ~2 ms more per simulator reset for no visible
difference at the 4 m viewport."""

WALL_THICKNESS_M: float = 0.10
"""Thickness the simulator draws a wall with (one LiDAR voxel), from the path's edge outward."""

WALL_BAND_M: float = max(1, round(WALL_THICKNESS_M / MAP_RES_M)) * MAP_RES_M
"""Thickness of a wall in a BEV: whole ground-map cells of ``WALL_THICKNESS_M``. The onboard fusion
paints the band behind an observed wall surface this thick, so a wall looks the same in both BEVs."""

DpadButton = Literal["center", "up", "down", "left", "right"]
"""The handler's D-pad: centre = pause / resume, up / down = speed, left / right = turn request."""


class Label(IntEnum):
    """BEV semantic labels, in paint order: a later label is painted over an earlier one."""

    OFFROAD = 0
    """Off-road or unknown ground."""
    WALKABLE = 1
    """Walkable ground (sidewalk, floor)."""
    WALL = 2
    """Wall, or LiDAR obstacle on the robot."""
    OBJECT = 3
    """Box obstacle in the sim, detected object on the robot."""
    PEDESTRIAN = 4
    HANDLER = 5
    ROBOT = 6
    """The robot's own footprint."""


PALETTE: np.ndarray = np.array(
    [
        (0, 0, 0),  # OFFROAD
        (128, 128, 128),  # WALKABLE
        (255, 0, 0),  # WALL
        (0, 0, 255),  # OBJECT
        (255, 255, 0),  # PEDESTRIAN
        (128, 0, 128),  # HANDLER
        (0, 255, 0),  # ROBOT
    ],
    dtype=np.uint8,
)
"""RGB colour of each ``Label``, indexed by label value."""
PALETTE.setflags(write=False)

OCCUPIED_LABELS: tuple[Label, ...] = (Label.WALL, Label.OBJECT, Label.PEDESTRIAN)
"""Labels that count as obstacles for the danger-zone rewards and clearances."""


def check_viewport(viewport_m: float) -> float:
    """Return ``viewport_m`` as a float, or raise if it is not one of ``VIEWPORTS_M``."""
    for v in VIEWPORTS_M:
        if abs(float(viewport_m) - v) < 1e-9:
            return v
    raise ValueError(f"unknown viewport {viewport_m!r} m: expected one of {VIEWPORTS_M}")


def metres_per_px(viewport_m: float = DEFAULT_VIEWPORT_M, size_px: int = BEV_SIZE_PX) -> float:
    """Ground size of one pixel for a square image of ``size_px`` covering ``viewport_m``."""
    if size_px <= 0:
        raise ValueError(f"size_px must be positive, got {size_px}")
    return float(viewport_m) / int(size_px)


def pixel_to_body(
    row: np.ndarray | float,
    col: np.ndarray | float,
    viewport_m: float = DEFAULT_VIEWPORT_M,
    size_px: int = BEV_SIZE_PX,
) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame (x forward, y left) coordinates in metres of pixel centres."""
    res = metres_per_px(viewport_m, size_px)
    half = size_px / 2.0
    x = (half - (np.asarray(row, dtype=np.float64) + 0.5)) * res
    y = (half - (np.asarray(col, dtype=np.float64) + 0.5)) * res
    return x, y


def body_to_pixel(
    x_m: np.ndarray | float,
    y_m: np.ndarray | float,
    viewport_m: float = DEFAULT_VIEWPORT_M,
    size_px: int = BEV_SIZE_PX,
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (row, col) of body-frame points; ``floor`` gives the pixel they fall in."""
    res = metres_per_px(viewport_m, size_px)
    half = size_px / 2.0
    row = half - np.asarray(x_m, dtype=np.float64) / res
    col = half - np.asarray(y_m, dtype=np.float64) / res
    return row, col


def colorize(labels: np.ndarray) -> np.ndarray:
    """(H, W) label image -> (H, W, 3) RGB uint8 image."""
    return PALETTE[np.asarray(labels, dtype=np.intp)]


def decode(rgb: np.ndarray) -> np.ndarray:
    """(..., H, W, 3) RGB image(s) -> (..., H, W) labels; raises on a colour outside the palette."""
    rgb = np.asarray(rgb)
    if rgb.ndim < 3 or rgb.shape[-1] != 3:
        raise ValueError(f"expected (..., H, W, 3) RGB image(s), got shape {rgb.shape}")
    key = (rgb[..., 0].astype(np.int32) << 16) | (rgb[..., 1].astype(np.int32) << 8) | rgb[..., 2]
    pal = (PALETTE[:, 0].astype(np.int32) << 16) | (PALETTE[:, 1].astype(np.int32) << 8) | PALETTE[:, 2]
    out = np.full(key.shape, -1, dtype=np.int16)
    for label, k in enumerate(pal):
        out[key == k] = label
    if (out < 0).any():
        where = tuple(int(i) for i in np.argwhere(out < 0)[0])
        colour = tuple(int(v) for v in rgb[where])
        raise ValueError(f"pixel {where} has colour {colour}, which is not in the BEV palette")
    return out.astype(np.uint8)


def frame_from_stack(obs: np.ndarray, index: int = -1) -> np.ndarray:
    """One (H, W, 3) RGB frame from a (9, H, W) stack; ``index`` -1 is the newest."""
    obs = np.asarray(obs)
    if obs.ndim != 3 or obs.shape[0] != 3 * FRAME_STACK:
        raise ValueError(f"expected a ({3 * FRAME_STACK}, H, W) stack, got shape {obs.shape}")
    k = index % FRAME_STACK
    return np.ascontiguousarray(np.moveaxis(obs[3 * k : 3 * k + 3], 0, -1))
