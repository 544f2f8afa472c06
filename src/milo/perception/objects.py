"""LiDAR occupancy -> walls, objects and pedestrians (the weight-free detector, and the 3-D geometry
that camera detections are linked to).

Occupied cells are grouped into clusters. A long cluster is a wall; a tall, narrow one seen in
the latest sweep is a pedestrian (its centre fitted to the sweep's points); anything else is an
object whose footprint is fitted as a circle or an oriented rectangle, whichever explains the
surface points better.

LiDAR sees surfaces, the BEV draws solids: a wall cell becomes a band one voxel thick starting
at the observed surface and extending away from the robot, the same convention as the
simulator's walls (drawn from the path edge outward, ``milo.spec.WALL_BAND_M`` thick).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from numba import njit

from milo.geometry import world_to_body
from milo.perception.voxel import Occupancy
from milo.spec import WALL_BAND_M


@dataclass(frozen=True, kw_only=True)
class ClusterConfig:
    """Thresholds that sort occupancy clusters into walls, objects and pedestrians."""

    wall_min_extent_m: float = 1.0
    """Clusters longer than this are walls..."""
    object_max_extent_m: float = 2.5
    """...unless they are at most this long and at least ``object_min_thickness_m`` thick (a planter or
    bench seen from two sides; a wall seen now is a thin line)."""
    object_min_thickness_m: float = 0.25
    """See ``object_max_extent_m``."""
    wall_thickness_m: float = WALL_BAND_M
    """Thickness of the band painted behind an observed wall surface (as thick as the simulator draws walls)."""
    disc_residual_ratio: float = 0.5
    """An object is a disc only where its circle fits at most this share of the rectangle's residual (a
    rectangle's corner seen from its diagonal fits a circle almost as well as its own box)."""
    pedestrian_min_height_m: float = 1.3
    """Pedestrian clusters reach at least this high above the ground."""
    pedestrian_max_extent_m: float = 0.8
    """Pedestrian clusters are at most this long."""
    pedestrian_radius_m: float = 0.25
    """Radius given to a pedestrian in the BEV (and the prior of its circle fit)."""
    track_gate_m: float = 0.6
    """A cluster this close to a pedestrian of the previous sweep stays a pedestrian, however little of
    it the LiDAR sees (near the robot the rings no longer reach a person's head)."""
    track_min_height_m: float = 0.3
    """...as long as it is at least this tall."""
    pedestrian_max_height_m: float = 1.78
    """Clusters reaching higher than a person are walls (walls reach the map's upper threshold, 1.9 m),
    however short the part of them seen."""
    person_split_m: float = 0.6
    """Fresh groups that may hold several people are split into pieces about this long..."""
    group_min_thickness_m: float = 0.15
    """...when they are at least this thick (a wall seen now is a thin line)."""
    trail_max_fresh_share: float = 0.3
    """A long cluster with people in it whose other cells are mostly unseen now is their trail."""
    min_point_height_m: float = 0.15
    """Sweep points lower than this (odom z) are ground and left out of pedestrian fits."""
    fresh_s: float = 0.05
    """A cell hit within this time of the latest sweep counts as seen now."""
    min_object_thickness_m: float = 0.10
    """A rectangle fitted to a single visible face is grown away from the robot to at least this."""


@dataclass(frozen=True, kw_only=True)
class ObjectEstimate:
    """An obstacle's footprint in odom: an oriented box or a disc."""

    shape: Literal["box", "disc"]
    """Footprint kind."""
    center_xy_m: tuple[float, float]
    """Footprint centre (odom)."""
    yaw_rad: float = 0.0
    """Box orientation (odom)."""
    half_size_m: tuple[float, float] = (0.0, 0.0)
    """Box half length (along yaw) and half width."""
    radius_m: float = 0.0
    """Disc radius."""
    label: str = "object"
    """Class name (from a linked camera detection, else 'object')."""
    points_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    """Surface points of the cluster (odom), for linking to camera boxes."""
    top_m: float = 0.0
    """Highest point above the ground."""


@dataclass(frozen=True, kw_only=True)
class PedestrianEstimate:
    """A pedestrian's centre on the ground (odom)."""

    xy_m: tuple[float, float]
    """Centre (odom)."""
    radius_m: float
    """Radius painted in the BEV."""
    source: str
    """How the position was measured: 'lidar', 'floor-projection' or 'depth'."""
    velocity_mps: tuple[float, float] = (0.0, 0.0)
    """Ground velocity (odom) from tracking; zero until the person has been seen twice."""
    stamp_s: float = 0.0
    """Time the position refers to."""


@dataclass(frozen=True, kw_only=True)
class LidarObjects:
    """What the occupancy holds, sorted."""

    wall_bands: np.ndarray
    """(N, 5) odom boxes x, y, yaw, half length, half width: one per wall cell."""
    objects: list[ObjectEstimate]
    """Obstacles other than walls and pedestrians."""
    pedestrians: list[PedestrianEstimate]
    """Pedestrians seen by the latest sweep."""
    trail_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    """(M, 2) occupancy cells (i, j) of what pedestrians left behind: for the map to forget."""


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Algebraic (Kasa) circle fit: centre (2,), radius, mean absolute radial residual."""
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = sol[:2]
    r = math.sqrt(max(sol[2] + centre @ centre, 0.0))
    return centre, r, float(np.abs(np.linalg.norm(xy - centre, axis=1) - r).mean())


def _rect_residual(xy: np.ndarray, centre: np.ndarray, yaw: float, a: float, b: float) -> float:
    local = np.abs(world_to_body(np.array([centre[0], centre[1], yaw]), xy))
    lx, ly = local[:, 0], local[:, 1]
    return float(np.minimum(np.abs(lx - a), np.abs(ly - b)).mean())


def fit_footprint(xy: np.ndarray, robot_xy: np.ndarray, config: ClusterConfig) -> ObjectEstimate:
    """Circle or oriented rectangle through a cluster's surface points, whichever fits better."""
    (cx, cy), (w, h), ang = cv2.minAreaRect(xy.astype(np.float32))
    yaw = math.radians(ang)
    centre = np.array([cx, cy], dtype=np.float64)
    a, b = 0.5 * w, 0.5 * h
    # a single visible face gives a thin rectangle: grow it away from the robot
    normal = np.array([-math.sin(yaw), math.cos(yaw)])
    if b < 0.5 * config.min_object_thickness_m:
        grow = 0.5 * config.min_object_thickness_m - b
        centre = centre + np.sign(normal @ (centre - robot_xy)) * grow * normal
        b += grow
    rect_res = _rect_residual(xy, centre, yaw, a, b)
    if len(xy) >= 4:
        cc, r, circ_res = fit_circle(xy)
        facing = (cc - robot_xy) @ (cc - robot_xy) > (xy.mean(axis=0) - robot_xy) @ (xy.mean(axis=0) - robot_xy)
        if 0.05 < r < 0.8 and facing and circ_res < config.disc_residual_ratio * rect_res:
            return ObjectEstimate(shape="disc", center_xy_m=(float(cc[0]), float(cc[1])), radius_m=r, points_xy_m=xy)
    return ObjectEstimate(shape="box", center_xy_m=(float(centre[0]), float(centre[1])), yaw_rad=yaw,
                          half_size_m=(a, b), points_xy_m=xy)


def fit_pedestrian(points_xy: np.ndarray, sensor_xy: np.ndarray, config: ClusterConfig) -> tuple[float, float]:
    """Centre of a pedestrian from the sweep's points on its visible side: a circle fit when it is
    plausible, else the points' centroid pushed back by the mean depth of a visible half-circle."""
    r0 = config.pedestrian_radius_m
    if len(points_xy) >= 6:
        c, r, _ = fit_circle(points_xy)
        if 0.5 * r0 < r < 1.8 * r0 and np.linalg.norm(c - sensor_xy) > np.linalg.norm(points_xy.mean(0) - sensor_xy):
            return float(c[0]), float(c[1])
    m = points_xy.mean(axis=0)
    d = m - sensor_xy
    d /= max(np.linalg.norm(d), 1e-9)
    c = m + d * (2.0 / math.pi) * r0
    return float(c[0]), float(c[1])


def wall_bands(occ: Occupancy, cells: np.ndarray, robot_xy: np.ndarray, thickness_m: float) -> np.ndarray:
    """(N, 5) odom boxes for wall cells ``cells`` (N, 2 integer i, j): a band ``thickness_m`` thick from
    each cell's surface centroid away from the robot, along the local wall direction."""
    if len(cells) == 0:
        return np.zeros((0, 5))
    # local lines through the wall cells' centroids, weighted by their hits (a cell holding a few noisy
    # points in front of the wall barely moves the line), fitted over 5 x 5 cells; on the cells'
    # bounding box grown by the filter's reach, where the box sums are the whole grid's (zero around)
    lo = np.maximum(cells.min(axis=0) - 2, 0)
    hi = np.minimum(cells.max(axis=0) + 3, occ.occupied.shape)
    centroid = occ.centroid_xy_m[lo[0]:hi[0], lo[1]:hi[1]]
    wall = np.zeros(hi - lo, dtype=np.float32)
    wall[cells[:, 0] - lo[0], cells[:, 1] - lo[1]] = occ.hits[cells[:, 0], cells[:, 1]]
    x = np.where(wall > 0, centroid[..., 0], 0.0).astype(np.float64)
    y = np.where(wall > 0, centroid[..., 1], 0.0).astype(np.float64)
    x0, y0 = float(x[wall > 0].mean()), float(y[wall > 0].mean())
    x = np.where(wall > 0, x - x0, 0.0).astype(np.float32)
    y = np.where(wall > 0, y - y0, 0.0).astype(np.float32)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(a, -1, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT)

    count = box((wall > 0).astype(np.float32))
    n, sx, sy = box(wall), box(wall * x), box(wall * y)
    sxx, sxy, syy = box(wall * x * x), box(wall * x * y), box(wall * y * y)
    i, j = cells[:, 0] - lo[0], cells[:, 1] - lo[1]
    nn = np.maximum(n[i, j], 1e-6)
    mx, my = sx[i, j] / nn, sy[i, j] / nn
    cxx = sxx[i, j] / nn - mx * mx
    cxy = sxy[i, j] / nn - mx * my
    cyy = syy[i, j] / nn - my * my
    tangent_yaw = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    normal = np.stack([-np.sin(tangent_yaw), np.cos(tangent_yaw)], axis=1)
    # each cell's centroid moved onto its local line
    cen = centroid[i, j].astype(np.float64)
    mean = np.column_stack([mx + x0, my + y0])
    cen = cen - ((cen - mean) * normal).sum(axis=1, keepdims=True) * normal
    away = cen - robot_xy
    lone = count[i, j] < 2.5
    if lone.any():
        cen[lone] = centroid[i[lone], j[lone]]
        away[lone] = cen[lone] - robot_xy
        d = away[lone] / np.maximum(np.linalg.norm(away[lone], axis=1, keepdims=True), 1e-9)
        normal[lone] = d
        tangent_yaw[lone] = np.arctan2(d[:, 0], -d[:, 1])
    normal *= np.sign((normal * away).sum(axis=1, keepdims=True) + 1e-12)
    centre = cen + 0.5 * thickness_m * normal
    half_len = np.full(len(cells), 0.75 * occ.res_m)
    return np.column_stack([centre, tangent_yaw, half_len, np.full(len(cells), 0.5 * thickness_m)])


@njit(cache=True, nogil=True)
def _point_cells(pts, min_z_m, ox_m, oy_m, res_m, ni, nj, out):
    """Occupancy cell ``i * nj + j`` of each point above ``min_z_m``; ``ni * nj`` for the others and
    for points outside the grid."""
    for k in range(len(pts)):
        out[k] = ni * nj
        if pts[k, 2] > min_z_m:
            i = np.floor((pts[k, 0] - ox_m) / res_m)
            j = np.floor((pts[k, 1] - oy_m) / res_m)
            if i >= 0 and i < ni and j >= 0 and j < nj:
                out[k] = int(i) * nj + int(j)


def sort_occupancy(occ: Occupancy, robot_pose: np.ndarray, sweep_points_m: np.ndarray,
                   sensor_xy_m: np.ndarray, config: ClusterConfig | None = None,
                   tracked_xy_m: np.ndarray | None = None) -> LidarObjects:
    """Cluster the occupancy and sort the clusters into walls, objects and pedestrians.

    ``sweep_points_m`` (N, 3) are the latest sweep's motion-corrected points (odom), used to fit
    pedestrians to where they are now rather than to the map's accumulated voxels;
    ``tracked_xy_m`` (K, 2) the pedestrians of the previous sweep.
    """
    cfg = config or ClusterConfig()
    tracked = np.zeros((0, 2)) if tracked_xy_m is None else np.asarray(tracked_xy_m, dtype=np.float64).reshape(-1, 2)
    robot_xy = np.asarray(robot_pose, dtype=np.float64)[:2]
    grid = occ.occupied.astype(np.uint8)
    n, comp = cv2.connectedComponents(grid, connectivity=8)
    # the height reached within two cells of each cell: a sparse far wall falls apart into person-sized
    # fragments, but some of them reach the wall's full height
    near_top = cv2.dilate(np.where(occ.occupied, occ.top_m, 0.0).astype(np.float32), np.ones((5, 5), np.uint8))
    res = occ.res_m
    pts = np.asarray(sweep_points_m, dtype=np.float64).reshape(-1, 3)
    point_cell: list[np.ndarray] = []  # the sweep's points' cells, binned when a pedestrian is first fitted
    wall_cells: list[np.ndarray] = []
    objects: list[ObjectEstimate] = []
    pedestrians: list[PedestrianEstimate] = []
    dynamic: list[np.ndarray] = []

    def stats(ij: np.ndarray) -> tuple[np.ndarray, float, bool, float]:
        xy = occ.centroid_xy_m[ij[:, 0], ij[:, 1]].astype(np.float64)
        top = float(occ.top_m[ij[:, 0], ij[:, 1]].max())
        fresh = float(occ.last_seen_s[ij[:, 0], ij[:, 1]].max()) >= occ.stamp_s - cfg.fresh_s
        extent = max(cv2.minAreaRect(xy.astype(np.float32))[1]) + res if len(xy) > 1 else res
        return xy, top, fresh, extent

    def person(ij: np.ndarray) -> PedestrianEstimate | None:
        xy, top, fresh, extent = stats(ij)
        centre = xy.mean(axis=0)
        near = len(tracked) > 0 and float(np.min(np.linalg.norm(tracked - centre, axis=1))) <= cfg.track_gate_m
        tall = top >= cfg.pedestrian_min_height_m or (near and top >= cfg.track_min_height_m)
        reach = float(near_top[ij[:, 0], ij[:, 1]].max())
        if not (fresh and tall and extent <= cfg.pedestrian_max_extent_m and reach < cfg.pedestrian_max_height_m):
            return None
        if not point_cell:
            point_cell.append(np.empty(len(pts), dtype=np.int64))
            _point_cells(pts, cfg.min_point_height_m, *occ.origin_xy_m, res, *grid.shape, point_cell[0])
        mine = np.zeros(grid.size + 1, dtype=bool)  # the last entry: points on the ground or outside
        mine[ij[:, 0] * grid.shape[1] + ij[:, 1]] = True
        own = pts[mine[point_cell[0]]]
        body = own[:, :2] if len(own) else xy
        return PedestrianEstimate(xy_m=fit_pedestrian(body, sensor_xy_m, cfg), radius_m=cfg.pedestrian_radius_m,
                                  source="lidar")

    cell = np.flatnonzero(grid)
    label = comp.ravel()[cell]
    by_label = np.argsort(label, kind="stable")  # each cluster's cells in raster order
    order = cell[by_label]
    starts = np.searchsorted(label[by_label], np.arange(1, n + 1))
    for k in range(1, n):
        idx = order[starts[k - 1]:starts[k]]
        if len(idx) == 0:
            continue
        ij = np.stack(np.unravel_index(idx, grid.shape), axis=1)
        xy, top, fresh, extent = stats(ij)
        thickness = min(cv2.minAreaRect(xy.astype(np.float32))[1]) if len(xy) > 2 else 0.0
        if extent > cfg.wall_min_extent_m and not (extent <= cfg.object_max_extent_m
                                                   and thickness >= cfg.object_min_thickness_m):
            people, rest = _people_in_long_cluster(ij, occ, top, cfg, person) if fresh else ([], ij)
            if people:
                pedestrians.extend(people)
                # what is left but no longer seen is the trail the people left before they were tracked
                seen = occ.last_seen_s[rest[:, 0], rest[:, 1]] >= occ.stamp_s - cfg.fresh_s
                if seen.sum() < cfg.trail_max_fresh_share * len(ij):
                    dynamic.append(rest[~seen])
                    rest = rest[seen]
            if len(rest):
                wall_cells.append(rest)
            continue
        p = person(ij)
        if p is not None:
            pedestrians.append(p)
            continue
        if float(near_top[ij[:, 0], ij[:, 1]].max()) >= cfg.pedestrian_max_height_m:
            wall_cells.append(ij)  # a piece of something taller than people: a wall seen in fragments
            continue
        if top >= cfg.pedestrian_min_height_m and extent <= cfg.wall_min_extent_m:
            if not fresh:
                dynamic.append(ij)  # where people stood and are no longer seen
                continue
            people, ij = _people_in_long_cluster(ij, occ, top, cfg, person, thin_groups=True)
            pedestrians.extend(people)
            if len(ij) == 0:
                continue
            xy = occ.centroid_xy_m[ij[:, 0], ij[:, 1]].astype(np.float64)
        est = fit_footprint(xy, robot_xy, cfg)
        objects.append(ObjectEstimate(shape=est.shape, center_xy_m=est.center_xy_m, yaw_rad=est.yaw_rad,
                                      half_size_m=est.half_size_m, radius_m=est.radius_m, points_xy_m=xy,
                                      top_m=top))
    cells = np.concatenate(wall_cells) if wall_cells else np.zeros((0, 2), dtype=np.int64)
    trail = np.concatenate(dynamic) if dynamic else np.zeros((0, 2), dtype=np.int64)
    return LidarObjects(wall_bands=wall_bands(occ, cells, robot_xy, cfg.wall_thickness_m), objects=objects,
                        pedestrians=pedestrians, trail_cells=trail)


def _people_in_long_cluster(ij: np.ndarray, occ: Occupancy, top: float, config: ClusterConfig,
                            person: Callable[[np.ndarray], PedestrianEstimate | None],
                            thin_groups: bool = False) -> tuple[list[PedestrianEstimate], np.ndarray]:
    """People inside a cluster that is not a tall wall: the freshly seen parts of it that are person
    sized (a person still attached to the trail it left before it was tracked), and thick fresh parts
    (any fresh part with ``thin_groups``) split into person-sized pieces (people walking side by side).
    Returns the people and the cells left over."""
    if top >= config.pedestrian_max_height_m:
        return [], ij
    seen = occ.last_seen_s[ij[:, 0], ij[:, 1]] >= occ.stamp_s - config.fresh_s
    if not seen.any():
        return [], ij
    fresh_idx = np.flatnonzero(seen)
    mask = np.zeros(occ.occupied.shape, dtype=np.uint8)
    mask[ij[seen, 0], ij[seen, 1]] = 1
    _, comp = cv2.connectedComponents(mask, connectivity=8)
    part_of = comp[ij[seen, 0], ij[seen, 1]]
    people, used = [], np.zeros(len(ij), dtype=bool)
    for c in np.unique(part_of):
        members = fresh_idx[part_of == c]
        xy = occ.centroid_xy_m[ij[members, 0], ij[members, 1]].astype(np.float64)
        (_, _), (w, h), _ = cv2.minAreaRect(xy.astype(np.float32))
        long_m, thick_m = max(w, h) + occ.res_m, min(w, h)
        if long_m <= config.pedestrian_max_extent_m:
            pieces = [members]
        elif thin_groups or thick_m >= config.group_min_thickness_m:
            k = min(8, math.ceil(long_m / config.person_split_m))
            labels = _kmeans(xy, k)
            pieces = [members[labels == q] for q in range(k) if (labels == q).any()]
        else:
            continue
        for piece in pieces:
            p = person(ij[piece])
            if p is not None:
                people.append(p)
                used[piece] = True
    return people, ij[~used]


def _kmeans(xy: np.ndarray, k: int, iterations: int = 10) -> np.ndarray:
    """Labels of a plain k-means of points (N, 2), started from points spread along the main axis."""
    if k == 1:
        return np.zeros(len(xy), dtype=np.int64)
    centred = xy - xy.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    order = np.argsort(centred @ axis)
    centres = xy[order[np.linspace(0, len(xy) - 1, k).round().astype(int)]]
    for _ in range(iterations):
        labels = ((xy[:, None, :] - centres[None]) ** 2).sum(axis=2).argmin(axis=1)
        for c in range(k):
            if (labels == c).any():
                centres[c] = xy[labels == c].mean(axis=0)
    return labels
