"""Tileable 2-D Perlin noise: the holes that mimic imperfect walkable-path segmentation."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

GAP_TILE_PX = 512
"""Side of one gap tile in map pixels (a power of two: the kernels wrap with a bit mask)."""


def perlin(size_px: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """(size_px, size_px) Perlin noise in about [-0.7, 0.7] with ``cells`` lattice cells a side, tileable."""
    angles = rng.uniform(0.0, 2.0 * np.pi, (cells, cells))
    grads = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    t = np.arange(size_px) * (cells / size_px)
    i0 = t.astype(np.int64)
    f = t - i0
    i1 = (i0 + 1) % cells
    fy, fx = f[:, None], f[None, :]

    def dot(ri: np.ndarray, ci: np.ndarray, ox: np.ndarray, oy: np.ndarray) -> np.ndarray:
        g = grads[ri[:, None], ci[None, :]]
        return g[..., 0] * ox + g[..., 1] * oy

    n00 = dot(i0, i0, fx, fy)
    n01 = dot(i0, i1, fx - 1.0, fy)
    n10 = dot(i1, i0, fx, fy - 1.0)
    n11 = dot(i1, i1, fx - 1.0, fy - 1.0)
    u = fx * fx * fx * (fx * (fx * 6.0 - 15.0) + 10.0)
    v = fy * fy * fy * (fy * (fy * 6.0 - 15.0) + 10.0)
    top = n00 + u * (n01 - n00)
    bottom = n10 + u * (n11 - n10)
    return top + v * (bottom - top)


@lru_cache(maxsize=4)
def gap_bank(
    n_tiles: int = 8, size_px: int = GAP_TILE_PX, cells: int = 8, seed: int = 20260528
) -> np.ndarray:
    """(n_tiles, size, size) uint8 gap masks with gap fractions from 2 % to 20 %.

    A fixed library (like a texture atlas): episodes differ by which tile they use and where
    they sample it, so drawing a world costs nothing here and stays deterministic.
    """
    if size_px & (size_px - 1):
        raise ValueError(f"gap tile size must be a power of two, got {size_px}")
    rng = np.random.default_rng(seed)
    out = np.empty((n_tiles, size_px, size_px), dtype=np.uint8)
    fractions = np.linspace(0.02, 0.20, n_tiles)
    for k in range(n_tiles):
        noise = perlin(size_px, cells, rng) + 0.5 * perlin(size_px, 2 * cells, rng)
        flat = noise.ravel()
        kth = int((1.0 - fractions[k]) * (flat.size - 1))
        out[k] = noise > np.partition(flat, kth)[kth]
    out.setflags(write=False)
    return out
