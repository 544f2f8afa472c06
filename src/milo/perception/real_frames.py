"""The Go2's real camera frames with the paper's NanoSAM walkable masks, and synthetic stand-ins for the
conditions of the paper's figure that have no frame here.

``real_frame`` loads the two real frames (``milo/data/real_frames``). The stand-ins are made from
them by photometric transforms on a ground plane fitted to the frames (``FRAME_GROUND``), so their
reference masks follow from the real ones: a glass-walled corridor with a polished floor, a tiled
plaza, a gravel path between grass, and the camera facing a wall. They are not real frames: they
test the segmenter's cues (reflections, highlights, texture, a wall filling the view), not its
accuracy on real glass, tiles or gravel.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

FRAMES_DIR = Path(__file__).resolve().parent.parent / "data" / "real_frames"
"""The copied real frames and masks (with their README)."""
REAL_FRAMES: tuple[str, ...] = ("outdoor", "snow")
"""Names of the real frames."""


@dataclass(frozen=True, kw_only=True)
class FrameGround:
    """A flat ground seen by a level pinhole camera, fitted to the real frames: the sidewalk edges of
    ``outdoor`` are straight lines 1.24 m left and 0.72 m right of the camera in it (row 100 and row
    120 agree to 1 cm). Only the stand-ins' textures and geometry use it."""

    horizon_row_px: float = 76.0
    """Image row of the horizon (the masks end two rows below it)."""
    focal_px: float = 150.0
    """Focal length at the frames' 362 px width (about 100 degrees across)."""
    height_m: float = 0.36
    """Camera height above the ground (the synthetic camera's)."""


FRAME_GROUND = FrameGround()


@dataclass(frozen=True, kw_only=True, eq=False)
class LabelledFrame:
    """A camera frame with a reference walkable mask."""

    name: str
    """Condition name."""
    image: np.ndarray
    """(H, W, 3) uint8 RGB."""
    walkable: np.ndarray
    """(H, W) bool reference mask (NanoSAM's for the real frames, derived from it for the stand-ins)."""
    real: bool
    """True for a real camera frame, False for a synthetic stand-in."""
    source: str
    """What it shows and how it was made."""


def _read(name: str) -> tuple[np.ndarray, np.ndarray]:
    image = cv2.imread(str(FRAMES_DIR / f"{name}.png"), cv2.IMREAD_COLOR)
    mask = cv2.imread(str(FRAMES_DIR / f"{name}_walkable.png"), cv2.IMREAD_GRAYSCALE)
    if image is None or mask is None:
        raise FileNotFoundError(f"real frame {name!r}: {FRAMES_DIR / name}.png or its _walkable.png is missing")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), mask > 127


def real_frame(name: str) -> LabelledFrame:
    """One of ``REAL_FRAMES`` with its NanoSAM mask."""
    if name not in REAL_FRAMES:
        raise ValueError(f"unknown real frame {name!r}: expected one of {list(REAL_FRAMES)}")
    image, mask = _read(name)
    scene = {"outdoor": "a city sidewalk with parked cars and a kerb",
             "snow": "a cleared sidewalk between snow banks"}[name]
    return LabelledFrame(name=name, image=image, walkable=mask, real=True, source=f"real Go2 frame: {scene}")


def _vanishing_column(mask: np.ndarray) -> float:
    """Column where the walkable region's far end meets the horizon (the path's vanishing point)."""
    top = int(np.argmax(mask.any(axis=1)))
    return float(np.flatnonzero(mask[top]).mean())


def _ground_xz(shape: tuple[int, int], vanish_u: float, ground: FrameGround = FRAME_GROUND,
               supersample: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Lateral (right) and forward ground coordinates in metres of every (sub)pixel below the horizon,
    NaN above it; ``supersample`` splits each pixel into that many per side."""
    h, w = shape
    s = supersample
    v = (np.arange(h * s) + 0.5) / s - 0.5
    u = (np.arange(w * s) + 0.5) / s - 0.5
    below = v - ground.horizon_row_px
    z = np.where(below > 0.5, ground.focal_px * ground.height_m / np.maximum(below, 0.5), np.nan)
    x = (u[None, :] - vanish_u) * z[:, None] / ground.focal_px
    return x, np.broadcast_to(z[:, None], x.shape)


def _area(values: np.ndarray, supersample: int) -> np.ndarray:
    """Average ``supersample`` x ``supersample`` blocks (what a camera pixel integrates)."""
    h, w = values.shape[0] // supersample, values.shape[1] // supersample
    return cv2.resize(values.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)


def _cell_noise(x: np.ndarray, z: np.ndarray, cell_m: float, low: float, high: float, seed: int) -> np.ndarray:
    """A value in [low, high) per ground cell of side ``cell_m`` (a hash of its indices; 1 above the horizon)."""
    ok = np.isfinite(z)
    i = np.floor(np.where(ok, x, 0.0) / cell_m).astype(np.int64)
    j = np.floor(np.where(ok, z, 0.0) / cell_m).astype(np.int64)
    hashed = (i * 73856093) ^ (j * 19349663) ^ (seed * 83492791)
    unit = ((hashed * 2654435761) % 1_000_003) / 1_000_003.0
    return np.where(ok, low + (high - low) * unit, 1.0)


def _luminance_ratio(image: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Each pixel's luminance over the region's median, so a new surface keeps the frame's shading."""
    lum = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return lum / max(float(np.median(lum[region])), 1.0)


def glass_corridor(ground: FrameGround = FRAME_GROUND) -> LabelledFrame:
    """``outdoor`` made an indoor corridor: left of the sidewalk a glass wall (the plane 1.24 m left of the
    camera, 2.6 m tall) that shows the scene behind it darkened and tinted plus its mirror image of the
    corridor (35 %), with mullions every 1.5 m and a 5 cm aluminium profile at its foot; the sidewalk a
    polished floor reflecting the scene mirrored about the horizon (15 % near, 50 % at grazing angles)
    with the specular highlights of four ceiling lights."""
    base = real_frame("outdoor")
    img = base.image.astype(np.float32)
    h, w = base.walkable.shape
    vu = _vanishing_column(base.walkable)
    wall_x_m, wall_top_m, f, vh = -1.24, 2.6, ground.focal_px, ground.horizon_row_px
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    left = u < vu - 0.5
    depth = np.where(left, wall_x_m * f / np.minimum(u - vu, -0.5), 1e9)  # forward distance of the wall hit
    height = ground.height_m - (v - vh) / f * depth
    wall = left & (height > 0.0) & (height < wall_top_m)
    ground_z = np.where(v > vh + 0.5, f * ground.height_m / np.maximum(v - vh, 0.5), np.inf)
    mirror_u = np.where(np.isfinite(ground_z), vu + 2.0 * f * wall_x_m / ground_z - (u - vu), 2.0 * vu - u)
    mirrored = cv2.remap(img, np.clip(mirror_u, 0, w - 1).astype(np.float32), v, cv2.INTER_LINEAR)
    glass = 0.65 * img * np.array([0.55, 0.62, 0.66], np.float32) + 0.35 * mirrored
    mullion = (np.abs(np.mod(depth, 1.5) - 0.75) > 0.75 - 0.025) & (depth > 0.3)
    glass[mullion] = (70.0, 72.0, 78.0)
    glass[height < 0.05] = (95.0, 95.0, 100.0)
    img[wall] = glass[wall]
    walkable = base.walkable & ~wall
    below = np.clip(v - vh, 0.0, None)
    mirror_v = np.clip(2.0 * vh - v, 0, h - 1).astype(np.float32)
    reflected = cv2.remap(img, u, mirror_v, cv2.INTER_LINEAR)
    fresnel = (0.15 + 0.35 * (1.0 - below / (h - 1 - vh)))[..., None]
    floor = (1.0 - fresnel) * img + fresnel * reflected
    x, z = _ground_xz((h, w), vu, ground)
    for light_z_m in (1.2, 2.5, 5.0, 10.0):
        floor += 170.0 * np.nan_to_num(np.exp(-((x + 0.2) / 0.22) ** 2 - ((z - light_z_m) / (0.12 * light_z_m)) ** 2)
                                       )[..., None]
    img[walkable] = floor[walkable]
    return LabelledFrame(name="glass_corridor", image=np.clip(img, 0, 255).astype(np.uint8), walkable=walkable,
                         real=False, source="stand-in from outdoor: glass wall (reflecting the corridor) and a "
                                            "polished floor with reflections and light highlights")


def tiled_plaza(ground: FrameGround = FRAME_GROUND, seed: int = 0) -> LabelledFrame:
    """``outdoor`` with the sidewalk paved in 40 cm tiles of three shades (x0.8, x1.0, x1.15) and 1 cm grout
    lines (x0.55), laid on the fitted ground plane and area-sampled 4 x 4 per pixel."""
    base = real_frame("outdoor")
    s = 4
    x, z = _ground_xz(base.walkable.shape, _vanishing_column(base.walkable), ground, s)
    shade = _cell_noise(x, z, 0.4, 0.0, 3.0, seed)
    factor = np.choose(np.clip(shade.astype(np.int64), 0, 2), [0.8, 1.0, 1.15])
    grout = (np.abs(np.mod(x, 0.4) - 0.2) > 0.195) | (np.abs(np.mod(z, 0.4) - 0.2) > 0.195)
    factor = _area(np.where(np.isfinite(z), np.where(grout, 0.55, factor), 1.0), s)
    img = base.image.astype(np.float32)
    img[base.walkable] *= factor[base.walkable][:, None]
    return LabelledFrame(name="tiled_plaza", image=np.clip(img, 0, 255).astype(np.uint8), walkable=base.walkable,
                         real=False, source="stand-in from outdoor: sidewalk re-textured as 40 cm tiles with grout")


def gravel_path(ground: FrameGround = FRAME_GROUND, seed: int = 0) -> LabelledFrame:
    """``snow`` made a park path: the cleared path beige gravel (3 cm stones, x0.6-1.35), the snow banks
    (bright, bluish-grey pixels below the horizon) grass (1 cm blades, x0.5-1.3), both keeping
    the frame's shading and area-sampled 4 x 4 per pixel."""
    base = real_frame("snow")
    s = 4
    x, z = _ground_xz(base.walkable.shape, _vanishing_column(base.walkable), ground, s)
    stones = _area(_cell_noise(x, z, 0.03, 0.6, 1.35, seed), s)
    blades = _area(_cell_noise(x, z, 0.01, 0.5, 1.3, seed + 1), s)
    lab = cv2.cvtColor(base.image, cv2.COLOR_RGB2LAB).astype(np.float32)
    rows = np.arange(base.walkable.shape[0])[:, None] > ground.horizon_row_px - 6
    chroma = np.hypot(lab[..., 1] - 128.0, lab[..., 2] - 128.0)
    snow = rows & ~base.walkable & (lab[..., 0] > 125) & (chroma < 32)
    snow = cv2.morphologyEx(snow.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    img = base.image.astype(np.float32)
    path_lum = np.clip(_luminance_ratio(base.image, base.walkable), 0.3, 2.0)
    snow_lum = np.clip(_luminance_ratio(base.image, snow), 0.5, 1.5)
    gravel = (path_lum * stones)[..., None] * np.array([168.0, 158.0, 140.0], np.float32)
    grass = (snow_lum * blades)[..., None] * np.array([78.0, 122.0, 46.0], np.float32)
    img[base.walkable] = gravel[base.walkable]
    img[snow] = grass[snow]
    return LabelledFrame(name="gravel_path", image=np.clip(img, 0, 255).astype(np.uint8), walkable=base.walkable,
                         real=False, source="stand-in from snow: path re-textured as gravel, snow banks as grass")


def facing_wall(seed: int = 0) -> LabelledFrame:
    """The camera facing a wall from close: the dark brick facade of ``snow`` (rows 2-41, columns 0-99)
    scaled to fill the frame, with sensor noise (sigma 2). Nothing in it is walkable."""
    base = real_frame("snow")
    h, w = base.walkable.shape
    crop = cv2.resize(base.image[2:42, 0:100], (w, h), interpolation=cv2.INTER_CUBIC).astype(np.float32)
    noise = np.random.default_rng(seed).normal(0.0, 2.0, crop.shape)
    return LabelledFrame(name="facing_wall", image=np.clip(crop + noise, 0, 255).astype(np.uint8),
                         walkable=np.zeros((h, w), dtype=bool), real=False,
                         source="stand-in from snow: a brick facade filling the view")


STAND_INS: dict[str, Callable[[], LabelledFrame]] = {
    "glass_corridor": glass_corridor, "tiled_plaza": tiled_plaza, "gravel_path": gravel_path,
    "facing_wall": facing_wall}
"""The synthetic stand-ins by condition name."""


def all_conditions() -> list[LabelledFrame]:
    """The real frames, then every stand-in."""
    return [real_frame(n) for n in REAL_FRAMES] + [make() for make in STAND_INS.values()]
