"""The weight-free default walkable segmenter: seeded region growing in Lab colour with an edge barrier.

The seed is the ground just in front of the robot (a band at the bottom centre of the image, where
the camera's footprint region lies when the robot stands on a path). A pixel is walkable when it
is connected to the seed through pixels that have the seed's colour (robust statistics, a wider
tolerance in lightness than in hue, for shadows, sun and snow glare) and do not lie on an edge
stronger than the seed's own texture: kerbs, the feet of walls and the borders of snow banks stop
the growth even where both sides have the same grey, while gravel or tiled ground, whose seed is
itself full of edges, raises the barrier; highlights and reflections on a polished floor, brighter
than the seed with its hue, cross it. The growth runs at a working resolution of about 360 px across
(the size of the Go2 camera's frames in the paper's figure), so the thresholds mean the same on
every camera; the border is then refined at full resolution by colour.

The seed assumes the robot stands on the path. Where it does not (the pair has stepped onto a lawn
beside it), the ground in front is the lawn, and a segmenter without memory would call the lawn
walkable and the path not, from then on. So the segmenter remembers the colour of the ground it has
walked on (the seeds of its last frames): a seed whose hue differs from it is not trusted, and the
region grows instead from the remembered ground's colour where it is seen in the lower part of the
image (none seen: nothing is walkable). A new ground colour that persists (the path really changes
from asphalt to brick) is learnt once the remembered one has been out of view for ``relearn_frames``
frames. ``reset()`` forgets it (a new run).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from milo.perception.segmentation import SegmentationResult, check_rgb


@dataclass(frozen=True, kw_only=True)
class GroundSeedConfig:
    """Region growing from the ground in front of the robot; pixel sizes at the working resolution."""

    work_width_px: int = 360
    """Frames wider than 1.25 times this are grown at this width (area-averaged) and refined at full size."""
    median_px: int = 3
    """Median filter before the colour conversion (sensor noise and compression artefacts)."""
    seed_top_fraction: float = 0.86
    """The seed band spans from this fraction of the image height to the bottom row..."""
    seed_half_width_fraction: float = 0.12
    """...and this fraction of the width either side of the centre."""
    spread_factor: float = 4.0
    """A pixel has the seed's colour within this many robust standard deviations (1.4826 x the median absolute
    deviation) of the seed's median, per Lab channel..."""
    min_tolerance_l: float = 45.0
    """...or within this many lightness units (OpenCV's 8-bit Lab, 0-255), whichever is larger..."""
    min_tolerance_ab: float = 12.0
    """...and this many units in a and b."""
    edge_min_lab_per_px: float = 5.0
    """A pixel whose Lab gradient (Sobel, per pixel) exceeds this is a barrier..."""
    edge_seed_factor: float = 2.0
    """...unless the seed's own texture is rougher: then the barrier is this factor times the seed's..."""
    edge_seed_quantile: float = 75.0
    """...gradient percentile."""
    highlight_l: float = 10.0
    """Pixels of the seed's colour more than this brighter than its median cross edges: a specular highlight or a
    reflection on a polished or wet floor is brighter with the same hue; the lightness tolerance still bounds
    them (snow beside asphalt is far brighter)."""
    bridge_passes: int = 1
    """Passes that let the region cross thin barriers (a tile's edge across a strip of ground beside a person)
    into pixels of the seed's colour..."""
    bridge_px: int = 3
    """...up to this wide minus one."""
    close_px: int = 5
    """Morphological closing of the grown region."""
    max_hole_fraction: float = 0.01
    """Enclosed holes smaller than this share of the image are filled."""
    top_band_fraction: float = 0.1
    """A region covering more than ``wall_cover_fraction`` of this top band of the image is not ground (a wall
    or an object fills the view: ground seen by a forward camera ends below the horizon): the mask is empty."""
    wall_cover_fraction: float = 0.5
    """See ``top_band_fraction``."""
    refine_px: int = 2
    """At full resolution, pixels within this distance of the grown border are decided by colour alone."""
    memory_frames: int = 8
    """The ground walked on is the median seed colour of this many trusted frames (2 s at the camera's
    4 Hz); 0: no memory (every frame on its own, as for single pictures)."""
    memory_max_hue_shift: float = 15.0
    """A seed whose a or b (hue) differs from the remembered ground by more than this is not trusted
    (the synthetic path and lawn differ by ~30, sunlit and shaded asphalt by less than 5)..."""
    relearn_frames: int = 4
    """...unless the remembered ground has been out of view for this many frames in a row (1 s): then the
    ground under the robot is the new ground (the path changed from asphalt to brick)."""
    memory_min_in_view: float = 0.02
    """The remembered ground is in view when it covers at least this share of the image below
    ``memory_seed_top_fraction``."""
    memory_seed_top_fraction: float = 0.6
    """An untrusted seed is replaced by the pixels of the remembered colour below this fraction of the
    image height."""


class GroundSeedSegmenter:
    """Weight-free default (``milo perceive --segmenter ground``): region growing from the ground in front of
    the robot by colour, stopped at edges. Flagged degraded: it has no notion of 'sidewalk' beyond 'looks
    like the ground under the robot and is not cut off from it by an edge'."""

    name = "ground-seed"

    def __init__(self, config: GroundSeedConfig | None = None) -> None:
        self.config = config or GroundSeedConfig()
        self._memory: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=max(1, self.config.memory_frames))
        self._untrusted = 0

    def reset(self) -> None:
        """Forget the ground walked on (a new run, another place)."""
        self._memory.clear()
        self._untrusted = 0

    def _remembered(self, lab: np.ndarray, seed: np.ndarray, centre: np.ndarray,
                    tolerance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The seed, its colour and tolerance to grow from: this frame's when its hue matches the ground
        walked on (then remembered), else the remembered ground's, seeded where it is seen low in the image."""
        cfg = self.config
        if cfg.memory_frames <= 0:
            return seed, centre, tolerance
        if self._memory:
            known = np.median(np.stack([c for c, _ in self._memory]), axis=0)
            if np.abs(centre[1:] - known[1:]).max() > cfg.memory_max_hue_shift:
                known_tol = np.median(np.stack([t for _, t in self._memory]), axis=0)
                low = np.zeros_like(seed)
                low[int(cfg.memory_seed_top_fraction * seed.shape[0]):] = True
                known_seed = low & _similar(lab, known, known_tol)
                in_view = known_seed.sum() >= cfg.memory_min_in_view * low.sum()
                self._untrusted = 0 if in_view else self._untrusted + 1
                if in_view or self._untrusted < cfg.relearn_frames:
                    return known_seed, known, known_tol
                self._memory.clear()
        self._untrusted = 0
        self._memory.append((centre, tolerance))
        return seed, centre, tolerance

    def segment(self, image: np.ndarray) -> SegmentationResult:
        image = check_rgb(image, "ground-seed segmentation")
        cfg = self.config
        h_full, w_full = image.shape[:2]
        scale = cfg.work_width_px / w_full if w_full > 1.25 * cfg.work_width_px else 1.0
        work = image if scale == 1.0 else cv2.resize(image, (round(w_full * scale), round(h_full * scale)),
                                                     interpolation=cv2.INTER_AREA)
        h, w = work.shape[:2]
        lab = _lab(work, cfg.median_px)
        seed = np.zeros((h, w), dtype=bool)
        seed[int(cfg.seed_top_fraction * h):, int((0.5 - cfg.seed_half_width_fraction) * w):
             int((0.5 + cfg.seed_half_width_fraction) * w) + 1] = True
        centre, tolerance = _seed_colour(lab[seed], cfg)
        seed, centre, tolerance = self._remembered(lab, seed, centre, tolerance)
        if not seed.any():
            return SegmentationResult(mask=np.zeros((h_full, w_full), dtype=bool), method=self.name, degraded=True)
        gradient = _gradient(lab)
        barrier = max(cfg.edge_min_lab_per_px, cfg.edge_seed_factor * np.percentile(gradient[seed],
                                                                                    cfg.edge_seed_quantile))
        similar = _similar(lab, centre, tolerance)
        grow = similar & ((gradient < barrier) | (lab[..., 0] > centre[0] + cfg.highlight_l))
        region = _seeded(grow, seed)
        for _ in range(cfg.bridge_passes):
            region = _seeded(grow, _dilate(region, cfg.bridge_px) & similar)
        region = _fill_holes(_close(region, cfg.close_px), cfg.max_hole_fraction)
        if region[:max(1, int(cfg.top_band_fraction * h))].mean() > cfg.wall_cover_fraction:
            region[:] = False
        if scale != 1.0:
            region = self._refine(image, region, centre, tolerance, scale)
        return SegmentationResult(mask=region, method=self.name, degraded=True)

    def _refine(self, image: np.ndarray, region: np.ndarray, centre: np.ndarray, tolerance: np.ndarray,
                scale: float) -> np.ndarray:
        """``region`` (working resolution) at the size of ``image``: its interior kept, a band of ``refine_px``
        working pixels either side of its border decided by the seed's colour at full resolution (Gaussian
        smoothing over the working pixel's footprint)."""
        cfg = self.config
        h, w = image.shape[:2]
        up = cv2.resize(region.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) > 0.5
        if not up.any():
            return up
        r = max(1, round(cfg.refine_px / scale))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        u8 = up.astype(np.uint8)
        inner = cv2.erode(u8, disc) > 0
        band = (cv2.dilate(u8, disc) > 0) & ~inner
        k = round(1.0 / scale) | 1
        colours = cv2.GaussianBlur(image, (k, k), 0)[band]
        lab = cv2.cvtColor(colours[None], cv2.COLOR_RGB2LAB)[0].astype(np.float32)
        inner[band] = (np.abs(lab - centre) <= tolerance).all(axis=1)
        return _fill_holes(_close(inner, round(cfg.close_px / scale) | 1), cfg.max_hole_fraction)


def _lab(image: np.ndarray, median_px: int) -> np.ndarray:
    """(H, W, 3) float32 Lab (OpenCV's 8-bit scale) of a median-filtered RGB image."""
    smooth = cv2.medianBlur(image, median_px) if median_px > 1 else image
    return cv2.cvtColor(smooth, cv2.COLOR_RGB2LAB).astype(np.float32)


def _seed_colour(pixels: np.ndarray, cfg: GroundSeedConfig) -> tuple[np.ndarray, np.ndarray]:
    """The seed's median Lab colour and the per-channel tolerance around it (robust to a stray object or a
    highlight in the seed band)."""
    centre = np.median(pixels, axis=0)
    sigma = 1.4826 * np.median(np.abs(pixels - centre), axis=0)
    floor = np.array([cfg.min_tolerance_l, cfg.min_tolerance_ab, cfg.min_tolerance_ab], dtype=np.float32)
    return centre, np.maximum(cfg.spread_factor * sigma, floor)


def _similar(lab: np.ndarray, centre: np.ndarray, tolerance: np.ndarray) -> np.ndarray:
    """(H, W) bool: every channel within its tolerance of the seed's colour."""
    return (np.abs(lab - centre) <= tolerance).all(axis=2)


def _gradient(lab: np.ndarray) -> np.ndarray:
    """(H, W) float32 Lab gradient magnitude in units per pixel (Sobel over all three channels)."""
    total = np.zeros(lab.shape[:2], dtype=np.float32)
    for c in range(3):
        gx = cv2.Sobel(lab[..., c], cv2.CV_32F, 1, 0)
        gy = cv2.Sobel(lab[..., c], cv2.CV_32F, 0, 1)
        total += gx * gx + gy * gy
    return np.sqrt(total) / 8.0  # the 3 x 3 Sobel weighs a unit step by 8


def _seeded(grow: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """The 4-connected regions of ``grow`` that hold a seed pixel."""
    _, labels = cv2.connectedComponents(grow.astype(np.uint8), connectivity=4)
    keep = np.zeros(labels.max() + 1, dtype=bool)
    keep[labels[seed & grow]] = True
    keep[0] = False
    return keep[labels]


def _dilate(mask: np.ndarray, size_px: int) -> np.ndarray:
    return cv2.dilate(mask.astype(np.uint8), np.ones((size_px, size_px), np.uint8)) > 0


def _close(mask: np.ndarray, size_px: int) -> np.ndarray:
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, disc) > 0


def _fill_holes(mask: np.ndarray, max_fraction: float) -> np.ndarray:
    """``mask`` with its enclosed holes (4-connected, touching no image border) smaller than ``max_fraction`` of
    the image filled."""
    n, labels = cv2.connectedComponents((~mask).astype(np.uint8), connectivity=4)
    area = np.bincount(labels.ravel(), minlength=n)
    border = np.zeros(n, dtype=bool)
    border[np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])] = True
    fill = ~border & (area < max_fraction * mask.size)
    fill[0] = False
    return mask | fill[labels]
