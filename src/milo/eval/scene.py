"""Ground-truth geometry of one episode's world: synthetic LiDAR points and exact clearances.

Built once per episode from the simulator's map and entity arrays, so every number the
evaluation reports is measured on the world itself, not on rendered pixels:
- walls: the map's wall cells (a Euclidean distance transform gives clearances);
- obstacles: analytic distances to oriented boxes and cylinders;
- pedestrians: circles at their current positions.
The robot is its footprint rectangle (distances from its boundary), the handler its circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from milo.geometry import GO2, RobotGeometry, body_to_world, distance_to_occupied_px, world_to_body
from milo.nav.safety import footprint_distance
from milo.sim.kernels import GROUND_GAP
from milo.spec import Label

CLEARANCE_KINDS: tuple[str, ...] = ("wall", "obstacle", "pedestrian")
"""Kinds of things clearances are measured to, in column order of ``SceneGeometry.clearances``."""


@dataclass(frozen=True, kw_only=True)
class LidarConfig:
    """The synthetic LiDAR: outlines of walls, obstacles and pedestrians near the robot."""

    range_m: float = 3.0
    """Points farther than this from the robot centre are dropped."""
    spacing_m: float = 0.05
    """Spacing of points on obstacle and pedestrian outlines."""
    wall_stride_cells: int = 2
    """Keep every k-th wall cell along each map axis (the Go2's map has 10 cm voxels)."""


def _box_points(o: np.ndarray, spacing_m: float) -> np.ndarray:
    """Outline points of an entity row (kind, cx, cy, yaw, a, b) in the world frame."""
    kind, cx, cy, yaw, a, b = o
    if kind == 1.0:
        n = max(8, int(np.ceil(2 * np.pi * a / spacing_m)))
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return np.stack([cx + a * np.cos(t), cy + a * np.sin(t)], axis=1)
    u = np.linspace(-1.0, 1.0, max(2, int(np.ceil(2 * a / spacing_m)) + 1))
    v = np.linspace(-1.0, 1.0, max(2, int(np.ceil(2 * b / spacing_m)) + 1))
    local = np.concatenate([np.stack([a * u, np.full_like(u, b)], 1), np.stack([a * u, np.full_like(u, -b)], 1),
                            np.stack([np.full_like(v, a), b * v], 1), np.stack([np.full_like(v, -a), b * v], 1)])
    return body_to_world(np.array([cx, cy, yaw]), local)


def _footprint_outline(geometry: RobotGeometry, spacing_m: float = 0.025) -> np.ndarray:
    """Body-frame points on the footprint boundary (closest points of disjoint convex sets lie on it)."""
    return _box_points(np.array([0.0, 0.0, 0.0, 0.0, geometry.half_length_m, geometry.half_width_m]), spacing_m)


def obstacle_distance(points_xy: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(M, K) distances from world points to entity rows (kind, cx, cy, yaw, a, b); 0 inside."""
    if len(obstacles) == 0:
        return np.full((len(points_xy), 0), np.inf)
    local = world_to_body(obstacles[None, :, 1:4], points_xy[:, None, :])
    lx, ly = local[..., 0], local[..., 1]
    box = np.hypot(np.maximum(np.abs(lx) - obstacles[:, 4], 0), np.maximum(np.abs(ly) - obstacles[:, 5], 0))
    disc = np.maximum(np.hypot(lx, ly) - obstacles[:, 4], 0)
    return np.where(obstacles[:, 0] == 1.0, disc, box)


class SceneGeometry:
    """One world's walls, walkable ground and static obstacles, with the queries the eval needs."""

    def __init__(
        self,
        grid: np.ndarray,
        origin_xy_m: tuple[float, float] | np.ndarray,
        res_m: float,
        obstacles: np.ndarray,
        geometry: RobotGeometry = GO2,
        lidar: LidarConfig | None = None,
    ) -> None:
        self.grid = grid
        self.origin = np.asarray(origin_xy_m, dtype=np.float64)
        self.res_m = float(res_m)
        self.obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 6)
        self.geometry = geometry
        self.lidar = lidar or LidarConfig()
        self.walkable = (grid == Label.WALKABLE) | (grid == GROUND_GAP)
        wall = grid == Label.WALL
        # distance from each cell centre to the nearest wall cell's edge
        self.wall_dist_m = np.maximum(distance_to_occupied_px(wall) * self.res_m - 0.5 * self.res_m, 0.0)
        k = self.lidar.wall_stride_cells
        rows, cols = np.nonzero(wall[::k, ::k])
        self.wall_xy = self.origin + (np.stack([cols, rows], axis=1) * k + 0.5) * self.res_m
        outlines = [_box_points(o, self.lidar.spacing_m) for o in self.obstacles]
        self.obstacle_xy = np.concatenate(outlines) if outlines else np.zeros((0, 2))
        self._outline = _footprint_outline(geometry)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ij = np.floor((np.asarray(xy) - self.origin) / self.res_m).astype(np.int64)
        h, w = self.grid.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
        return np.clip(ij[..., 1], 0, h - 1), np.clip(ij[..., 0], 0, w - 1), inside

    def on_walkable(self, xy: np.ndarray) -> np.ndarray:
        """Whether world points lie on the true walkable ground (segmentation gaps count as walkable)."""
        r, c, inside = self._cells(xy)
        return self.walkable[r, c] & inside

    def wall_distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from world points to the nearest wall; outside the map: inf (no walls there)."""
        r, c, inside = self._cells(xy)
        return np.where(inside, self.wall_dist_m[r, c], np.inf)

    def lidar_points(self, pose: np.ndarray, peds: np.ndarray) -> np.ndarray:
        """(N, 2) body-frame points of walls, obstacle outlines and pedestrians within range."""
        rng = self.lidar.range_m
        parts = [self.wall_xy, self.obstacle_xy]
        for x, y, r in np.asarray(peds).reshape(-1, 3):
            if r > 0:
                n = max(8, int(np.ceil(2 * np.pi * r / self.lidar.spacing_m)))
                t = np.linspace(0, 2 * np.pi, n, endpoint=False)
                parts.append(np.stack([x + r * np.cos(t), y + r * np.sin(t)], axis=1))
        pts = np.concatenate(parts)
        near = np.abs(pts - pose[:2]).max(axis=1) <= rng
        body = world_to_body(pose, pts[near])
        return body[np.hypot(body[:, 0], body[:, 1]) <= rng]

    def clearances(self, pose: np.ndarray, handler_xy: np.ndarray, peds: np.ndarray) -> np.ndarray:
        """(2, 3) minimum distances of (robot footprint, handler circle) to (walls, obstacles,
        pedestrians); 0 when touching or overlapping, inf when there is no such thing."""
        out = np.full((2, 3), np.inf)
        outline = body_to_world(pose, self._outline)
        hr = self.geometry.handler_radius_m
        handler = np.asarray(handler_xy, dtype=np.float64).reshape(1, 2)
        out[0, 0] = self.wall_distance(outline).min()
        out[1, 0] = max(float(self.wall_distance(handler)[0]) - hr, 0.0)
        if len(self.obstacles):
            inside = np.abs(world_to_body(pose, self.obstacles[:, 1:3])) <= (self.geometry.half_length_m,
                                                                              self.geometry.half_width_m)
            out[0, 1] = 0.0 if inside.all(axis=1).any() else obstacle_distance(outline, self.obstacles).min()
            out[1, 1] = max(float(obstacle_distance(handler, self.obstacles).min()) - hr, 0.0)
        present = np.asarray(peds).reshape(-1, 3)
        present = present[present[:, 2] > 0]
        if len(present):
            d, _ = footprint_distance(world_to_body(pose, present[:, :2]), self.geometry.half_length_m,
                                      self.geometry.half_width_m)
            out[0, 2] = max(float((d - present[:, 2]).min()), 0.0)
            out[1, 2] = max(float((np.hypot(*(present[:, :2] - handler).T) - present[:, 2] - hr).min()), 0.0)
        return out
