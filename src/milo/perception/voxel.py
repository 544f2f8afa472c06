"""LiDAR voxel map: 10 cm voxels accumulated in the ``odom`` frame, motion-corrected, with free-space
forgetting, and its downsampling to the 2-D occupancy the BEV paints as walls.

The map is a dense grid on a window that follows the robot (recentred by whole voxels), so an
update is a handful of vectorised passes: deskew, bin, add, carve, age. Each voxel keeps its hit
count, the sum of its points (so the occupancy carries sub-voxel centroids) and when it was
last hit.

Forgetting: a voxel is cleared when the current sweep sees through it (a return in the same
direction lies clearly farther away), or when it has not been hit for ``max_age_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from milo.geometry import integrate_twist
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.types import LidarScan


@dataclass(frozen=True, kw_only=True)
class VoxelMapConfig:
    """Voxel grid, height thresholds and forgetting."""

    voxel_m: float = 0.10
    """Voxel edge (the paper's 10 cm)."""
    window_xy_m: float = 16.0
    """Side of the square window of the map kept around the robot."""
    z_range_m: tuple[float, float] = (-0.5, 2.5)
    """Heights stored in the map (odom z)."""
    min_height_m: float = 0.15
    """Lower threshold: voxels less than this above the local ground are ground."""
    max_height_m: float = 1.9
    """Upper threshold: voxels higher than this above the local ground (ceilings, canopies) are ignored."""
    ground_tile_m: float = 1.0
    """Tile over which the local ground height is estimated (robust to slopes and uneven ground)."""
    ground_search_m: float = 0.4
    """Only voxels lower than this (odom z) can be ground."""
    max_age_s: float = 6.0
    """Voxels not hit for this long are forgotten wherever they are."""
    dynamic_age_s: float = 0.3
    """Voxels marked dynamic (a tracked pedestrian) are forgotten this soon after their last hit."""
    carve_margin_m: float = 0.3
    """A voxel is seen through when a return in its direction lies this much farther away."""
    carve_max_range_m: float = 8.0
    """Free-space carving only within this range of the sensor."""
    free_if_no_return_m: float = 3.0
    """Within this range, a direction of the sensor's field of view with no return at all is free space
    (the LiDAR returns reliably this close: no return means its rays went out of range)."""
    sensor_elevation_range_rad: tuple[float, float] = (math.radians(-35.0), math.radians(35.0))
    """Elevations the LiDAR scans; directions outside it say nothing about free space."""
    carve_azimuth_bins: int = 720
    """Azimuth bins of the range image used for carving."""
    carve_elevation_bin_rad: float = math.radians(1.5)
    """Elevation bin of the range image used for carving."""

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxel counts along x, y, z."""
        n = int(round(self.window_xy_m / self.voxel_m))
        nz = int(round((self.z_range_m[1] - self.z_range_m[0]) / self.voxel_m))
        return n, n, nz


@dataclass(frozen=True, kw_only=True)
class UpdateReport:
    """What one map update did."""

    points_in: int
    """Points in the scan as received."""
    points_used: int
    """Finite points that fell inside the map window."""
    carved: int
    """Voxels cleared because the sweep saw through them."""
    aged: int
    """Voxels cleared because they were too old."""
    degraded: str | None
    """Why this update could not refresh the map (empty or all-NaN scan), else ``None``."""


@dataclass(frozen=True, kw_only=True)
class Occupancy:
    """The 2-D obstacle occupancy of the map: voxel columns with points between the height thresholds."""

    occupied: np.ndarray
    """(nx, ny) bool, cell [i, j] covers x in [x0 + i*res, ...), y in [y0 + j*res, ...)."""
    centroid_xy_m: np.ndarray
    """(nx, ny, 2) float32 mean x, y of the obstacle points of each occupied cell (odom)."""
    top_m: np.ndarray
    """(nx, ny) float32 highest obstacle voxel centroid above the local ground."""
    last_seen_s: np.ndarray
    """(nx, ny) time an obstacle voxel of the cell was last hit."""
    hits: np.ndarray
    """(nx, ny) float32 number of obstacle points accumulated in each cell."""
    origin_xy_m: tuple[float, float]
    """Odom position of the corner of cell [0, 0]."""
    res_m: float
    """Cell size."""
    stamp_s: float
    """Time of the latest update."""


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
