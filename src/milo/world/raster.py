"""Rasterise a world's paths and walls into a label map with OpenCV."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from milo.spec import MAP_RES_M, WALL_THICKNESS_M, Label  # the contract's values, importable from here too
from milo.world.model import Path, World, polyline_normals

DRAW_STEP_M = 0.25
"""Centre-line spacing used for drawing: finer changes nothing visible, coarser shows facets."""

_SHIFT = 3  # OpenCV fixed-point bits for sub-pixel drawing


@dataclass(frozen=True, kw_only=True)
class MapRaster:
    """A world-aligned label map: ``labels[i, j]`` covers x in [x0 + j*res, ...), y in [y0 + i*res, ...)."""

    labels: np.ndarray
    """(H, W) uint8 with values ``Label.OFFROAD``, ``Label.WALKABLE`` or ``Label.WALL``."""
    origin_xy_m: tuple[float, float]
    res_m: float

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) integer indices of world points (may fall outside the map)."""
        xy = np.asarray(xy, dtype=np.float64)
        col = np.floor((xy[..., 0] - self.origin_xy_m[0]) / self.res_m).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin_xy_m[1]) / self.res_m).astype(np.int64)
        return row, col

    def label_at(self, xy: np.ndarray) -> np.ndarray:
        """Labels at world points; outside the map is off-road."""
        row, col = self.index(xy)
        h, w = self.labels.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        out = np.full(row.shape, Label.OFFROAD, dtype=np.uint8)
        out[inside] = self.labels[row[inside], col[inside]]
        return out


def _to_px(points: np.ndarray, origin: tuple[float, float], res_m: float) -> np.ndarray:
    px = (np.asarray(points) - np.asarray(origin)) / res_m
    return np.round(px * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)


def draw_paths(
    labels: np.ndarray,
    paths: tuple[Path, ...] | list[Path],
    origin_xy_m: tuple[float, float],
    res_m: float,
    wall_thickness_m: float = WALL_THICKNESS_M,
) -> None:
    """Paint walls, then roads over them, into ``labels`` in place.

    Walls run along each path's chosen sides just outside its edge; painting the roads last
    opens the walls wherever another road joins (tee and cross intersections).
    """
    wall_px = max(1, int(round(wall_thickness_m / res_m)))
    lines = [p.centerline(DRAW_STEP_M) for p in paths]
    for path, line in zip(paths, lines, strict=True):
        if path.walls == "none":
            continue
        normals = polyline_normals(line)
        offset = 0.5 * path.width_m + 0.5 * wall_thickness_m
        sides = {"left": (1.0,), "right": (-1.0,), "both": (1.0, -1.0)}[path.walls]
        for sign in sides:
            edge = line + sign * offset * normals
            cv2.polylines(labels, [_to_px(edge, origin_xy_m, res_m)], False, int(Label.WALL),
                          thickness=wall_px, lineType=cv2.LINE_8, shift=_SHIFT)
    for path, line in zip(paths, lines, strict=True):
        width_px = max(1, int(round(path.width_m / res_m)))
        cv2.polylines(labels, [_to_px(line, origin_xy_m, res_m)], False, int(Label.WALKABLE),
                      thickness=width_px, lineType=cv2.LINE_8, shift=_SHIFT)


def rasterize(world: World, res_m: float = MAP_RES_M, margin_m: float = 4.0) -> MapRaster:
    """The label map of ``world``'s paths and walls over its extent."""
    x0, y0, x1, y1 = world.extent(margin_m)
    w = int(np.ceil((x1 - x0) / res_m))
    h = int(np.ceil((y1 - y0) / res_m))
    if w * h > 64_000_000:
        raise ValueError(f"world {world.name!r} is too large to rasterise: {x1 - x0:.0f} x {y1 - y0:.0f} m")
    labels = np.zeros((h, w), dtype=np.uint8)
    draw_paths(labels, world.paths, (x0, y0), res_m)
    return MapRaster(labels=labels, origin_xy_m=(x0, y0), res_m=res_m)
