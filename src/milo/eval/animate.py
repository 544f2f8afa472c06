"""Animated GIFs of recorded episodes, runs side by side: robot footprint, handler and pedestrians
moving over the map, with their trails (the report's moving counterpart of its trajectory plots).

Pedestrians are drawn where the episode recorded them (``trajectory["pedestrians"]``, the
simulator's positions with its timing shift and give-way offsets), never recomputed from the
scenario's tracks; results written before they were recorded say so on the picture."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from milo.geometry import GO2, body_to_world
from milo.world.model import World
from milo.world.raster import rasterize

_MARGIN_M = 2.5
"""Map border left out of the picture (the raster's margin is 4 m of empty ground)."""


def _base(world: World, res_m: float) -> tuple[np.ndarray, tuple[float, float], float]:
    """(RGB map image with y up, world (x, y) of its lower-left corner, metres per pixel)."""
    raster = rasterize(world)
    rgb = np.full((*raster.labels.shape, 3), 245, np.uint8)
    rgb[raster.labels == 1] = 205
    rgb[raster.labels == 2] = (215, 30, 30)
    m = int(round(_MARGIN_M / raster.res_m))
    rgb = rgb[m:-m, m:-m]
    scale = raster.res_m / res_m
    rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    origin = (raster.origin_xy_m[0] + _MARGIN_M, raster.origin_xy_m[1] + _MARGIN_M)
    return np.ascontiguousarray(rgb[::-1]), origin, res_m


def _px(xy: np.ndarray, origin: tuple[float, float], res_m: float, height: int) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    col = (xy[:, 0] - origin[0]) / res_m
    row = height - 1 - (xy[:, 1] - origin[1]) / res_m
    return np.round(np.stack([col, row], axis=1)).astype(np.int32)


def _panel(base: np.ndarray, origin: tuple[float, float], res: float, world: World, label: str,
           colour: tuple[int, int, int], episode: dict, k: int) -> np.ndarray:
    img = base.copy()
    h = img.shape[0]
    for o in world.obstacles:
        if o.shape == "cylinder":
            cv2.circle(img, tuple(_px(o.center, origin, res, h)[0]), max(1, int(o.radius_m / res)), (26, 60, 255), -1)
        else:
            lx, ly = 0.5 * o.size_m[0], 0.5 * o.size_m[1]
            corners = body_to_world(np.array([*o.center, o.yaw_rad]),
                                    np.array([[lx, ly], [lx, -ly], [-lx, -ly], [-lx, ly]]))
            cv2.fillPoly(img, [_px(corners, origin, res, h)], (26, 60, 255))
    traj = episode["trajectory"]
    robot, handler = np.array(traj["robot"]), np.array(traj["handler"])
    k = min(k, len(robot) - 1)
    t_s = k * traj["dt_s"]
    peds = traj.get("pedestrians") or []
    for x, y, r in peds[k] if k < len(peds) else ():
        if r > 0.0:
            cv2.circle(img, tuple(_px((x, y), origin, res, h)[0]), max(1, int(r / res)), (230, 194, 0), -1)
    cv2.polylines(img, [_px(robot[: k + 1, :2], origin, res, h)], False, colour, 1, cv2.LINE_AA)
    cv2.polylines(img, [_px(handler[: k + 1], origin, res, h)], False, (128, 0, 128), 1, cv2.LINE_AA)
    hl, hw = GO2.half_length_m, GO2.half_width_m
    footprint = body_to_world(robot[k], np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]]))
    cv2.fillPoly(img, [_px(footprint, origin, res, h)], colour)
    cv2.circle(img, tuple(_px(handler[k], origin, res, h)[0]), max(1, int(GO2.handler_radius_m / res)),
               (128, 0, 128), -1)
    cv2.putText(img, f"{label}  t={t_s:4.1f}s", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    if world.pedestrians and not peds:
        cv2.putText(img, "pedestrians not recorded", (4, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return img


def episode_gif(world: World, runs: list[tuple[str, tuple[float, ...], dict]], path: str | Path,
                res_m: float = 0.04, every: int = 2) -> Path:
    """One GIF of one recorded episode per run (label, RGB colour in [0, 1], episode record with a
    trajectory), panels side by side, a frame every ``every`` steps at real-time pace."""
    import imageio.v3 as iio

    base, origin, res = _base(world, res_m)
    runs = [r for r in runs if r[2].get("trajectory")]
    if not runs:
        raise ValueError(f"{world.name}: no episode with a trajectory to animate")
    steps = max(len(e["trajectory"]["robot"]) for _, _, e in runs)
    dt = runs[0][2]["trajectory"]["dt_s"]
    colours = [tuple(int(255 * c) for c in colour[:3]) for _, colour, _ in runs]
    frames = []
    for k in range(0, steps, every):
        panels = [_panel(base, origin, res, world, label, c, e, k)
                  for (label, _, e), c in zip(runs, colours, strict=True)]
        frames.append(np.concatenate([np.pad(p, ((0, 0), (0, 4), (0, 0)), constant_values=255) for p in panels],
                                     axis=1))
    path = Path(path)
    iio.imwrite(path, np.stack(frames), duration=int(1000 * every * dt), loop=0)
    return path
