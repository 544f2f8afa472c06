"""Walkable-ground segmentation behind one interface.

Every segmenter takes a rectified RGB frame and returns a boolean mask of walkable ground. The
prompt-based ones (SAM family, and the weight-free default) are seeded from points near the
lower centre of the image, assuming the robot stands on and faces a walkable path (the paper's
NanoSAM set-up). The model-backed segmenters live in ``milo.perception.models``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from milo.perception.errors import PerceptionInputError


@dataclass(frozen=True, kw_only=True)
class SegmentationResult:
    """A walkable mask and how it was made."""

    mask: np.ndarray
    """(H, W) bool, True on walkable ground."""
    method: str
    """Segmenter that produced it."""
    degraded: bool
    """True when made without a learned model (the weight-free fallback)."""


class WalkableSegmenter(Protocol):
    """Anything that turns a rectified RGB frame into a walkable mask."""

    name: str
    """Short name used in reports."""

    def segment(self, image: np.ndarray) -> SegmentationResult:
        """(H, W, 3) uint8 RGB -> walkable mask."""
        ...


def check_rgb(image: np.ndarray, where: str) -> np.ndarray:
    """Return ``image`` if it is an (H, W, 3) uint8 RGB frame, else raise ``PerceptionInputError``."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 16:
        raise PerceptionInputError(f"{where}: expected an (H, W, 3) uint8 RGB frame, got {image.shape} {image.dtype}")
    return image


def prompt_points(width_px: int, height_px: int, count: int = 3, row_fraction: float = 0.92,
                  spread_fraction: float = 0.12) -> np.ndarray:
    """(count, 2) integer (u, v) prompt points on a horizontal line near the lower centre of the image."""
    v = int(round(row_fraction * (height_px - 1)))
    offsets = np.linspace(-spread_fraction, spread_fraction, count) if count > 1 else np.zeros(1)
    u = np.round((0.5 + offsets) * (width_px - 1)).astype(int)
    return np.stack([u, np.full(count, v)], axis=1)


@dataclass(frozen=True, kw_only=True)
class ColourSeedConfig:
    """Colour region growing from the prompt points."""

    blur_px: int = 7
    """Gaussian blur kernel that averages out the ground's texture before comparing colours."""
    patch_px: int = 21
    """Side of the square patch around each prompt point whose colours form the seed model."""
    tolerance: float = 3.0
    """A pixel joins when its Lab distance to a seed's mean is within this many seed standard deviations..."""
    min_tolerance_lab: float = 12.0
    """...or this many Lab units, whichever is larger."""
    close_px: int = 9
    """Morphological closing that smooths the mask's border."""
    max_hole_fraction: float = 0.01
    """Enclosed holes smaller than this share of the image (texture outliers) are filled."""


class ColourSeedSegmenter:
    """Weight-free default: grows the walkable region from the prompt points by colour similarity,
    keeping only regions connected to a seed. Flagged degraded: it has no notion of 'sidewalk'
    beyond 'looks like the ground under the robot'."""

    name = "colour-seed"

    def __init__(self, config: ColourSeedConfig | None = None, points: np.ndarray | None = None) -> None:
        self.config = config or ColourSeedConfig()
        self.points = points

    def segment(self, image: np.ndarray) -> SegmentationResult:
        image = check_rgb(image, "colour-seed segmentation")
        cfg = self.config
        h, w = image.shape[:2]
        pts = prompt_points(w, h) if self.points is None else np.asarray(self.points, dtype=int)
        k = cfg.blur_px | 1
        lab = cv2.cvtColor(cv2.GaussianBlur(image, (k, k), 0), cv2.COLOR_RGB2LAB)
        near = np.zeros((h, w), dtype=np.uint8)
        half = cfg.patch_px // 2
        for u, v in pts:
            patch = lab[max(0, v - half):v + half + 1, max(0, u - half):u + half + 1].reshape(-1, 3).astype(np.float32)
            mean, std = patch.mean(axis=0), patch.std(axis=0)
            tol = np.maximum(cfg.tolerance * std, cfg.min_tolerance_lab)
            lo = np.clip(np.ceil(mean - tol), 0, 255).astype(np.uint8)
            hi = np.clip(np.floor(mean + tol), 0, 255).astype(np.uint8)
            near |= cv2.inRange(lab, lo, hi)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px))
        near_u8 = cv2.morphologyEx((near > 0).astype(np.uint8), cv2.MORPH_CLOSE, kernel)
        _, comp = cv2.connectedComponents(near_u8, connectivity=4)
        seeds = {int(comp[v, u]) for u, v in pts if near_u8[v, u]}
        seeds.discard(0)
        mask = np.isin(comp, list(seeds)) if seeds else np.zeros((h, w), dtype=bool)
        return SegmentationResult(mask=_fill_holes(mask, cfg.max_hole_fraction), method=self.name, degraded=True)


def _fill_holes(mask: np.ndarray, max_fraction: float) -> np.ndarray:
    """Fill the non-mask regions that touch no image border and are smaller than ``max_fraction`` of it."""
    _, comp, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    h, w = mask.shape
    x, y, bw, bh, area = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3], stats[:, 4]
    inner = (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h) & (area < max_fraction * h * w)
    inner[0] = False
    return mask | inner[comp]

