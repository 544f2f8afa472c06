"""LiDAR voxel map: 10 cm voxels accumulated in the ``odom`` frame, motion-corrected, with free-space
forgetting, and its downsampling to the 2-D occupancy the BEV paints as walls.

The map is a window of voxels that follows the robot (recentred by whole voxels). A dense grid
over the window holds each voxel's place in a compact list of the occupied ones, which keeps the
hit count, the sum of the points (so the occupancy carries sub-voxel centroids), when it was last
hit and whether it is dynamic; the list's order is the order of every sum over voxels. An update
is a few numba passes (deskew, bin, carve, add and age), each over the sweep's points or the list
(a pass over the dense grid would read megabytes scattered in memory for a few thousand voxels).

Forgetting: a voxel is cleared when the current sweep sees through it (a return in the same
direction lies clearly farther away), or when it has not been hit for ``max_age_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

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


@njit(cache=True, nogil=True)
def _deskew(points, dt_s, end_pose, twist, out):
    """``motion_correct``'s arithmetic (``integrate_twist``, then the rotation about the corrected pose)
    point by point, into ``out`` (N, 3) float64. A pose is computed once for a run of points sharing
    a measurement time (a LiDAR reports its points firing by firing), bit for bit the same."""
    ex, ey, eyaw = end_pose[0], end_pose[1], end_pose[2]
    ce, se = math.cos(eyaw), math.sin(eyaw)
    last = np.nan
    x = y = c = s = 0.0
    for i in range(len(points)):
        t = np.float64(dt_s[i])
        if not (t == last and math.copysign(1.0, t) == math.copysign(1.0, last)):
            yaw_mid = eyaw + 0.5 * twist[2] * t
            cm, sm = math.cos(yaw_mid), math.sin(yaw_mid)
            x = ex + (cm * twist[0] - sm * twist[1]) * t
            y = ey + (sm * twist[0] + cm * twist[1]) * t
            yaw = (eyaw + twist[2] * t + math.pi) % (2.0 * math.pi) - math.pi
            c, s = math.cos(yaw), math.sin(yaw)
            last = t
        dx, dy = np.float64(points[i, 0]) - ex, np.float64(points[i, 1]) - ey
        bx, by = ce * dx + se * dy, -se * dx + ce * dy
        out[i, 0] = x + c * bx - s * by
        out[i, 1] = y + s * bx + c * by
        out[i, 2] = points[i, 2]


def motion_correct(points_odom_m: np.ndarray, point_dt_s: np.ndarray, end_pose: np.ndarray,
                   twist: np.ndarray) -> np.ndarray:
    """Undo the driver's motion distortion: points placed with the sweep-end pose ``end_pose`` are
    moved to where the robot really was when each was measured, assuming the body ``twist``
    (vx, vy, wz) held during the sweep. Returns (N, 3) float64 odom points."""
    p = np.asarray(points_odom_m)
    dt = np.asarray(point_dt_s)
    p = p if p.dtype == np.float32 else p.astype(np.float64)
    dt = dt if dt.dtype == np.float32 else dt.astype(np.float64)
    out = np.empty((len(p), 3))
    _deskew(p, dt, np.asarray(end_pose, dtype=np.float64).reshape(3), np.asarray(twist, dtype=np.float64).reshape(3),
            out)
    return out


@njit(cache=True, nogil=True)
def _bin_points(pts, lo, voxel_m, shape, tile_of_i, tile_of_j, index, slot, sweep_pos, sweep_vox, sweep_col,
                sweep_tile, hits, partial, rel, rng, ratio, sensor):
    """Bin motion-corrected points into the window's voxels; a point whose voxel lies outside is dropped.

    Each voxel hit gets a sweep slot in order of first hit (``slot[q]`` for stored voxel ``q``;
    ``index[v] = -2 - slot`` for a voxel not stored yet), its stored position (-1: new), id,
    column ``i * ny + j`` and ground tile, its hit count and the sum of its points in point order
    (as ``np.bincount``). The kept points, relative to ``sensor``, go to ``rel`` with their range
    and clipped elevation sine (for ``np.arcsin``). Returns (points kept, voxels hit)."""
    nx, ny, nz = shape
    kept = 0
    n_hit = 0
    for i in range(len(pts)):
        fi = np.floor((pts[i, 0] - lo[0]) / voxel_m)
        fj = np.floor((pts[i, 1] - lo[1]) / voxel_m)
        fk = np.floor((pts[i, 2] - lo[2]) / voxel_m)
        if not (fi >= 0 and fi < nx and fj >= 0 and fj < ny and fk >= 0 and fk < nz):
            continue
        vi, vj = int(fi), int(fj)
        v = (vi * ny + vj) * nz + int(fk)
        q = index[v]
        s = slot[q] if q >= 0 else -2 - q
        if s < 0:  # first hit of this sweep
            s = n_hit
            n_hit += 1
            if q >= 0:
                slot[q] = s
            else:
                index[v] = -2 - s
            sweep_pos[s] = q
            sweep_vox[s] = v
            sweep_col[s] = vi * ny + vj
            sweep_tile[s] = tile_of_i[vi] + tile_of_j[vj]
            hits[s] = 0
            partial[s, 0] = partial[s, 1] = partial[s, 2] = 0.0
        hits[s] += 1
        for c in range(3):
            partial[s, c] += pts[i, c]
            rel[kept, c] = pts[i, c] - sensor[c]
        r = math.sqrt(rel[kept, 0] * rel[kept, 0] + rel[kept, 1] * rel[kept, 1] + rel[kept, 2] * rel[kept, 2])
        rng[kept] = r
        ratio[kept] = min(max(rel[kept, 2] / max(r, 1e-9), -1.0), 1.0)
        kept += 1
    return kept, n_hit


@njit(cache=True, nogil=True)
def _carve_candidates(n, count, vsum, slot, sensor, max_range_m, rel, rng, ratio, index):
    """The stored voxels that carving may clear: centroid within ``max_range_m`` of the sensor and not
    hit by this sweep; their positions, centroids relative to the sensor, ranges and clipped
    elevation sines into ``index``, ``rel``, ``rng``, ``ratio``. Returns how many."""
    k = 0
    for q in range(n):
        c = count[q]
        rx, ry, rz = vsum[q, 0] / c - sensor[0], vsum[q, 1] / c - sensor[1], vsum[q, 2] / c - sensor[2]
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        if r < max_range_m and slot[q] < 0:
            rel[k, 0], rel[k, 1], rel[k, 2] = rx, ry, rz
            rng[k] = r
            ratio[k] = min(max(rz / max(r, 1e-9), -1.0), 1.0)
            index[k] = q
            k += 1
    return k


@njit(cache=True, inline="always")
def _direction_bin(azimuth_rad, elevation_rad, az_scale, n_az, el_bin_rad, n_el):
    """Range-image bin of a direction."""
    az = np.int64(np.floor((azimuth_rad + math.pi) * az_scale))
    if az < 0 or az >= n_az:  # only az = n_az at +pi for angles in [-pi, pi]; no division otherwise
        az %= n_az
    el = np.int64(np.floor((elevation_rad + 0.5 * math.pi) / el_bin_rad))
    return min(max(el, 0), n_el - 1) * n_az + az


@njit(cache=True, nogil=True)
def _carve_through(cand_index, cand_rng, cand_az, cand_el, pt_rng, pt_az, pt_el, az_scale, n_az, el_bin_rad, n_el,
                   view_lo_rad, view_hi_rad, margin_m, free_m, vox, index, closest, keep):
    """Clear the candidates this sweep sees through: the nearest return in their range-image bin lies
    more than ``margin_m`` farther, or, within ``free_m`` and well inside the field of view, there
    is none. ``keep[q]`` says which stored voxels remain. Returns how many were cleared."""
    closest[:] = np.inf
    for i in range(len(pt_rng)):
        b = _direction_bin(pt_az[i], pt_el[i], az_scale, n_az, el_bin_rad, n_el)
        closest[b] = min(closest[b], pt_rng[i])
    carved = 0
    for k in range(len(cand_index)):
        beyond = closest[_direction_bin(cand_az[k], cand_el[k], az_scale, n_az, el_bin_rad, n_el)]
        r = cand_rng[k]
        in_view = cand_el[k] > view_lo_rad and cand_el[k] < view_hi_rad
        finite = math.isfinite(beyond)
        if (finite and beyond > r + margin_m) or (not finite and in_view and r < free_m):
            q = cand_index[k]
            keep[q] = False
            index[vox[q]] = -1
            carved += 1
    return carved


@njit(cache=True, nogil=True)
def _add_and_age(n, keep, n_hit, sweep_pos, sweep_col, sweep_tile, hits, partial, fresh, stamp_s, max_age_before_s,
                 dynamic_before_s, vox, col, tile, count, vsum, seen, dyn, slot, index):
    """Fold the sweep into the stored voxels, in the order the map keeps them: the stored ones that
    ``keep`` keeps, then the ``fresh`` ones (sorted ids) appended; then forget the old (not hit since
    ``max_age_before_s``, or dynamic and not hit since ``dynamic_before_s``), compacting in place.
    Frees the sweep slots. Returns (stored voxels, aged)."""
    for s in range(n_hit):
        q = sweep_pos[s]
        if q >= 0:
            count[q] += hits[s]
            for c in range(3):
                vsum[q, c] += partial[s, c]
            seen[q] = stamp_s
            slot[q] = -1
    w = 0
    aged = 0
    for q in range(n):
        if not keep[q]:
            continue
        if seen[q] < max_age_before_s or (dyn[q] and seen[q] < dynamic_before_s):
            index[vox[q]] = -1
            aged += 1
            continue
        if w != q:
            vox[w], col[w], tile[w], count[w], seen[w], dyn[w] = vox[q], col[q], tile[q], count[q], seen[q], dyn[q]
            vsum[w, 0], vsum[w, 1], vsum[w, 2] = vsum[q, 0], vsum[q, 1], vsum[q, 2]
            index[vox[w]] = w
        w += 1
    for v in fresh:
        s = -2 - index[v]
        if stamp_s < max_age_before_s:
            index[v] = -1
            aged += 1
            continue
        vox[w], col[w], tile[w], count[w], seen[w], dyn[w], slot[w] = (v, sweep_col[s], sweep_tile[s], hits[s], stamp_s,
                                                                      False, -1)
        for c in range(3):
            vsum[w, c] = 0.0 + partial[s, c]  # as the dense map did: added to a cleared sum
        index[v] = w
        w += 1
    return w, aged


@njit(cache=True, nogil=True)
def _mark_near(n, count, vsum, centres, radius_sq_m2, dyn):
    """Mark the stored voxels whose centroid lies within a radius (squared) of any centre dynamic;
    returns how many there are."""
    marked = 0
    for q in range(n):
        x, y = vsum[q, 0] / count[q], vsum[q, 1] / count[q]
        best = np.inf
        for k in range(len(centres)):
            dx, dy = x - centres[k, 0], y - centres[k, 1]
            best = min(best, dx * dx + dy * dy)
        if best <= radius_sq_m2:
            dyn[q] = True
            marked += 1
    return marked


@njit(cache=True, nogil=True)
def _mark_columns(n, col, column_marked, dyn):
    """Mark the stored voxels of the marked columns dynamic; returns how many there are."""
    marked = 0
    for q in range(n):
        if column_marked[col[q]]:
            dyn[q] = True
            marked += 1
    return marked


@njit(cache=True, nogil=True)
def _occupancy(n, col, tile, count, vsum, seen, dyn, stamp_s, ground_search_m, min_height_m, max_height_m, ground, cnt,
               cx, cy, top, last):
    """Column sums of the obstacle voxels (``VoxelMap.occupancy``): the local ground of each tile is its
    lowest voxel centroid below ``ground_search_m`` (0 where none), an obstacle voxel lies between the
    height thresholds above it; dynamic voxels not hit at ``stamp_s`` are left out. Sums run in the
    map's order of the voxels, as ``np.bincount`` does."""
    ground[:] = np.inf
    for q in range(n):
        if dyn[q] and seen[q] < stamp_s:
            continue
        z = vsum[q, 2] / count[q]
        if z < ground_search_m:
            ground[tile[q]] = min(ground[tile[q]], z)
    for t in range(len(ground)):
        if not math.isfinite(ground[t]):
            ground[t] = 0.0
    cnt[:] = 0.0
    cx[:] = 0.0
    cy[:] = 0.0
    top[:] = -np.inf
    last[:] = -np.inf
    for q in range(n):
        if dyn[q] and seen[q] < stamp_s:
            continue
        c = count[q]
        height = vsum[q, 2] / c - ground[tile[q]]
        if height > min_height_m and height < max_height_m:
            w = np.float64(c)
            m = col[q]
            cnt[m] += w
            cx[m] += w * (vsum[q, 0] / c)
            cy[m] += w * (vsum[q, 1] / c)
            top[m] = max(top[m], height)
            last[m] = max(last[m], seen[q])


class VoxelMap:
    """The accumulated LiDAR map around the robot (odom frame, metres)."""

    def __init__(self, config: VoxelMapConfig | None = None) -> None:
        self.config = config or VoxelMapConfig()
        nx, ny, nz = self.config.shape
        self._index = np.full(nx * ny * nz, -1, dtype=np.int32)
        self._n = 0
        self._vox = np.zeros(0, dtype=np.int64)
        self._col = np.zeros(0, dtype=np.int64)
        self._tile = np.zeros(0, dtype=np.int64)
        self._count = np.zeros(0, dtype=np.int32)
        self._sum = np.zeros((0, 3))
        self._seen = np.zeros(0)
        self._dyn = np.zeros(0, dtype=bool)
        self._slot = np.zeros(0, dtype=np.int32)
        self._scan_rel = np.zeros((0, 3))
        self._scan_origin = np.zeros(3)
        self._origin = np.zeros(2)
        self._stamp_s = -math.inf
        self._started = False
        # ground tile of column (i, j): tile_of_i[i] + tile_of_j[j], looked up (integer division is slow)
        tile = self._ground_tile
        self._tile_of_i = (np.arange(nx) // tile) * -(-ny // tile)
        self._tile_of_j = np.arange(ny) // tile
        n_el = int(math.ceil(math.pi / self.config.carve_elevation_bin_rad))
        self._closest = np.empty(n_el * self.config.carve_azimuth_bins)
        self._points: dict[str, np.ndarray] = {}
        self._cands: dict[str, np.ndarray] = {}

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Odom position of the window's corner (a multiple of the voxel size)."""
        return float(self._origin[0]), float(self._origin[1])

    @property
    def stamp_s(self) -> float:
        """Time of the latest update (``-inf`` before the first)."""
        return self._stamp_s

    @property
    def _ground_tile(self) -> int:
        """Side of a ground tile in voxels."""
        return max(1, int(round(self.config.ground_tile_m / self.config.voxel_m)))

    def voxel_count(self) -> int:
        """Number of occupied voxels (ground included)."""
        return self._n

    def _reserve(self, n: int) -> None:
        """Room for ``n`` stored voxels (grown by a quarter beyond, so growth is rare)."""
        if len(self._vox) >= n:
            return
        cap = n + n // 4 + 1024
        for name in ("_vox", "_col", "_tile", "_count", "_sum", "_seen", "_dyn", "_slot"):
            a = getattr(self, name)
            grown = np.empty((cap, *a.shape[1:]), dtype=a.dtype)
            grown[:self._n] = a[:self._n]
            setattr(self, name, grown)
        self._slot[self._n:] = -1

    @staticmethod
    def _scratch(buffers: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
        """Per-element buffers holding at least ``n`` entries, reused between updates: per voxel hit by
        a sweep (``pos``, ``vox``, ``col``, ``tile``, ``hits``, ``partial``), per point or carving
        candidate (``rel``, ``rng``, ``ratio``, ``index``) and per stored voxel (``keep``)."""
        if not buffers or len(buffers["rng"]) < n:
            cap = max(n + n // 4, 1024)
            buffers.update(pos=np.empty(cap, np.int64), vox=np.empty(cap, np.int64), col=np.empty(cap, np.int64),
                           tile=np.empty(cap, np.int64), hits=np.empty(cap, np.int64),
                           partial=np.empty((cap, 3)), rel=np.empty((cap, 3)), rng=np.empty(cap),
                           ratio=np.empty(cap), index=np.empty(cap, np.int64), keep=np.empty(cap, bool))
        return buffers

    def _recentre(self, xy: np.ndarray) -> None:
        cfg = self.config
        nx, ny, nz = cfg.shape
        half = 0.5 * cfg.window_xy_m
        target = np.floor((xy - half) / cfg.voxel_m) * cfg.voxel_m
        if self._started and np.all(np.abs(xy - (self._origin + half)) < 0.25 * cfg.window_xy_m):
            return
        if self._started:
            # the voxels move by whole cells; those leaving the window are dropped, the rest are
            # stored in index order from now on
            sx, sy = (int(v) for v in np.round((target - self._origin) / cfg.voxel_m))
            n = self._n
            col, k = np.divmod(self._vox[:n], nz)
            i, j = np.divmod(col, ny)
            i, j = i - sx, j - sy
            inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
            vox = ((i * ny + j) * nz + k)[inside]
            order = np.argsort(vox)
            src = np.flatnonzero(inside)[order]
            self._index[self._vox[:n]] = -1
            m = len(src)
            for name in ("_count", "_sum", "_seen", "_dyn"):
                a = getattr(self, name)
                a[:m] = a[src]
            self._vox[:m] = vox[order]
            i, j = i[inside][order], j[inside][order]
            self._col[:m] = i * ny + j
            self._tile[:m] = self._tile_of_i[i] + self._tile_of_j[j]
            self._n = m
            self._index[self._vox[:m]] = np.arange(m, dtype=np.int32)
        self._origin = target
        self._started = True

    def update(self, scan: LidarScan, end_pose: np.ndarray, twist: np.ndarray = (0.0, 0.0, 0.0)) -> UpdateReport:
        """Add one sweep, taken while the robot moved with body ``twist`` and ending at ``end_pose``.

        Raises ``TimestampError`` when the scan is older than the previous one and
        ``PerceptionInputError`` for a malformed scan, pose or twist; an empty (or all-NaN) scan, or
        one that motion correction makes non-finite, leaves the map as it is and says so in the report.
        """
        if scan.stamp_s < self._stamp_s:
            raise TimestampError(
                f"lidar scan at t={scan.stamp_s:.3f} s is older than the map (t={self._stamp_s:.3f} s)")
        end_pose = np.asarray(end_pose, dtype=np.float64)
        if end_pose.shape != (3,) or not np.isfinite(end_pose).all():
            raise PerceptionInputError(f"voxel map update: pose must be 3 finite numbers, got {end_pose!r}")
        twist = np.asarray(twist, dtype=np.float64)
        if twist.shape != (3,) or not np.isfinite(twist).all():
            raise PerceptionInputError(
                f"voxel map update: twist must be 3 finite numbers (vx, vy, wz), got {twist!r}")
        n_in = len(scan.points_odom_m)
        scan = scan.validated()
        if len(scan.points_odom_m) == 0:
            why = "empty scan" if n_in == 0 else f"all {n_in} points non-finite"
            return UpdateReport(points_in=n_in, points_used=0, carved=0, aged=0, degraded=why)
        pts = motion_correct(scan.points_odom_m, scan.point_dt_s, end_pose, twist)
        if not np.isfinite(pts).all():
            # dropped, such a point would leave its direction with no return: free space to carve
            bad = int((~np.isfinite(pts).all(axis=1)).sum())
            return UpdateReport(points_in=n_in, points_used=0, carved=0, aged=0,
                                degraded=f"motion correction made {bad} of {len(pts)} points non-finite")
        cfg = self.config
        self._recentre(end_pose[:2])
        self._stamp_s = scan.stamp_s
        sensor = np.asarray(scan.sensor_origin_m, dtype=np.float64)
        buf = self._scratch(self._points, len(pts))
        lo = np.array([self._origin[0], self._origin[1], cfg.z_range_m[0]])
        kept, n_hit = _bin_points(pts, lo, cfg.voxel_m, cfg.shape, self._tile_of_i, self._tile_of_j, self._index,
                                  self._slot, buf["pos"], buf["vox"], buf["col"], buf["tile"], buf["hits"],
                                  buf["partial"], buf["rel"], buf["rng"], buf["ratio"], sensor)
        self._scan_origin = sensor
        self._scan_rel = buf["rel"][:kept]
        carved, keep = self._carve(sensor, kept)
        fresh = np.sort(buf["vox"][:n_hit][buf["pos"][:n_hit] < 0])
        self._reserve(self._n + len(fresh))
        self._n, aged = _add_and_age(self._n, keep, n_hit, buf["pos"], buf["col"], buf["tile"], buf["hits"],
                                     buf["partial"], fresh, scan.stamp_s, scan.stamp_s - cfg.max_age_s,
                                     scan.stamp_s - cfg.dynamic_age_s, self._vox, self._col, self._tile, self._count,
                                     self._sum, self._seen, self._dyn, self._slot, self._index)
        return UpdateReport(points_in=n_in, points_used=kept, carved=carved, aged=aged, degraded=None)

    def mark_dynamic(self, centres_xy_m: np.ndarray, radius_m: float) -> int:
        """Mark the voxels within ``radius_m`` of each centre (tracked pedestrians) as dynamic: they leave
        the occupancy as soon as they are not hit and are forgotten after ``dynamic_age_s``, so a
        walking person leaves no trail of obstacles. Returns how many voxels were marked."""
        centres = np.asarray(centres_xy_m, dtype=np.float64).reshape(-1, 2)
        if len(centres) == 0 or self._n == 0:
            return 0
        return _mark_near(self._n, self._count, self._sum, centres, radius_m**2, self._dyn)

    def mark_dynamic_cells(self, cells_ij: np.ndarray) -> int:
        """Mark every voxel in the occupancy cells ``cells_ij`` (M, 2 integer i, j of ``occupancy()``) as
        dynamic (e.g. the trail a pedestrian left before it was tracked). Returns how many were marked."""
        cells = np.asarray(cells_ij, dtype=np.int64).reshape(-1, 2)
        if len(cells) == 0 or self._n == 0:
            return 0
        nx, ny, _ = self.config.shape
        column = cells[:, 0] * ny + cells[:, 1]
        marked = np.zeros(nx * ny, dtype=bool)
        marked[column[(column >= 0) & (column < nx * ny)]] = True
        return _mark_columns(self._n, self._col, marked, self._dyn)

    def _carve(self, sensor: np.ndarray, kept: int) -> tuple[int, np.ndarray]:
        """Clear stored voxels that this sweep sees through (not those it hits now): returns how many,
        and which stored voxels remain. Needs the sweep's slots (``_bin_points``)."""
        cfg = self.config
        cand = self._scratch(self._cands, self._n)
        keep = cand["keep"][:self._n]
        keep[:] = True
        k = _carve_candidates(self._n, self._count, self._sum, self._slot, sensor, cfg.carve_max_range_m,
                              cand["rel"], cand["rng"], cand["ratio"], cand["index"])
        if k == 0:
            return 0, keep
        # angles from NumPy's arctan2 and arcsin as before the kernels: numba's (libm's) differ from
        # them in the last bit now and then, which could move a direction across a bin edge
        pts, rel = self._scan_rel, cand["rel"][:k]
        n_el = int(math.ceil(math.pi / cfg.carve_elevation_bin_rad))
        lo, hi = cfg.sensor_elevation_range_rad
        carved = _carve_through(
            cand["index"][:k], cand["rng"][:k], np.arctan2(rel[:, 1], rel[:, 0]), np.arcsin(cand["ratio"][:k]),
            self._points["rng"][:kept], np.arctan2(pts[:, 1], pts[:, 0]), np.arcsin(self._points["ratio"][:kept]),
            cfg.carve_azimuth_bins / (2 * math.pi), cfg.carve_azimuth_bins, cfg.carve_elevation_bin_rad, n_el,
            lo + cfg.carve_elevation_bin_rad, hi - cfg.carve_elevation_bin_rad, cfg.carve_margin_m,
            cfg.free_if_no_return_m, self._vox, self._index, self._closest, keep)
        return carved, keep

    def last_points(self) -> np.ndarray:
        """(N, 3) motion-corrected points of the latest sweep that fell in the window (odom)."""
        return self._scan_rel + self._scan_origin

    def occupancy(self) -> Occupancy:
        """Downsample the voxels to 2-D obstacle cells between the height thresholds above the local ground
        (dynamic voxels not hit by the latest sweep left out)."""
        cfg = self.config
        nx, ny, _ = cfg.shape
        tile = self._ground_tile
        ground = np.empty(-(-nx // tile) * -(-ny // tile))
        cnt, cx, cy, top, last = (np.empty(nx * ny) for _ in range(5))
        _occupancy(self._n, self._col, self._tile, self._count, self._sum, self._seen, self._dyn, self._stamp_s,
                   cfg.ground_search_m, cfg.min_height_m, cfg.max_height_m, ground, cnt, cx, cy, top, last)
        occupied = cnt > 0
        safe = np.maximum(cnt, 1e-12)
        centroid = np.stack([cx / safe, cy / safe], axis=-1).astype(np.float32)
        return Occupancy(
            occupied=occupied.reshape(nx, ny), centroid_xy_m=centroid.reshape(nx, ny, 2),
            top_m=np.where(occupied, top, 0.0).astype(np.float32).reshape(nx, ny), last_seen_s=last.reshape(nx, ny),
            hits=cnt.astype(np.float32).reshape(nx, ny),
            origin_xy_m=self.origin_xy_m, res_m=cfg.voxel_m, stamp_s=self._stamp_s,
        )
