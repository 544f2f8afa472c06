"""The simulator's ground truth, asked for through one interface instead of read from its arrays: an
env's static world (``GroundTruthMap``) and the true BEV labels of an instant (``true_labels``: the
render kernel with the true walkable ground, no segmentation gaps). Evaluation, the ``sim`` robot
backend and ``render_world`` all measure and draw the world through these."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from milo.geometry import GO2, RobotGeometry
from milo.sim import kernels
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, metres_per_px

if TYPE_CHECKING:
    from milo.sim.env import BatchedGuideDogEnv


@dataclass(frozen=True, kw_only=True)
class GroundTruthMap:
    """One episode's static world as the simulator holds it."""

    grid: np.ndarray
    """(H, W) uint8 ground-map cells, ``grid[row, col]`` covering x from ``origin_xy_m[0] + col * res_m``
    and y from ``origin_xy_m[1] + row * res_m`` (``milo.world.raster.MapRaster``'s convention); values
    ``milo.spec.Label`` and the kernels' ``GROUND_GAP``."""
    origin_xy_m: np.ndarray
    """(2,) world position of the corner of cell [0, 0]."""
    res_m: float
    """Cell side."""
    obstacles: np.ndarray
    """(O, 6) rows kind, cx, cy, yaw, a, b (``milo.sim.env.obstacle_rows``)."""


def ground_truth_map(env: BatchedGuideDogEnv, e: int = 0) -> GroundTruthMap:
    """A copy of env ``e``'s static world now (its segmentation gaps included, marked ``GROUND_GAP``)."""
    return GroundTruthMap(grid=env.grids[env.env_grid[e]].copy(), origin_xy_m=env.grid_origins[e].copy(),
                          res_m=float(env.cfg.map_res_m), obstacles=env.obstacles[e, : env.n_obstacles[e]].copy())


def true_labels(truth: GroundTruthMap, pose: np.ndarray, *, pedestrians: np.ndarray | None = None,
                handler: np.ndarray | None = None, viewport_m: float = DEFAULT_VIEWPORT_M,
                size_px: int = BEV_SIZE_PX, geometry: RobotGeometry = GO2, draw_agents: bool = True) -> np.ndarray:
    """(size_px, size_px) BEV labels of a robot at ``pose`` in ``truth``: gaps shown as the walkable ground
    they are, ``pedestrians`` (P, 3) x, y, radius (radius 0: absent) and, with ``draw_agents``, the
    ``handler`` circle (3,) x, y, radius (None: left out) and the robot's footprint on top."""
    pose = np.asarray(pose, dtype=np.float64)
    n_obs = len(truth.obstacles)
    peds = np.zeros((1, 3)) if pedestrians is None or len(pedestrians) == 0 \
        else np.ascontiguousarray(np.asarray(pedestrians, dtype=np.float64).reshape(-1, 3))
    labels = np.empty((size_px, size_px), dtype=np.uint8)
    kernels.render_labels(
        labels, truth.grid, float(truth.origin_xy_m[0]), float(truth.origin_xy_m[1]), truth.res_m,
        kernels.TRUE_GROUND_LUT, pose[0], pose[1], pose[2], metres_per_px(viewport_m, size_px),
        truth.obstacles if n_obs else np.zeros((1, 6)), n_obs, peds,
        np.zeros(3) if handler is None else np.asarray(handler, dtype=np.float64), pose,
        geometry.half_length_m, geometry.half_width_m, draw_agents)
    return labels
