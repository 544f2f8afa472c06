"""The weight-free default segmenter before ``milo.perception.ground`` replaced it (commit d447d99,
``ColourSeedSegmenter`` of ``milo/perception/segmentation.py`` with its config and kernels, verbatim), so that
``bench/real_frames.py`` measures the old and the new default in the same run even after the source changes."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from milo.perception.segmentation import SegmentationResult, check_rgb, prompt_points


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
        half = cfg.patch_px // 2
        boxes = np.empty((len(pts), 2, 3), dtype=np.uint8)
        for n, (u, v) in enumerate(pts):
            patch = lab[max(0, v - half):v + half + 1, max(0, u - half):u + half + 1].reshape(-1, 3).astype(np.float32)
            mean, std = patch.mean(axis=0), patch.std(axis=0)
            tol = np.maximum(cfg.tolerance * std, cfg.min_tolerance_lab)
            boxes[n, 0] = np.clip(np.ceil(mean - tol), 0, 255).astype(np.uint8)
            boxes[n, 1] = np.clip(np.floor(mean + tol), 0, 255).astype(np.uint8)
        near = np.empty((h, w), dtype=np.uint8)
        nonempty = (boxes[:, 0] <= boxes[:, 1]).all(axis=1)  # a box with low > high matches nothing
        _in_boxes(lab.reshape(-1), boxes[nonempty], near.reshape(-1))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px))
        near = cv2.morphologyEx(near, cv2.MORPH_CLOSE, kernel)
        seeds = np.array([(v % h, u % w) for u, v in pts if near[v, u]], dtype=np.int64).reshape(-1, 2)
        mask = np.empty((h, w), dtype=bool)
        _grow_and_fill(near, seeds, cfg.max_hole_fraction * h * w, mask)
        return SegmentationResult(mask=mask, method=self.name, degraded=True)


@njit(cache=True, nogil=True)
def _in_boxes(lab, boxes, out):
    """``out`` (H * W) = 1 where the pixel of ``lab`` (H * W * 3) lies in any of the colour boxes (K, 2
    low/high, 3; low <= high), else 0: ``cv2.inRange`` per box, or-ed. One pass per box, each
    channel's range test as one unsigned comparison, so that LLVM vectorises it."""
    out[:] = 0
    for k in range(len(boxes)):
        l0, a0, b0 = boxes[k, 0, 0], boxes[k, 0, 1], boxes[k, 0, 2]
        dl, da, db = np.uint8(boxes[k, 1, 0] - l0), np.uint8(boxes[k, 1, 1] - a0), np.uint8(boxes[k, 1, 2] - b0)
        for p in range(len(out)):
            out[p] |= np.uint8((np.uint8(lab[3 * p] - l0) <= dl) & (np.uint8(lab[3 * p + 1] - a0) <= da)
                               & (np.uint8(lab[3 * p + 2] - b0) <= db))


@njit(cache=True, inline="always")
def _root(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def _link_rows(start, end, row_begin, parent):
    """Union (4-connectivity) the runs of each row with the overlapping runs of the row above."""
    for r in range(1, len(row_begin) - 1):
        i, i_end, j, j_end = row_begin[r - 1], row_begin[r], row_begin[r], row_begin[r + 1]
        while i < i_end and j < j_end:
            if start[i] < end[j] and start[j] < end[i]:
                a, b = _root(parent, i), _root(parent, j)
                parent[max(a, b)] = min(a, b)
            if end[i] < end[j]:
                i += 1
            else:
                j += 1


@njit(cache=True, nogil=True)
def _grow_and_fill(near, seeds, max_hole_px, out):
    """The walkable mask into ``out``: the 4-connected regions of ``near`` holding a seed pixel (R, 2 row,
    column), with their enclosed holes (4-connected non-mask regions touching no image border)
    smaller than ``max_hole_px`` filled. On runs of equal pixels per row, linked row to row."""
    h, w = near.shape
    cap = h * (w // 2 + 1)
    start, end, row = np.empty(cap, np.int32), np.empty(cap, np.int32), np.empty(cap, np.int32)
    row_begin = np.empty(h + 1, np.int64)
    n = 0
    for r in range(h):
        row_begin[r] = n
        c = 0
        while c < w:
            if near[r, c]:
                s = c
                while c < w and near[r, c]:
                    c += 1
                start[n], end[n], row[n] = s, c, r
                n += 1
            c += 1
    row_begin[h] = n
    parent = np.arange(n)
    _link_rows(start, end, row_begin, parent)
    seeded = np.zeros(n, dtype=np.bool_)
    for k in range(len(seeds)):
        r, c = seeds[k, 0], seeds[k, 1]
        for q in range(row_begin[r], row_begin[r + 1]):
            if start[q] <= c < end[q]:
                seeded[_root(parent, q)] = True
    # the gaps between the mask's runs, and their regions
    gap_start, gap_end = np.empty(cap + h, np.int32), np.empty(cap + h, np.int32)
    gap_begin = np.empty(h + 1, np.int64)
    out[:] = False
    m = 0
    for r in range(h):
        gap_begin[r] = m
        prev = 0
        for q in range(row_begin[r], row_begin[r + 1]):
            if seeded[_root(parent, q)]:
                out[r, start[q]:end[q]] = True
                if start[q] > prev:
                    gap_start[m], gap_end[m] = prev, start[q]
                    m += 1
                prev = end[q]
        if prev < w:
            gap_start[m], gap_end[m] = prev, w
            m += 1
    gap_begin[h] = m
    gap_parent = np.arange(m)
    _link_rows(gap_start, gap_end, gap_begin, gap_parent)
    area = np.zeros(m, np.int64)
    border = np.zeros(m, np.bool_)
    for r in range(h):
        for q in range(gap_begin[r], gap_begin[r + 1]):
            g = _root(gap_parent, q)
            area[g] += gap_end[q] - gap_start[q]
            border[g] |= r == 0 or r == h - 1 or gap_start[q] == 0 or gap_end[q] == w
    for r in range(h):
        for q in range(gap_begin[r], gap_begin[r + 1]):
            g = _root(gap_parent, q)
            if not border[g] and area[g] < max_hole_px:
                out[r, gap_start[q]:gap_end[q]] = True
