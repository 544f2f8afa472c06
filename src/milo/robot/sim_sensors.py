"""Synthetic sensors of the ``sim`` backend: a scenario world seen by a Go2's LiDAR, front camera and
handle encoders, so the onboard perception runs closed-loop without hardware.

Both sensors ray-cast the same scene: the flat ground z = 0 coloured by the world's raster
(walkable / off-road), walls as the raster's wall cells extruded to ``wall_height_m``, box and
cylinder obstacles with their heights, pedestrians as upright cylinders (the track's radius and
height), on their tracks or wherever the caller's simulator has moved them. Everything is
deterministic under the seed.

Every surface is a vertical prism on the ground, so what a ray meets depends on its vertical
half-plane (a "column": origin and horizontal direction) and its elevation. ``trace_columns``
marches each column once through the wall raster (the first wall cell is the only one a ray from
below the wall tops can meet) and lists the primitives its footprint crosses; the rays of that
column are then resolved in closed form. The LiDAR's 64 rings share their column; the camera's
pixels share columns binned by azimuth, a quarter of a pixel wide. The camera's colours, texture,
shading and noise are computed in the same kernel, straight into the 8-bit image.
"""

from __future__ import annotations

import functools
import math
import statistics
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from milo.geometry import (
    GO2,
    RobotGeometry,
    body_to_world,
    distance_to_occupied_px,
    handle_to_handler_body,
    integrate_twist,
)
from milo.perception.camera import PinholeCamera
from milo.perception.types import CameraFrame, HandleReading, LidarScan
from milo.spec import Label
from milo.world.model import World
from milo.world.raster import MapRaster, rasterize

HIT_NONE, HIT_GROUND, HIT_WALL, HIT_BOX, HIT_CYLINDER, HIT_PEDESTRIAN = range(6)
"""Kinds of surface a ray can end on (``SimSensors._cast`` output)."""


@dataclass(frozen=True, kw_only=True)
class LidarConfig:
    """A Go2 L1-like LiDAR: a 360 degree sweep of elevation rings, reliable only at short range."""

    mount_xyz_m: tuple[float, float, float] = (0.28, 0.0, 0.30)
    """Optical centre in the body frame."""
    azimuth_steps: int = 720
    """Rays per ring over 360 degrees."""
    elevation_range_rad: tuple[float, float] = (math.radians(-35.0), math.radians(35.0))
    """Lowest and highest ring elevation."""
    rings: int = 64
    """Number of elevation rings (720 x 64 rays give about 32 k returns per sweep in a street scene)."""
    max_range_m: float = 10.0
    """Returns beyond this range are never reported."""
    reliable_range_m: float = 3.0
    """Up to this range every return is kept; beyond it the keep probability falls linearly."""
    far_keep_probability: float = 0.25
    """Keep probability of a return at ``max_range_m``."""
    noise_m: float = 0.01
    """Range noise standard deviation at zero range."""
    noise_per_m: float = 0.002
    """Range noise standard deviation added per metre of range."""
    sweep_s: float = 0.2
    """Duration of one sweep (5 Hz)."""
    motion_distortion: bool = True
    """Report points with the sweep-end pose, as the driver does (the voxel map corrects it)."""


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """Heights and colours of the synthetic scene."""

    wall_height_m: float = 2.0
    """Walls are the raster's wall cells extruded to this height (above both sensors)."""
    camera_max_range_m: float = 12.0
    """Camera rays that hit nothing closer see the sky."""
    image_noise_std: float = 3.0
    """Standard deviation of the per-pixel sensor noise, in 8-bit levels."""
    camera_column_step_rad: float = 5e-4
    """Azimuth bin of the camera's wall columns (1/4.5 of a 2.2 mrad pixel: wall edges move < 0.12 px)."""


@dataclass(frozen=True, kw_only=True)
class HandleSensorConfig:
    """The two magnetic encoders of the handle joint."""

    azimuth_zero_rad: float = 0.0
    """Encoder reading when the handle points straight ahead (a mounting offset the calibration removes)."""
    elevation_zero_rad: float = 0.0
    """Encoder reading when the handle is horizontal."""
    resolution_rad: float = 2.0 * math.pi / 4096
    """Quantisation of a 12-bit magnetic encoder."""
    default_offset_rad: float = 0.6
    """Handle angle away from straight back when the scenario leaves it open."""
    default_elevation_rad: float = 0.55
    """Handle elevation when the scenario leaves it open."""


@njit(cache=True, inline="always")
def _wall_at(grid, ox, oy, inv_res, x, y):
    j = int(math.floor((x - ox) * inv_res))
    i = int(math.floor((y - oy) * inv_res))
    if i < 0 or j < 0 or i >= grid.shape[0] or j >= grid.shape[1]:
        return False
    return grid[i, j] == 2


@njit(cache=True, parallel=True)
def trace_columns(ox, oy, ux, uy, rmax, grid, wall_dist, gox, goy, gres, boxes, cylinders, margin, out_rwall,
                  out_cand, out_ncand):
    """Per column m (origin ``ox, oy``, horizontal unit direction ``ux, uy``): the horizontal distance
    ``out_rwall`` to the first wall cell within ``rmax`` (inf if none) and the primitives whose
    footprint, grown by ``margin``, it crosses: ``out_cand[m, :out_ncand[m]]`` (boxes 0..B-1, then
    cylinders B + q). Walls are found by marching the raster with steps as long as ``wall_dist``
    (metres from each cell to the nearest wall cell) allows, then bisecting the crossing."""
    inv_res = 1.0 / gres
    nb = boxes.shape[0]
    step = 0.5 * gres
    for m in prange(ox.shape[0]):
        px, py, dx, dy = ox[m], oy[m], ux[m], uy[m]
        rw = math.inf
        r = 0.5 * step
        while r < rmax:
            j = int(math.floor((px + r * dx - gox) * inv_res))
            i = int(math.floor((py + r * dy - goy) * inv_res))
            if i < 0 or j < 0 or i >= grid.shape[0] or j >= grid.shape[1]:
                break
            clear = wall_dist[i, j] - 1.5 * gres
            if clear > 0.0:
                r += max(clear, step)
                continue
            if grid[i, j] == 2:
                lo, hi = max(r - step, 0.0), r
                for _ in range(8):
                    mid = 0.5 * (lo + hi)
                    if _wall_at(grid, gox, goy, inv_res, px + mid * dx, py + mid * dy):
                        hi = mid
                    else:
                        lo = mid
                rw = hi
                break
            r += step
        out_rwall[m] = rw
        n = 0
        for b in range(nb):
            c, s = boxes[b, 6], boxes[b, 7]
            rx, ry = px - boxes[b, 0], py - boxes[b, 1]
            lx, ly = c * rx + s * ry, -s * rx + c * ry
            ldx, ldy = c * dx + s * dy, -s * dx + c * dy
            tn, tf = 0.0, rmax
            for a in range(2):
                o, d, h = (lx, ldx, boxes[b, 3] + margin) if a == 0 else (ly, ldy, boxes[b, 4] + margin)
                if abs(d) < 1e-12:
                    if abs(o) > h:
                        tn = math.inf
                    continue
                t1, t2 = (-h - o) / d, (h - o) / d
                tn = max(tn, min(t1, t2))
                tf = min(tf, max(t1, t2))
            if tn <= tf:
                out_cand[m, n] = b
                n += 1
        for q in range(cylinders.shape[0]):
            rx, ry = cylinders[q, 0] - px, cylinders[q, 1] - py
            along = min(max(rx * dx + ry * dy, 0.0), rmax)
            ex, ey = rx - along * dx, ry - along * dy
            rr = cylinders[q, 2] + margin
            if ex * ex + ey * ey <= rr * rr:
                out_cand[m, n] = nb + q
                n += 1
        out_ncand[m] = n


@njit(cache=True, inline="always")
def _first_hit(px, py, pz, dx, dy, dz, best, rwall, wall_h, cand, ncand, boxes, cylinders):
    """(t, kind, primitive index, normal x, normal y) of the first surface along one unit ray of a
    column traced by ``trace_columns``; ``best`` is the range limit. A pedestrian's index is its track."""
    kind = HIT_NONE
    idx = -1
    nx, ny = 0.0, 0.0
    if dz < -1e-9:
        tg = -pz / dz
        if tg < best:
            best, kind = tg, HIT_GROUND
    nb = boxes.shape[0]
    for m in range(ncand):
        b = cand[m]
        if b < nb:
            c, s = boxes[b, 6], boxes[b, 7]
            rx, ry = px - boxes[b, 0], py - boxes[b, 1]
            lx, ly = c * rx + s * ry, -s * rx + c * ry
            ldx, ldy = c * dx + s * dy, -s * dx + c * dy
            tn, tf = -1e30, 1e30
            axis = -1
            ok = True
            for a in range(3):
                if a == 0:
                    o, d, h0, h1 = lx, ldx, -boxes[b, 3], boxes[b, 3]
                elif a == 1:
                    o, d, h0, h1 = ly, ldy, -boxes[b, 4], boxes[b, 4]
                else:
                    o, d, h0, h1 = pz, dz, 0.0, boxes[b, 5]
                if abs(d) < 1e-12:
                    if o < h0 or o > h1:
                        ok = False
                    continue
                t1, t2 = (h0 - o) / d, (h1 - o) / d
                if t1 > t2:
                    t1, t2 = t2, t1
                if t1 > tn:
                    tn, axis = t1, a
                tf = min(tf, t2)
            if ok and tn <= tf and 1e-6 < tn < best:
                best, kind, idx = tn, HIT_BOX, b
                if axis == 0:
                    sg = -1.0 if ldx > 0 else 1.0
                    nx, ny = sg * c, sg * s
                elif axis == 1:
                    sg = -1.0 if ldy > 0 else 1.0
                    nx, ny = -sg * s, sg * c
                else:
                    nx, ny = 0.0, 0.0
            continue
        q = b - nb
        r = cylinders[q, 2]
        rx, ry = px - cylinders[q, 0], py - cylinders[q, 1]
        a2 = dx * dx + dy * dy
        b2 = 2.0 * (rx * dx + ry * dy)
        c2 = rx * rx + ry * ry - r * r
        disc = b2 * b2 - 4.0 * a2 * c2
        if a2 < 1e-12 or disc < 0.0:
            continue
        t = (-b2 - math.sqrt(disc)) / (2.0 * a2)
        tag = cylinders[q, 4]
        if 1e-6 < t < best:
            z = pz + t * dz
            if 0.0 <= z <= cylinders[q, 3]:
                best = t
                kind, idx = (HIT_PEDESTRIAN, int(tag)) if tag >= 0.0 else (HIT_CYLINDER, q)
                nx, ny = (rx + t * dx) / r, (ry + t * dy) / r
            elif z > cylinders[q, 3] and dz < 0.0:
                tc = (cylinders[q, 3] - pz) / dz
                hx, hy = rx + tc * dx, ry + tc * dy
                if 1e-6 < tc < best and hx * hx + hy * hy <= r * r:
                    best = tc
                    kind, idx = (HIT_PEDESTRIAN, int(tag)) if tag >= 0.0 else (HIT_CYLINDER, q)
                    nx, ny = 0.0, 0.0
    hl = math.sqrt(dx * dx + dy * dy)
    if rwall < best * hl:
        tw = rwall / hl
        z = pz + tw * dz
        if 0.0 <= z <= wall_h:
            best, kind, idx = tw, HIT_WALL, -1
            nx, ny = -dx / hl, -dy / hl
    return best, kind, idx, nx, ny


@njit(cache=True, parallel=True)
def cast_rays(origins, dirs, column, max_range, rwall, cand, ncand, wall_h, boxes, cylinders, out_t, out_kind, out_id,
              out_n):
    """First hit of each unit ray k (origin below the wall tops) in its column ``column[k]``:
    distance ``out_t``, kind (``HIT_*``), primitive index and horizontal surface normal ``out_n``."""
    for k in prange(dirs.shape[0]):
        m = column[k]
        t, kind, idx, nx, ny = _first_hit(origins[k, 0], origins[k, 1], origins[k, 2], dirs[k, 0], dirs[k, 1],
                                          dirs[k, 2], max_range, rwall[m], wall_h, cand[m], ncand[m], boxes, cylinders)
        out_t[k] = t
        out_kind[k] = kind
        out_id[k] = idx
        out_n[k, 0] = nx
        out_n[k, 1] = ny


@njit(cache=True, parallel=True)
def cast_sweep(ox, oy, oz, ux, uy, cos_el, sin_el, max_range, rwall, cand, ncand, wall_h, boxes, cylinders, out_t,
               out_kind):
    """LiDAR sweep: ray m * R + e leaves column m's origin (``ox, oy, oz``) along its direction
    (``ux, uy``) at ring elevation e (``cos_el, sin_el``, R rings); first-hit distance and kind."""
    rings = cos_el.shape[0]
    for m in prange(ox.shape[0]):
        for e in range(rings):
            t, kind, _, _, _ = _first_hit(ox[m], oy[m], oz, cos_el[e] * ux[m], cos_el[e] * uy[m], sin_el[e],
                                          max_range, rwall[m], wall_h, cand[m], ncand[m], boxes, cylinders)
            out_t[m * rings + e] = t
            out_kind[m * rings + e] = kind


@njit(cache=True)
def sweep_keep(t, kind, uniform, reliable_m, max_m, far_keep):
    """Indices of the rays whose return is reported: a hit, kept with probability 1 up to
    ``reliable_m`` falling linearly to ``far_keep`` at ``max_m`` (``uniform`` one draw per ray)."""
    out = np.empty(t.shape[0], dtype=np.int64)
    n = 0
    for k in range(t.shape[0]):
        p = 1.0 if t[k] <= reliable_m else 1.0 - (t[k] - reliable_m) / (max_m - reliable_m) * (1.0 - far_keep)
        if kind[k] != HIT_NONE and uniform[k] < p:
            out[n] = k
            n += 1
    return out[:n]


@njit(cache=True)
def sweep_points(keep, t, normal, noise_m, noise_per_m, dirs_body, mount, poses, rings, out):
    """Odom points ``out`` (K, 3) of the kept rays: range plus ``normal`` x (``noise_m`` + ``noise_per_m``
    x range) along the body ray from the mount, placed with ``poses[k // rings]`` (x, y, cos yaw, sin yaw;
    a single row: the same pose for all)."""
    for n in range(keep.shape[0]):
        k = keep[n]
        r = t[k] + normal[n] * (noise_m + noise_per_m * t[k])
        bx = mount[0] + r * dirs_body[k, 0]
        by = mount[1] + r * dirs_body[k, 1]
        p = poses[0] if poses.shape[0] == 1 else poses[k // rings]
        out[n, 0] = p[0] + p[2] * bx - p[3] * by
        out[n, 1] = p[1] + p[3] * bx + p[2] * by
        out[n, 2] = mount[2] + r * dirs_body[k, 2]


@njit(cache=True, inline="always")
def _mix64(z):
    """SplitMix64 finaliser: a counter-based random generator, the same in any thread order."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, parallel=True)
def render_camera(dirs_body, column, pose, origin, max_range, rwall, cand, ncand, wall_h, boxes, cylinders, grid,
                  gox, goy, gres, walkable, colours, noise_key, noise_std, normals, out):
    """The camera image ``out`` (H, W, 3) uint8: pixel k's body ray ``dirs_body[k]`` in its azimuth
    column ``column[k]``, coloured by what it hits (``colours`` rows as ``_COLOURS``: ground by raster
    label with an 8 cm texture, shaded walls with 15 cm stripes, boxes, cylinders, people in trousers,
    shirt by track and skin, sky), plus Gaussian noise: 12-bit indices into the quantile table
    ``normals`` from a hash of ``noise_key`` and k."""
    h, w = out.shape[0], out.shape[1]
    flat = out.reshape(-1)
    shirts = colours.shape[0] - 8
    c, s = math.cos(pose[2]), math.sin(pose[2])
    inv_res = 1.0 / gres
    mask = np.uint64(0xFFF)
    for v in prange(h):
        for u in range(w):
            k = v * w + u
            bx, by, dz = dirs_body[k, 0], dirs_body[k, 1], dirs_body[k, 2]
            dx, dy = c * bx - s * by, s * bx + c * by
            m = column[k]
            t, kind, idx, nx, ny = _first_hit(origin[0], origin[1], origin[2], dx, dy, dz, max_range, rwall[m],
                                              wall_h, cand[m], ncand[m], boxes, cylinders)
            shade = 0.6 + 0.4 * abs(-0.6 * nx + 0.8 * ny)
            z = origin[2] + t * dz
            if kind == HIT_NONE:
                ci, scale, add = 0, 0.85 + 0.15 * (1.0 - min(max(dz * 3.0, 0.0), 1.0)), 0.0
            elif kind == HIT_GROUND:
                x, y = origin[0] + t * dx, origin[1] + t * dy
                j = int(math.floor((x - gox) * inv_res))
                i = int(math.floor((y - goy) * inv_res))
                walk = 0 <= i < grid.shape[0] and 0 <= j < grid.shape[1] and grid[i, j] == walkable
                tex = ((math.floor(x * 12.5) * 73856093) ^ (math.floor(y * 12.5) * 19349663)) % 1000 / 500.0 - 1.0
                ci, scale, add = (1 if walk else 2), 1.0, (10.0 if walk else 22.0) * tex
            elif kind == HIT_WALL:
                ci, scale, add = 3, shade, (math.floor(z / 0.15) % 2) * 10.0
            elif kind == HIT_PEDESTRIAN:
                ci = 8 + idx % shirts if 0.85 <= z <= 1.5 else (6 if z < 0.85 else 7)
                scale, add = shade, 0.0
            else:
                ci, scale, add = (4 if kind == HIT_BOX else 5), shade, 0.0
            bits = _mix64(noise_key ^ np.uint64(k))
            for ch in range(3):
                val = colours[ci, ch] * scale + add + noise_std * normals[(bits >> np.uint64(12 * ch)) & mask]
                flat[3 * k + ch] = np.uint8(min(max(val, 0.0), 255.0))


@functools.cache
def _normal_quantiles() -> np.ndarray:
    """N(0, 1) at the 4,096 quantile midpoints (+-3.7 sigma): a 12-bit random index into it is a
    Gaussian draw, from a table that stays in the L1 cache."""
    nd = statistics.NormalDist()
    return np.array([nd.inv_cdf((i + 0.5) / 4096) for i in range(4096)], dtype=np.float32)


def _body_to_world3(pose: np.ndarray, p_body: np.ndarray) -> np.ndarray:
    """Body-frame 3-D points -> world frame (``body_to_world`` on x, y; z kept)."""
    p = np.atleast_2d(np.asarray(p_body, dtype=np.float64))
    world = np.concatenate([body_to_world(np.atleast_2d(pose), p[..., :2]), p[..., 2:]], axis=-1)
    return world.reshape(np.shape(p_body))


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


@functools.cache
def _lidar_rays(cfg: LidarConfig) -> tuple[np.ndarray, ...]:
    """Ring geometry, shared by every ``SimSensors`` of one config: column azimuths in the body frame,
    cos and sin of the ring elevations, body rays (N, 3) (ray = column x rings + ring), column and ray times."""
    az = np.linspace(-math.pi, math.pi, cfg.azimuth_steps, endpoint=False)
    el = np.linspace(*cfg.elevation_range_rad, cfg.rings)
    a, e = np.meshgrid(az, el, indexing="ij")
    dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    column_dt = -cfg.sweep_s * (1.0 - (np.arange(cfg.azimuth_steps) + 1) / cfg.azimuth_steps)
    return _read_only(az, np.cos(el), np.sin(el), dirs, column_dt, np.repeat(column_dt, cfg.rings))


@functools.cache
def _camera_rays(camera: PinholeCamera, column_step_rad: float) -> tuple[np.ndarray, ...]:
    """Pixel geometry, shared by every ``SimSensors`` of one camera: body rays (H x W, 3), each pixel's
    azimuth column and the columns' body azimuths."""
    h, w = camera.shape
    v, u = np.mgrid[0:h, 0:w]
    dirs = camera.pixel_rays_body(u + 0.5, v + 0.5).reshape(-1, 3)
    az = np.arctan2(dirs[:, 1], dirs[:, 0])
    lo = float(az.min())
    column = np.round((az - lo) / column_step_rad).astype(np.int32)
    return _read_only(dirs, column, lo + column_step_rad * np.arange(int(column.max()) + 1))


def _pose_rows(poses: np.ndarray) -> np.ndarray:
    """(M, 3) poses -> (M, 4) x, y, cos yaw, sin yaw."""
    return np.column_stack([poses[:, 0], poses[:, 1], np.cos(poses[:, 2]), np.sin(poses[:, 2])])


_COLOURS = np.array([
    [205.0, 222.0, 240.0],  # sky
    [150.0, 148.0, 142.0],  # walkable ground
    [72.0, 118.0, 52.0],  # off-road ground
    [176.0, 96.0, 72.0],  # wall
    [165.0, 118.0, 62.0],  # box
    [235.0, 140.0, 30.0],  # cylinder
    [45.0, 45.0, 70.0],  # trousers
    [215.0, 175.0, 140.0],  # skin
    [40.0, 90.0, 170.0],  # shirts, by pedestrian track index
    [170.0, 40.0, 60.0],
    [60.0, 140.0, 80.0],
    [120.0, 60.0, 150.0],
])
"""RGB of the camera's surfaces, in ``render_camera``'s order."""


@dataclass(kw_only=True)
class SimSensors:
    """The Go2's sensors in a scenario world: call with the robot's pose (x, y, yaw) in odom and the time."""

    world: World
    """The world the sensors see."""
    seed: int = 0
    """Seed of every random draw (noise, dropouts); the same seed, pose and time give the same data."""
    lidar_config: LidarConfig = field(default_factory=LidarConfig)
    """LiDAR model."""
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    """Camera model of the rectified frames."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Scene heights and rendering options."""
    handle_config: HandleSensorConfig = field(default_factory=HandleSensorConfig)
    """Handle encoder model."""
    geometry: RobotGeometry = GO2
    """Robot and handle geometry."""

    def __post_init__(self) -> None:
        self._raster: MapRaster | None = None
        self._wall_dist: np.ndarray | None = None
        (self._lidar_az, self._lidar_cos_el, self._lidar_sin_el, self._lidar_dirs, self._lidar_column_dt,
         self._lidar_dt) = _lidar_rays(self.lidar_config)
        self._cam_dirs, self._cam_column, self._cam_column_az = _camera_rays(self.camera,
                                                                             self.scene.camera_column_step_rad)
        self._static_boxes = np.array([(*o.center, o.yaw_rad, 0.5 * o.size_m[0], 0.5 * o.size_m[1], o.height_m,
                                        math.cos(o.yaw_rad), math.sin(o.yaw_rad))
                                       for o in self.world.obstacles if o.shape == "box"], dtype=np.float64)
        self._static_cylinders = np.array([(*o.center, o.radius_m, o.height_m, -1.0)
                                           for o in self.world.obstacles if o.shape == "cylinder"], dtype=np.float64)
        self._ped_heights = np.array([tr.height_m for tr in self.world.pedestrians], dtype=np.float64)

    @property
    def raster(self) -> MapRaster:
        """The world's label map (walls and walkable ground), built on first use."""
        if self._raster is None:
            self._raster = rasterize(self.world)
        return self._raster

    def _rng(self, stream: int, t_s: float) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, int(round(t_s * 1e6))])

    def _pedestrian_rows(self, t_s: float, pedestrians: np.ndarray | None) -> np.ndarray:
        """(P, 3) x, y, radius of every track (radius 0 when absent): the caller's, or the tracks' at ``t_s``."""
        n = len(self.world.pedestrians)
        if pedestrians is None:
            rows = np.zeros((n, 3))
            for k, tr in enumerate(self.world.pedestrians):
                p = tr.position(t_s)
                if p is not None:
                    rows[k] = (p[0], p[1], tr.radius_m)
            return rows
        rows = np.asarray(pedestrians, dtype=np.float64)
        if rows.shape != (n, 3):
            raise ValueError(f"pedestrians: expected ({n}, 3) x, y, radius for the world's {n} tracks, "
                             f"got shape {rows.shape}")
        return rows

    def _primitives(self, t_s: float, pedestrians: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (B, 8): cx, cy, yaw, half length, half width, height, cos and sin of yaw; cylinders
        (C, 5): cx, cy, radius, height, pedestrian track index (-1 for obstacles)."""
        rows = self._pedestrian_rows(t_s, pedestrians)
        present = np.flatnonzero(rows[:, 2] > 0.0)
        peds = np.column_stack([rows[present], self._ped_heights[present], present.astype(np.float64)])
        cyl = np.concatenate([self._static_cylinders.reshape(-1, 5), peds.reshape(-1, 5)])
        return np.ascontiguousarray(self._static_boxes.reshape(-1, 8)), np.ascontiguousarray(cyl)

    def _columns(self, ox: np.ndarray, oy: np.ndarray, az: np.ndarray, rmax_m: float, boxes: np.ndarray,
                 cylinders: np.ndarray, margin_m: float) -> tuple[np.ndarray, ...]:
        """Column directions (ux, uy), first-wall distances and primitive lists (``trace_columns``)."""
        r = self.raster
        if self._wall_dist is None:
            self._wall_dist = distance_to_occupied_px(r.labels == Label.WALL).astype(np.float64) * r.res_m
        m = len(az)
        ux, uy = np.cos(az), np.sin(az)
        rwall = np.empty(m)
        cand = np.empty((m, max(len(boxes) + len(cylinders), 1)), dtype=np.int32)
        ncand = np.empty(m, dtype=np.int32)
        trace_columns(np.ascontiguousarray(np.broadcast_to(ox, m)), np.ascontiguousarray(np.broadcast_to(oy, m)),
                      ux, uy, rmax_m, r.labels, self._wall_dist, r.origin_xy_m[0], r.origin_xy_m[1], r.res_m, boxes,
                      cylinders, margin_m, rwall, cand, ncand)
        return ux, uy, rwall, cand, ncand

    def walkable_truth(self, pose: np.ndarray, t_s: float) -> np.ndarray:
        """(H, W) bool: the camera pixels whose ray first meets walkable ground, for a robot at ``pose``
        (x, y, yaw) at ``t_s`` (the ground truth the segmenters are scored against)."""
        cam = self.camera
        dirs = self._cam_dirs
        c, s = np.cos(pose[2]), np.sin(pose[2])
        d = np.column_stack([c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]])
        o = np.array([pose[0] + c * cam.extrinsics.position_m[0], pose[1] + s * cam.extrinsics.position_m[0],
                      cam.extrinsics.position_m[2]])
        t_hit, kind, _, _ = self._cast(np.broadcast_to(o, d.shape), d, 12.0, t_s)
        hit = o + t_hit[:, None] * d
        return ((kind == HIT_GROUND) & (self.raster.label_at(hit[:, :2]) == Label.WALKABLE)).reshape(cam.shape)

    def _cast(self, origins: np.ndarray, dirs: np.ndarray, max_range_m: float, t_s: float,
              pedestrians: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """First hit of any unit rays (N, 3) from origins (N, 3) below the wall tops: distance, kind
        (``HIT_*``), primitive index (a pedestrian's track) and horizontal normal (N, 2)."""
        boxes, cyl = self._primitives(t_s, pedestrians)
        origins = np.ascontiguousarray(origins, dtype=np.float64)
        dirs = np.ascontiguousarray(dirs, dtype=np.float64)
        n = len(dirs)
        _, _, rwall, cand, ncand = self._columns(origins[:, 0], origins[:, 1], np.arctan2(dirs[:, 1], dirs[:, 0]),
                                                 max_range_m, boxes, cyl, 0.0)
        out_t = np.empty(n)
        out_kind = np.empty(n, dtype=np.int8)
        out_id = np.empty(n, dtype=np.int32)
        out_n = np.empty((n, 2))
        cast_rays(origins, dirs, np.arange(n, dtype=np.int32), max_range_m, rwall, cand, ncand,
                  self.scene.wall_height_m, boxes, cyl, out_t, out_kind, out_id, out_n)
        return out_t, out_kind, out_id, out_n

    def lidar(self, pose: np.ndarray, t_s: float, twist: np.ndarray = (0.0, 0.0, 0.0),
              pedestrians: np.ndarray | None = None) -> LidarScan:
        """One sweep ending at ``t_s`` with the robot at ``pose`` then, moving at body ``twist`` (vx, vy, wz)
        during the sweep. Points are reported in odom with the sweep-end pose (motion-distorted)
        unless ``motion_distortion`` is off. ``pedestrians`` (P, 3): x, y, radius in odom of the
        world's P tracks (radius <= 0: absent), held for the sweep; ``None``: on their tracks at ``t_s``."""
        cfg = self.lidar_config
        pose = np.asarray(pose, dtype=np.float64)
        twist = np.asarray(twist, dtype=np.float64)
        n_col = cfg.azimuth_steps
        col_pose = integrate_twist(np.broadcast_to(pose, (n_col, 3)), np.broadcast_to(twist, (n_col, 3)),
                                   self._lidar_column_dt)
        mount = np.asarray(cfg.mount_xyz_m, dtype=np.float64)
        col_origin = _body_to_world3(col_pose, np.broadcast_to(mount, (n_col, 3)))
        boxes, cyl = self._primitives(t_s, pedestrians)
        ux, uy, rwall, cand, ncand = self._columns(col_origin[:, 0], col_origin[:, 1], col_pose[:, 2] + self._lidar_az,
                                                   cfg.max_range_m, boxes, cyl, 0.0)
        n = n_col * cfg.rings
        t = np.empty(n)
        kind = np.empty(n, dtype=np.int8)
        cast_sweep(np.ascontiguousarray(col_origin[:, 0]), np.ascontiguousarray(col_origin[:, 1]), float(mount[2]),
                   ux, uy, self._lidar_cos_el, self._lidar_sin_el, cfg.max_range_m, rwall, cand, ncand,
                   self.scene.wall_height_m, boxes, cyl, t, kind)
        rng = self._rng(1, t_s)
        keep = sweep_keep(t, kind, rng.random(n), cfg.reliable_range_m, cfg.max_range_m, cfg.far_keep_probability)
        pts = np.empty((len(keep), 3), dtype=np.float32)
        # a return is mount + range x body ray in the frame of the pose it was measured from; the driver
        # reports it in the sweep-end frame instead (motion distortion)
        sweep_points(keep, t, rng.normal(0.0, 1.0, len(keep)), cfg.noise_m, cfg.noise_per_m, self._lidar_dirs, mount,
                     _pose_rows(pose[None] if cfg.motion_distortion else col_pose), cfg.rings, pts)
        sensor = _body_to_world3(pose, mount)
        return LidarScan(points_odom_m=pts, point_dt_s=self._lidar_dt[keep].astype(np.float32),
                         stamp_s=t_s, sensor_origin_m=(float(sensor[0]), float(sensor[1]), float(sensor[2])))

    def camera_frame(self, pose: np.ndarray, t_s: float, pedestrians: np.ndarray | None = None) -> CameraFrame:
        """The rectified front-camera image at ``t_s`` with the robot at ``pose``; ``pedestrians`` as
        for ``lidar``."""
        pose = np.asarray(pose, dtype=np.float64)
        origin = _body_to_world3(pose, np.asarray(self.camera.extrinsics.position_m, dtype=np.float64))
        boxes, cyl = self._primitives(t_s, pedestrians)
        max_range = self.scene.camera_max_range_m
        # a pixel's ray is up to half a column step off its column's azimuth: grow the footprints
        # by twice what that moves a ray at the far end
        margin = max_range * self.scene.camera_column_step_rad
        _, _, rwall, cand, ncand = self._columns(origin[0], origin[1], pose[2] + self._cam_column_az, max_range,
                                                 boxes, cyl, margin)
        r = self.raster
        h, w = self.camera.shape
        image = np.empty((h, w, 3), dtype=np.uint8)
        key = np.uint64(self._rng(2, t_s).integers(0, 2**63))
        render_camera(self._cam_dirs, self._cam_column, pose, origin, max_range, rwall, cand, ncand,
                      self.scene.wall_height_m, boxes, cyl, r.labels, r.origin_xy_m[0], r.origin_xy_m[1], r.res_m,
                      int(Label.WALKABLE), _COLOURS, key, self.scene.image_noise_std, _normal_quantiles(), image)
        return CameraFrame(image=image, camera=self.camera, stamp_s=t_s)

    def handle_angles(self) -> tuple[float, float, float]:
        """True (azimuth, elevation, length) of the handle for this world's handler set-up."""
        spec = self.world.handler
        cfg = self.handle_config
        offset = spec.azimuth_offset_rad if spec.azimuth_offset_rad is not None else cfg.default_offset_rad
        elev = spec.elevation_rad if spec.elevation_rad is not None else cfg.default_elevation_rad
        sign = -1.0 if spec.side == "right" else 1.0
        return sign * (math.pi - offset), elev, spec.handle_length_m

    def handle(self, t_s: float, angles: tuple[float, float, float] | None = None) -> HandleReading:
        """Encoder readings (with their zero offsets and quantisation) and the handle length at ``t_s``
        for the true ``angles`` (azimuth_rad, elevation_rad, length_m), e.g. the simulator's per-episode
        handle (``milo.geometry.handler_to_handle_angles`` of its handler); ``None``: ``handle_angles()``."""
        az, el, length = self.handle_angles() if angles is None else angles
        cfg = self.handle_config
        q = cfg.resolution_rad
        raw_az = math.remainder(az + cfg.azimuth_zero_rad, 2.0 * math.pi)
        raw_el = el + cfg.elevation_zero_rad
        return HandleReading(azimuth_rad=round(raw_az / q) * q, elevation_rad=round(raw_el / q) * q,
                             length_m=float(length), stamp_s=t_s)

    def handler_xy_world(self, pose: np.ndarray, angles: tuple[float, float, float] | None = None) -> np.ndarray:
        """True handler position (x, y) in odom for a robot pose and handle ``angles`` (as for ``handle``):
        the reference for evaluation."""
        az, el, length = self.handle_angles() if angles is None else angles
        return body_to_world(np.asarray(pose, dtype=np.float64), handle_to_handler_body(az, el, length, self.geometry))
