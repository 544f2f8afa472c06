"""Reference for the perception kernels' speed and results: the stages as of commit f3159f6, before the
numba kernels, copied verbatim below (``motion_correct`` and ``VoxelMap`` from
``milo/perception/voxel.py``, ``wall_bands`` and ``sort_occupancy`` from ``objects.py``,
``ColourSeedSegmenter`` and ``_fill_holes`` from ``segmentation.py``, ``FloorGrid`` from
``milo/perception/floor.py``). ``bench/perception.py`` times them beside the shipped stages on the same
inputs and the tests check that both compute the same map, occupancy, objects, masks and floor.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from milo.geometry import integrate_twist
from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.floor import IGNORE, NOT_WALKABLE, WALKABLE, FloorConfig
from milo.perception.objects import (
    ClusterConfig,
    LidarObjects,
    ObjectEstimate,
    PedestrianEstimate,
    _people_in_long_cluster,
    fit_footprint,
    fit_pedestrian,
)
from milo.perception.segmentation import ColourSeedConfig, SegmentationResult, check_rgb, prompt_points
from milo.perception.types import LidarScan
from milo.perception.voxel import Occupancy, UpdateReport, VoxelMapConfig
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, pixel_to_body


def motion_correct(points_odom_m: np.ndarray, point_dt_s: np.ndarray, end_pose: np.ndarray,
                   twist: np.ndarray) -> np.ndarray:
    """Undo the driver's motion distortion: points placed with the sweep-end pose ``end_pose`` are
    moved to where the robot really was when each was measured, assuming the body ``twist``
    (vx, vy, wz) held during the sweep. Returns (N, 3) float64 odom points."""
    p = np.asarray(points_odom_m, dtype=np.float64)
    end_pose = np.asarray(end_pose, dtype=np.float64)
    ce, se = math.cos(end_pose[2]), math.sin(end_pose[2])
    dx, dy = p[:, 0] - end_pose[0], p[:, 1] - end_pose[1]
    bx, by = ce * dx + se * dy, -se * dx + ce * dy
    n = len(p)
    poses = integrate_twist(np.broadcast_to(end_pose, (n, 3)), np.broadcast_to(np.asarray(twist, np.float64), (n, 3)),
                            np.asarray(point_dt_s, dtype=np.float64))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.stack([poses[:, 0] + c * bx - s * by, poses[:, 1] + s * bx + c * by, p[:, 2]], axis=1)


class VoxelMap:
    """The accumulated LiDAR map around the robot (odom frame, metres)."""

    def __init__(self, config: VoxelMapConfig | None = None) -> None:
        self.config = config or VoxelMapConfig()
        nx, ny, nz = self.config.shape
        self._count = np.zeros(nx * ny * nz, dtype=np.int32)
        self._sum = np.zeros((nx * ny * nz, 3), dtype=np.float64)
        self._seen = np.full(nx * ny * nz, -np.inf)
        self._dyn = np.zeros(nx * ny * nz, dtype=bool)
        self._occ = np.zeros(0, dtype=np.int64)
        self._scan_rel = np.zeros((0, 3))
        self._scan_origin = np.zeros(3)
        self._origin = np.zeros(2)
        self._stamp_s = -math.inf
        self._started = False

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Odom position of the window's corner (a multiple of the voxel size)."""
        return float(self._origin[0]), float(self._origin[1])

    @property
    def stamp_s(self) -> float:
        """Time of the latest update (``-inf`` before the first)."""
        return self._stamp_s

    def voxel_count(self) -> int:
        """Number of occupied voxels (ground included)."""
        return len(self._occ)

    def _recentre(self, xy: np.ndarray) -> None:
        cfg = self.config
        nx, ny, nz = cfg.shape
        half = 0.5 * cfg.window_xy_m
        target = np.floor((xy - half) / cfg.voxel_m) * cfg.voxel_m
        if self._started and np.all(np.abs(xy - (self._origin + half)) < 0.25 * cfg.window_xy_m):
            return
        if self._started:
            shift = np.round((target - self._origin) / cfg.voxel_m).astype(int)
            for name in ("_count", "_sum", "_seen", "_dyn"):
                a = getattr(self, name)
                fill = -np.inf if name == "_seen" else 0
                grid = a.reshape(nx, ny, nz, *a.shape[1:])
                out = np.full_like(grid, fill)
                sx, sy = int(shift[0]), int(shift[1])
                src = grid[max(sx, 0):nx + min(sx, 0), max(sy, 0):ny + min(sy, 0)]
                out[max(-sx, 0):max(-sx, 0) + src.shape[0], max(-sy, 0):max(-sy, 0) + src.shape[1]] = src
                setattr(self, name, out.reshape(a.shape))
            self._occ = np.flatnonzero(self._count)
        self._origin = target
        self._started = True

    def update(self, scan: LidarScan, end_pose: np.ndarray, twist: np.ndarray = (0.0, 0.0, 0.0)) -> UpdateReport:
        """Add one sweep, taken while the robot moved with body ``twist`` and ending at ``end_pose``.

        Raises ``TimestampError`` when the scan is older than the previous one and
        ``PerceptionInputError`` for a malformed scan; an empty (or all-NaN) scan leaves the map
        as it is and says so in the report.
        """
        if scan.stamp_s < self._stamp_s:
            raise TimestampError(
                f"lidar scan at t={scan.stamp_s:.3f} s is older than the map (t={self._stamp_s:.3f} s)")
        end_pose = np.asarray(end_pose, dtype=np.float64)
        if end_pose.shape != (3,) or not np.isfinite(end_pose).all():
            raise PerceptionInputError(f"voxel map update: pose must be 3 finite numbers, got {end_pose!r}")
        n_in = len(scan.points_odom_m)
        scan = scan.validated()
        if len(scan.points_odom_m) == 0:
            why = "empty scan" if n_in == 0 else f"all {n_in} points non-finite"
            return UpdateReport(points_in=n_in, points_used=0, carved=0, aged=0, degraded=why)
        cfg = self.config
        self._recentre(end_pose[:2])
        self._stamp_s = scan.stamp_s
        pts = motion_correct(scan.points_odom_m, scan.point_dt_s, end_pose, twist)
        nx, ny, nz = cfg.shape
        ijk = np.floor((pts - np.array([self._origin[0], self._origin[1], cfg.z_range_m[0]])) / cfg.voxel_m)
        inside = ((ijk >= 0) & (ijk < np.array([nx, ny, nz]))).all(axis=1)
        ijk = ijk[inside].astype(np.int64)
        pts = pts[inside]
        self._scan_origin = np.asarray(scan.sensor_origin_m, dtype=np.float64)
        self._scan_rel = pts - self._scan_origin
        flat = (ijk[:, 0] * ny + ijk[:, 1]) * nz + ijk[:, 2]
        touched, inverse = np.unique(flat, return_inverse=True)
        hits = np.bincount(inverse, minlength=len(touched))
        carved = self._carve(scan, touched)
        fresh = touched[self._count[touched] == 0]
        self._count[touched] += hits
        for a in range(3):
            self._sum[touched, a] += np.bincount(inverse, weights=pts[:, a], minlength=len(touched))
        self._seen[touched] = scan.stamp_s
        self._occ = np.concatenate([self._occ, fresh])
        seen = self._seen[self._occ]
        old = (seen < scan.stamp_s - cfg.max_age_s) | (self._dyn[self._occ] & (seen < scan.stamp_s - cfg.dynamic_age_s))
        self._clear(self._occ[old])
        self._occ = self._occ[~old]
        return UpdateReport(points_in=n_in, points_used=len(pts), carved=carved, aged=int(old.sum()), degraded=None)

    def mark_dynamic(self, centres_xy_m: np.ndarray, radius_m: float) -> int:
        """Mark the voxels within ``radius_m`` of each centre (tracked pedestrians) as dynamic: they leave
        the occupancy as soon as they are not hit and are forgotten after ``dynamic_age_s``, so a
        walking person leaves no trail of obstacles. Returns how many voxels were marked."""
        centres = np.asarray(centres_xy_m, dtype=np.float64).reshape(-1, 2)
        if len(centres) == 0 or len(self._occ) == 0:
            return 0
        cen = self._sum[self._occ, :2] / self._count[self._occ, None]
        d2 = ((cen[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2).min(axis=1)
        hit = self._occ[d2 <= radius_m**2]
        self._dyn[hit] = True
        return len(hit)

    def mark_dynamic_cells(self, cells_ij: np.ndarray) -> int:
        """Mark every voxel in the occupancy cells ``cells_ij`` (M, 2 integer i, j of ``occupancy()``) as
        dynamic (e.g. the trail a pedestrian left before it was tracked). Returns how many were marked."""
        cells = np.asarray(cells_ij, dtype=np.int64).reshape(-1, 2)
        if len(cells) == 0 or len(self._occ) == 0:
            return 0
        _, ny, nz = self.config.shape
        hit = self._occ[np.isin(self._occ // nz, cells[:, 0] * ny + cells[:, 1])]
        self._dyn[hit] = True
        return len(hit)

    def _clear(self, idx: np.ndarray) -> None:
        self._dyn[idx] = False
        self._count[idx] = 0
        self._sum[idx] = 0.0
        self._seen[idx] = -np.inf

    def _carve(self, scan: LidarScan, touched: np.ndarray) -> int:
        """Clear stored voxels that this sweep sees through (not those it hits now)."""
        cfg = self.config
        if len(self._occ) == 0:
            return 0
        o = np.asarray(scan.sensor_origin_m, dtype=np.float64)
        cen = self._sum[self._occ] / self._count[self._occ, None]
        rel = cen - o
        rng = np.linalg.norm(rel, axis=1)
        cand = (rng < cfg.carve_max_range_m) & ~np.isin(self._occ, touched, assume_unique=True)
        if not cand.any():
            return 0
        pts = self._scan_rel
        prng = np.linalg.norm(pts, axis=1)
        n_az = cfg.carve_azimuth_bins
        n_el = int(math.ceil(math.pi / cfg.carve_elevation_bin_rad))

        def bins(v: np.ndarray, r: np.ndarray) -> np.ndarray:
            az = np.floor((np.arctan2(v[:, 1], v[:, 0]) + math.pi) * (n_az / (2 * math.pi))).astype(np.int64) % n_az
            el = np.floor((np.arcsin(np.clip(v[:, 2] / np.maximum(r, 1e-9), -1, 1)) + 0.5 * math.pi)
                          / cfg.carve_elevation_bin_rad).astype(np.int64)
            return np.clip(el, 0, n_el - 1) * n_az + az

        closest = np.full(n_az * n_el, np.inf)
        np.minimum.at(closest, bins(pts, prng), prng)
        idx = np.flatnonzero(cand)
        beyond = closest[bins(rel[idx], rng[idx])]
        el = np.arcsin(np.clip(rel[idx, 2] / np.maximum(rng[idx], 1e-9), -1.0, 1.0))
        lo, hi = cfg.sensor_elevation_range_rad
        in_view = (el > lo + cfg.carve_elevation_bin_rad) & (el < hi - cfg.carve_elevation_bin_rad)
        no_return = ~np.isfinite(beyond) & in_view & (rng[idx] < cfg.free_if_no_return_m)
        through = idx[(np.isfinite(beyond) & (beyond > rng[idx] + cfg.carve_margin_m)) | no_return]
        self._clear(self._occ[through])
        keep = np.ones(len(self._occ), dtype=bool)
        keep[through] = False
        self._occ = self._occ[keep]
        return len(through)

    def last_points(self) -> np.ndarray:
        """(N, 3) motion-corrected points of the latest sweep that fell in the window (odom)."""
        return self._scan_rel + self._scan_origin

    def occupancy(self) -> Occupancy:
        """Downsample the voxels to 2-D obstacle cells between the height thresholds above the local ground
        (dynamic voxels not hit by the latest sweep left out)."""
        cfg = self.config
        nx, ny, nz = cfg.shape
        occ = self._occ
        occ = occ[~(self._dyn[occ] & (self._seen[occ] < self._stamp_s))]
        cen = self._sum[occ] / self._count[occ, None]
        col = occ // nz
        ci, cj = col // ny, col % ny
        tile = max(1, int(round(cfg.ground_tile_m / cfg.voxel_m)))
        ti, tj = ci // tile, cj // tile
        nti, ntj = -(-nx // tile), -(-ny // tile)
        ground = np.full(nti * ntj, np.inf)
        low = cen[:, 2] < cfg.ground_search_m
        np.minimum.at(ground, (ti * ntj + tj)[low], cen[low, 2])
        ground[~np.isfinite(ground)] = 0.0
        height = cen[:, 2] - ground[ti * ntj + tj]
        keep = (height > cfg.min_height_m) & (height < cfg.max_height_m)
        col, cen, height, seen = col[keep], cen[keep], height[keep], self._seen[occ[keep]]
        w = self._count[occ[keep]].astype(np.float64)
        cnt = np.bincount(col, weights=w, minlength=nx * ny)
        cx = np.bincount(col, weights=w * cen[:, 0], minlength=nx * ny)
        cy = np.bincount(col, weights=w * cen[:, 1], minlength=nx * ny)
        top = np.full(nx * ny, -np.inf)
        np.maximum.at(top, col, height)
        last = np.full(nx * ny, -np.inf)
        np.maximum.at(last, col, seen)
        occupied = cnt > 0
        safe = np.maximum(cnt, 1e-12)
        centroid = np.stack([cx / safe, cy / safe], axis=-1).astype(np.float32)
        return Occupancy(
            occupied=occupied.reshape(nx, ny), centroid_xy_m=centroid.reshape(nx, ny, 2),
            top_m=np.where(occupied, top, 0.0).astype(np.float32).reshape(nx, ny), last_seen_s=last.reshape(nx, ny),
            hits=cnt.astype(np.float32).reshape(nx, ny),
            origin_xy_m=self.origin_xy_m, res_m=cfg.voxel_m, stamp_s=self._stamp_s,
        )


def wall_bands(occ: Occupancy, cells: np.ndarray, robot_xy: np.ndarray, thickness_m: float) -> np.ndarray:
    """(N, 5) odom boxes for wall cells ``cells`` (N, 2 integer i, j): a band ``thickness_m`` thick from
    each cell's surface centroid away from the robot, along the local wall direction."""
    if len(cells) == 0:
        return np.zeros((0, 5))
    # local lines through the wall cells' centroids, weighted by their hits (a cell holding a few noisy
    # points in front of the wall barely moves the line), fitted over 5 x 5 cells
    wall = np.zeros(occ.occupied.shape, dtype=np.float32)
    wall[cells[:, 0], cells[:, 1]] = occ.hits[cells[:, 0], cells[:, 1]]
    x = np.where(wall > 0, occ.centroid_xy_m[..., 0], 0.0).astype(np.float64)
    y = np.where(wall > 0, occ.centroid_xy_m[..., 1], 0.0).astype(np.float64)
    x0, y0 = float(x[wall > 0].mean()), float(y[wall > 0].mean())
    x = np.where(wall > 0, x - x0, 0.0).astype(np.float32)
    y = np.where(wall > 0, y - y0, 0.0).astype(np.float32)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(a, -1, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT)

    count = box((wall > 0).astype(np.float32))
    n, sx, sy = box(wall), box(wall * x), box(wall * y)
    sxx, sxy, syy = box(wall * x * x), box(wall * x * y), box(wall * y * y)
    i, j = cells[:, 0], cells[:, 1]
    nn = np.maximum(n[i, j], 1e-6)
    mx, my = sx[i, j] / nn, sy[i, j] / nn
    cxx = sxx[i, j] / nn - mx * mx
    cxy = sxy[i, j] / nn - mx * my
    cyy = syy[i, j] / nn - my * my
    tangent_yaw = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    normal = np.stack([-np.sin(tangent_yaw), np.cos(tangent_yaw)], axis=1)
    # each cell's centroid moved onto its local line
    cen = occ.centroid_xy_m[i, j].astype(np.float64)
    mean = np.column_stack([mx + x0, my + y0])
    cen = cen - ((cen - mean) * normal).sum(axis=1, keepdims=True) * normal
    away = cen - robot_xy
    lone = count[i, j] < 2.5
    if lone.any():
        cen[lone] = occ.centroid_xy_m[i[lone], j[lone]]
        away[lone] = cen[lone] - robot_xy
        d = away[lone] / np.maximum(np.linalg.norm(away[lone], axis=1, keepdims=True), 1e-9)
        normal[lone] = d
        tangent_yaw[lone] = np.arctan2(d[:, 0], -d[:, 1])
    normal *= np.sign((normal * away).sum(axis=1, keepdims=True) + 1e-12)
    centre = cen + 0.5 * thickness_m * normal
    half_len = np.full(len(cells), 0.75 * occ.res_m)
    return np.column_stack([centre, tangent_yaw, half_len, np.full(len(cells), 0.5 * thickness_m)])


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
    ox, oy = occ.origin_xy_m
    pts = np.asarray(sweep_points_m, dtype=np.float64).reshape(-1, 3)
    pts = pts[pts[:, 2] > cfg.min_point_height_m]
    pi = np.floor((pts[:, 0] - ox) / res).astype(np.int64)
    pj = np.floor((pts[:, 1] - oy) / res).astype(np.int64)
    point_cell = np.where((pi >= 0) & (pi < grid.shape[0]) & (pj >= 0) & (pj < grid.shape[1]),
                          pi * grid.shape[1] + pj, -1)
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
        own = pts[np.isin(point_cell, ij[:, 0] * grid.shape[1] + ij[:, 1])]
        body = own[:, :2] if len(own) else xy
        return PedestrianEstimate(xy_m=fit_pedestrian(body, sensor_xy_m, cfg), radius_m=cfg.pedestrian_radius_m,
                                  source="lidar")

    order = np.argsort(comp.ravel(), kind="stable")
    flat = comp.ravel()[order]
    starts = np.searchsorted(flat, np.arange(1, n + 1))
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


class FloorGrid:
    """Accumulated walkable / not-walkable evidence on a window of the ground around the robot."""

    def __init__(self, config: FloorConfig | None = None) -> None:
        self.config = config or FloorConfig()
        n = int(round(self.config.window_m / self.config.res_m))
        self.state = np.zeros((n, n), dtype=np.uint8)
        """(n, n) cell states; row i covers y in [y0 + i*res, ...), column j covers x in [x0 + j*res, ...)."""
        self.origin_xy_m = (0.0, 0.0)
        self._started = False
        self._stamp_s = -math.inf

    def _recentre(self, xy: np.ndarray) -> None:
        cfg = self.config
        n = self.state.shape[0]
        half = 0.5 * cfg.window_m
        centre = np.asarray(self.origin_xy_m) + half
        if self._started and np.all(np.abs(xy - centre) < 0.25 * cfg.window_m):
            return
        target = np.floor((xy - half) / cfg.res_m) * cfg.res_m
        if self._started:
            sj, si = np.round((target - np.asarray(self.origin_xy_m)) / cfg.res_m).astype(int)
            out = np.zeros_like(self.state)
            src = self.state[max(si, 0):n + min(si, 0), max(sj, 0):n + min(sj, 0)]
            out[max(-si, 0):max(-si, 0) + src.shape[0], max(-sj, 0):max(-sj, 0) + src.shape[1]] = src
            self.state = out
        self.origin_xy_m = (float(target[0]), float(target[1]))
        self._started = True

    def update(self, mask: np.ndarray, camera: PinholeCamera, pose: np.ndarray, stamp_s: float,
               occluders_xy_m: np.ndarray | None = None) -> int:
        """Project an image mask (H, W) uint8 of 1 walkable / 0 not / ``IGNORE`` onto the floor seen from
        ``pose`` and overwrite the cells it covers. Ground hidden behind an obstacle (``occluders_xy_m``
        (N, 2) odom, e.g. LiDAR occupancy) is left alone: the image shows the obstacle there, not the
        floor. Returns the number of cells updated."""
        mask = np.asarray(mask)
        if mask.dtype != np.uint8 or mask.shape != camera.shape:
            raise PerceptionInputError(
                f"floor update: expected a {camera.shape} uint8 mask, got {mask.shape} {mask.dtype}")
        if stamp_s < self._stamp_s:
            raise TimestampError(
                f"floor update at t={stamp_s:.3f} s is older than the last one (t={self._stamp_s:.3f} s)")
        self._stamp_s = stamp_s
        pose = np.asarray(pose, dtype=np.float64)
        self._recentre(pose[:2])
        cfg = self.config
        res = cfg.res_m
        # window of cells that can be in view: the camera's horizontal field of view out to max_range_m
        c, s = math.cos(pose[2]), math.sin(pose[2])
        cam = camera.extrinsics.position_m
        eye = np.array([pose[0] + c * cam[0] - s * cam[1], pose[1] + s * cam[0] + c * cam[1]])
        half_fov = math.atan2(0.5 * camera.intrinsics.width_px, camera.intrinsics.fx_px)
        bearings = pose[2] + np.linspace(-half_fov, half_fov, 9)
        corners = np.vstack([eye, eye + cfg.max_range_m * np.column_stack([np.cos(bearings), np.sin(bearings)])])
        lo = np.floor((corners.min(axis=0) - np.asarray(self.origin_xy_m)) / res).astype(int)
        hi = np.ceil((corners.max(axis=0) - np.asarray(self.origin_xy_m)) / res).astype(int) + 1
        n = self.state.shape[0]
        j0, i0 = np.maximum(lo, 0)
        j1, i1 = np.minimum(hi, n)
        if i1 <= i0 or j1 <= j0:
            return 0
        x0 = self.origin_xy_m[0] + (j0 + 0.5) * res
        y0 = self.origin_xy_m[1] + (i0 + 0.5) * res
        # sub-window pixel (j, i) -> world (x, y) -> body ground point -> image pixel
        to_world = np.array([[res, 0.0, x0], [0.0, res, y0], [0.0, 0.0, 1.0]])
        to_body = np.array([[c, s, -(c * pose[0] + s * pose[1])], [-s, c, s * pose[0] - c * pose[1]], [0.0, 0.0, 1.0]])
        m = camera.ground_homography() @ to_body @ to_world
        size = (j1 - j0, i1 - i0)
        proj = cv2.warpPerspective(mask, m, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=IGNORE)
        wx = (x0 + np.arange(size[0]) * res)[None, :]
        wy = (y0 + np.arange(size[1]) * res)[:, None]
        bx = c * (wx - pose[0]) + s * (wy - pose[1])
        by = -s * (wx - pose[0]) + c * (wy - pose[1])
        axis = camera.extrinsics.rotation_body_from_camera()[:, 2]
        depth = axis[0] * (bx - cam[0]) + axis[1] * (by - cam[1]) - axis[2] * cam[2]
        dist = np.hypot(bx - cam[0], by - cam[1])
        ok = (proj != IGNORE) & (depth > cfg.min_depth_m) & (dist < cfg.max_range_m)
        if occluders_xy_m is not None and len(occluders_xy_m):
            ok &= ~self._hidden(occluders_xy_m, eye, wx, wy)
        sub = self.state[i0:i1, j0:j1]
        sub[ok] = np.where(proj[ok] > 0, WALKABLE, NOT_WALKABLE)
        return int(ok.sum())

    def _hidden(self, occluders_xy_m: np.ndarray, eye_xy: np.ndarray, wx: np.ndarray, wy: np.ndarray) -> np.ndarray:
        """Cells (wx, wy) farther from ``eye_xy`` than the nearest occluder on their bearing."""
        cfg = self.config
        n_bins = int(math.ceil(2 * math.pi / cfg.occlusion_bin_rad))
        occ = np.asarray(occluders_xy_m, dtype=np.float64).reshape(-1, 2) - eye_xy

        def bins(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
            return (np.floor((np.arctan2(dy, dx) + math.pi) / cfg.occlusion_bin_rad).astype(np.int64)) % n_bins

        nearest = np.full(n_bins, np.inf)
        b, r = bins(occ[:, 0], occ[:, 1]), np.hypot(occ[:, 0], occ[:, 1])
        for shift in (-1, 0, 1):  # occluders are sampled points: let each cover its neighbouring bins too
            np.minimum.at(nearest, (b + shift) % n_bins, r)
        dx, dy = np.broadcast_arrays(wx - eye_xy[0], wy - eye_xy[1])
        return np.hypot(dx, dy) > nearest[bins(dx, dy)] + cfg.occlusion_margin_m

    def sample(self, pose: np.ndarray, viewport_m: float = DEFAULT_VIEWPORT_M,
               size_px: int = BEV_SIZE_PX) -> np.ndarray:
        """(size_px, size_px) cell states under the BEV pixel centres of a robot at ``pose``."""
        pose = np.asarray(pose, dtype=np.float64)
        r, q = np.mgrid[0:size_px, 0:size_px]
        bx, by = pixel_to_body(r, q, viewport_m, size_px)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        wx = pose[0] + c * bx - s * by
        wy = pose[1] + s * bx + c * by
        j = np.floor((wx - self.origin_xy_m[0]) / self.config.res_m).astype(np.int64)
        i = np.floor((wy - self.origin_xy_m[1]) / self.config.res_m).astype(np.int64)
        n = self.state.shape[0]
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        out = np.zeros((size_px, size_px), dtype=np.uint8)
        out[inside] = self.state[i[inside], j[inside]]
        return out
