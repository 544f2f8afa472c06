"""Reference of the ``sim`` backend's synthetic LiDAR and camera (``milo.robot.sim_sensors``) as they
were before the column kernels: every ray marched on its own through the wall raster, every
primitive tested against every ray, the camera's colours, texture, shading and noise applied in
full-size NumPy passes.

It is the baseline ``bench/sim_sensors.py`` reports its speed-up over and what the tests compare
the fast kernels with (same geometry and colours; the camera noise is drawn differently).
``ReferenceSimSensors`` reads the world, configuration, seed and raster of a ``SimSensors``, so
both see one scene, and precomputes what the old ``SimSensors`` did (ray directions, the wall
distance field), so its cost is the old cost.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit, prange

from milo.geometry import integrate_twist
from milo.perception.types import CameraFrame, LidarScan
from milo.robot.sim_sensors import SimSensors
from milo.spec import Label

HIT_NONE, HIT_GROUND, HIT_WALL, HIT_BOX, HIT_CYLINDER, HIT_PEDESTRIAN = range(6)


@njit(cache=True, inline="always")
def _wall_at(grid, ox, oy, inv_res, x, y):
    j = int(math.floor((x - ox) * inv_res))
    i = int(math.floor((y - oy) * inv_res))
    if i < 0 or j < 0 or i >= grid.shape[0] or j >= grid.shape[1]:
        return False
    return grid[i, j] == 2


@njit(cache=True, parallel=True)
def reference_cast_rays(origins, dirs, max_range, grid, wall_dist, gox, goy, gres, wall_h, boxes, cylinders, out_t,
                        out_kind, out_id, out_n):
    """First hit along each ray: distance ``out_t``, surface kind (``HIT_*``), primitive index and the
    horizontal surface normal ``out_n`` (N, 2) for shading.

    ``boxes`` (B, 6): cx, cy, yaw, half length, half width, height. ``cylinders`` (C, 5): cx, cy,
    radius, height, is_pedestrian. ``dirs`` must be unit vectors. Walls are found by marching the
    raster with steps as long as ``wall_dist`` (metres from each cell to the nearest wall cell) allows.
    """
    n = dirs.shape[0]
    inv_res = 1.0 / gres
    for k in prange(n):
        px, py, pz = origins[k, 0], origins[k, 1], origins[k, 2]
        dx, dy, dz = dirs[k, 0], dirs[k, 1], dirs[k, 2]
        best = max_range
        kind = 0
        idx = -1
        nx, ny = 0.0, 0.0
        if dz < -1e-9:
            tg = -pz / dz
            if tg < best:
                best, kind = tg, 1
        for b in range(boxes.shape[0]):
            c, s = math.cos(boxes[b, 2]), math.sin(boxes[b, 2])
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
                best, kind, idx = tn, 3, b
                if axis == 0:
                    sg = -1.0 if ldx > 0 else 1.0
                    nx, ny = sg * c, sg * s
                elif axis == 1:
                    sg = -1.0 if ldy > 0 else 1.0
                    nx, ny = -sg * s, sg * c
                else:
                    nx, ny = 0.0, 0.0
        for q in range(cylinders.shape[0]):
            r = cylinders[q, 2]
            rx, ry = px - cylinders[q, 0], py - cylinders[q, 1]
            a2 = dx * dx + dy * dy
            b2 = 2.0 * (rx * dx + ry * dy)
            c2 = rx * rx + ry * ry - r * r
            disc = b2 * b2 - 4.0 * a2 * c2
            if a2 < 1e-12 or disc < 0.0:
                continue
            t = (-b2 - math.sqrt(disc)) / (2.0 * a2)
            if 1e-6 < t < best:
                z = pz + t * dz
                if 0.0 <= z <= cylinders[q, 3]:
                    best, idx = t, q
                    kind = 5 if cylinders[q, 4] > 0.5 else 4
                    nx, ny = (rx + t * dx) / r, (ry + t * dy) / r
                elif z > cylinders[q, 3] and dz < 0.0:
                    tc = (cylinders[q, 3] - pz) / dz
                    hx, hy = rx + tc * dx, ry + tc * dy
                    if 1e-6 < tc < best and hx * hx + hy * hy <= r * r:
                        best, idx = tc, q
                        kind = 5 if cylinders[q, 4] > 0.5 else 4
                        nx, ny = 0.0, 0.0
        hl = math.sqrt(dx * dx + dy * dy)
        if hl > 1e-9 and not (pz > wall_h and dz >= 0.0):
            step = 0.5 * gres / hl
            t = 0.5 * step
            limit = best if dz <= 0.0 else min(best, (wall_h - pz) / dz + step)
            while t < limit:
                j = int(math.floor((px + t * dx - gox) * inv_res))
                i = int(math.floor((py + t * dy - goy) * inv_res))
                if i < 0 or j < 0 or i >= grid.shape[0] or j >= grid.shape[1]:
                    break
                clear = wall_dist[i, j] - 1.5 * gres
                if clear > 0.0:
                    t += max(clear / hl, step)
                    continue
                if grid[i, j] == 2:
                    lo, hi = max(t - step, 0.0), t
                    for _ in range(8):
                        mid = 0.5 * (lo + hi)
                        if _wall_at(grid, gox, goy, inv_res, px + mid * dx, py + mid * dy):
                            hi = mid
                        else:
                            lo = mid
                    z = pz + hi * dz
                    if 0.0 <= z <= wall_h:
                        best, kind, idx = hi, 2, -1
                        nx, ny = -dx / hl, -dy / hl
                        break
                t += step
        out_t[k] = best
        out_kind[k] = kind
        out_id[k] = idx
        out_n[k, 0] = nx
        out_n[k, 1] = ny


def _ensure_2d(a: np.ndarray, cols: int) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, cols))


def _rays_world(pose: np.ndarray, dirs_body: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(dirs_body)
    out[:, 0] = c * dirs_body[:, 0] - s * dirs_body[:, 1]
    out[:, 1] = s * dirs_body[:, 0] + c * dirs_body[:, 1]
    out[:, 2] = dirs_body[:, 2]
    return out


def _body_to_world3(pose: np.ndarray, p_body: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose)
    c = np.cos(pose[..., 2])
    s = np.sin(pose[..., 2])
    x = pose[..., 0] + c * p_body[..., 0] - s * p_body[..., 1]
    y = pose[..., 1] + s * p_body[..., 0] + c * p_body[..., 1]
    return np.stack([x, y, p_body[..., 2]], axis=-1)


_GROUND_COLOURS = {
    int(Label.WALKABLE): np.array([150.0, 148.0, 142.0]),
    int(Label.OFFROAD): np.array([72.0, 118.0, 52.0]),
}
_WALL_COLOUR = np.array([176.0, 96.0, 72.0])
_BOX_COLOUR = np.array([165.0, 118.0, 62.0])
_CYLINDER_COLOUR = np.array([235.0, 140.0, 30.0])
_SKY_COLOUR = np.array([205.0, 222.0, 240.0])
_SHIRT_COLOURS = np.array([[40.0, 90.0, 170.0], [170.0, 40.0, 60.0], [60.0, 140.0, 80.0], [120.0, 60.0, 150.0]])


def _texture(x: np.ndarray, y: np.ndarray, cell_m: float) -> np.ndarray:
    i = np.floor(x / cell_m).astype(np.int64)
    j = np.floor(y / cell_m).astype(np.int64)
    h = (i * 73856093) ^ (j * 19349663)
    return ((h % 1000) / 500.0 - 1.0).astype(np.float64)


def _redistort(points: np.ndarray, ray_pose: np.ndarray, end_pose: np.ndarray) -> np.ndarray:
    c, s = np.cos(ray_pose[:, 2]), np.sin(ray_pose[:, 2])
    dx, dy = points[:, 0] - ray_pose[:, 0], points[:, 1] - ray_pose[:, 1]
    bx, by = c * dx + s * dy, -s * dx + c * dy
    ce, se = math.cos(end_pose[2]), math.sin(end_pose[2])
    return np.stack([end_pose[0] + ce * bx - se * by, end_pose[1] + se * bx + ce * by, points[:, 2]], axis=1)


class ReferenceSimSensors:
    """The old ``SimSensors`` LiDAR and camera over the scene of ``sensors`` (pedestrians on their tracks)."""

    def __init__(self, sensors: SimSensors) -> None:
        self.sensors = sensors
        cfg = sensors.lidar_config
        az = np.linspace(-math.pi, math.pi, cfg.azimuth_steps, endpoint=False)
        el = np.linspace(*cfg.elevation_range_rad, cfg.rings)
        a, e = np.meshgrid(az, el, indexing="ij")
        self._lidar_dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
        frac = (np.arange(cfg.azimuth_steps) + 1) / cfg.azimuth_steps
        self._lidar_dt = np.repeat(-cfg.sweep_s * (1.0 - frac), cfg.rings)
        h, w = sensors.camera.shape
        v, u = np.mgrid[0:h, 0:w]
        self._cam_dirs = sensors.camera.pixel_rays_body(u + 0.5, v + 0.5).reshape(-1, 3)
        self._wall_dist: np.ndarray | None = None

    def _primitives(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        world = self.sensors.world
        boxes = [(*o.center, o.yaw_rad, 0.5 * o.size_m[0], 0.5 * o.size_m[1], o.height_m)
                 for o in world.obstacles if o.shape == "box"]
        cyl = [(*o.center, o.radius_m, o.height_m, 0.0) for o in world.obstacles if o.shape == "cylinder"]
        for tr in world.pedestrians:
            p = tr.position(t_s)
            if p is not None:
                cyl.append((p[0], p[1], tr.radius_m, tr.height_m, 1.0))
        return _ensure_2d(np.array(boxes, dtype=np.float64), 6), _ensure_2d(np.array(cyl, dtype=np.float64), 5)

    def cast(self, origins: np.ndarray, dirs: np.ndarray, max_range_m: float, t_s: float):
        """(t, kind, primitive index, horizontal normal) of every ray, each cast on its own."""
        boxes, cyl = self._primitives(t_s)
        r = self.sensors.raster
        n = len(dirs)
        out_t = np.empty(n)
        out_kind = np.empty(n, dtype=np.int8)
        out_id = np.empty(n, dtype=np.int32)
        out_n = np.empty((n, 2))
        if self._wall_dist is None:
            free = (r.labels != Label.WALL).astype(np.uint8)
            self._wall_dist = cv2.distanceTransform(free, cv2.DIST_L2, 5).astype(np.float64) * r.res_m
        reference_cast_rays(np.ascontiguousarray(origins), np.ascontiguousarray(dirs), max_range_m, r.labels,
                            self._wall_dist, r.origin_xy_m[0], r.origin_xy_m[1], r.res_m,
                            self.sensors.scene.wall_height_m, boxes, cyl, out_t, out_kind, out_id, out_n)
        return out_t, out_kind, out_id, out_n

    def lidar(self, pose: np.ndarray, t_s: float, twist: np.ndarray = (0.0, 0.0, 0.0)) -> LidarScan:
        """The old ``SimSensors.lidar``."""
        cfg = self.sensors.lidar_config
        pose = np.asarray(pose, dtype=np.float64)
        twist = np.asarray(twist, dtype=np.float64)
        dt = self._lidar_dt
        ray_pose = integrate_twist(np.broadcast_to(pose, (len(dt), 3)), np.broadcast_to(twist, (len(dt), 3)), dt)
        mount = np.broadcast_to(np.asarray(cfg.mount_xyz_m), (len(dt), 3))
        origins = _body_to_world3(ray_pose, mount)
        d = self._lidar_dirs
        c, s = np.cos(ray_pose[:, 2]), np.sin(ray_pose[:, 2])
        dirs = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
        t, kind, _, _ = self.cast(origins, dirs, cfg.max_range_m, t_s)
        rng = np.random.default_rng([self.sensors.seed, 1, int(round(t_s * 1e6))])
        hit = kind != HIT_NONE
        beyond = (t - cfg.reliable_range_m) / (cfg.max_range_m - cfg.reliable_range_m)
        keep_p = np.where(t <= cfg.reliable_range_m, 1.0, 1.0 - beyond * (1.0 - cfg.far_keep_probability))
        keep = hit & (rng.random(len(t)) < keep_p)
        rng_m = t[keep] + rng.normal(0.0, 1.0, keep.sum()) * (cfg.noise_m + cfg.noise_per_m * t[keep])
        pts = origins[keep] + rng_m[:, None] * dirs[keep]
        if cfg.motion_distortion:
            pts = _redistort(pts, ray_pose[keep], pose)
        sensor = _body_to_world3(pose, np.asarray(cfg.mount_xyz_m, dtype=np.float64))
        return LidarScan(points_odom_m=pts.astype(np.float32), point_dt_s=dt[keep].astype(np.float32), stamp_s=t_s,
                         sensor_origin_m=(float(sensor[0]), float(sensor[1]), float(sensor[2])))

    def camera_frame(self, pose: np.ndarray, t_s: float) -> CameraFrame:
        """The old ``SimSensors.camera_frame``."""
        pose = np.asarray(pose, dtype=np.float64)
        cam = self.sensors.camera
        dirs = _rays_world(pose, self._cam_dirs)
        origin = _body_to_world3(pose, np.asarray(cam.extrinsics.position_m, dtype=np.float64))
        origins = np.broadcast_to(origin, dirs.shape)
        t, kind, idx, normal = self.cast(origins, dirs, self.sensors.scene.camera_max_range_m, t_s)
        hit = origins + t[:, None] * dirs
        rgb = np.broadcast_to(_SKY_COLOUR, dirs.shape).copy()
        rgb *= (0.85 + 0.15 * (1.0 - np.clip(dirs[:, 2] * 3.0, 0.0, 1.0)))[:, None]
        g = kind == HIT_GROUND
        labels = self.sensors.raster.label_at(hit[g, :2])
        walk = labels == Label.WALKABLE
        tex = _texture(hit[g, 0], hit[g, 1], 0.08)
        base = np.where(walk[:, None], _GROUND_COLOURS[int(Label.WALKABLE)], _GROUND_COLOURS[int(Label.OFFROAD)])
        amp = np.where(walk, 10.0, 22.0)
        rgb[g] = base + (amp * tex)[:, None]
        light = np.array([-0.6, 0.8])
        shade = 0.6 + 0.4 * np.abs(normal @ light)
        w = kind == HIT_WALL
        stripes = ((np.floor(hit[w, 2] / 0.15)).astype(np.int64) % 2) * 10.0
        rgb[w] = _WALL_COLOUR * shade[w, None] + stripes[:, None]
        b = kind == HIT_BOX
        rgb[b] = _BOX_COLOUR * shade[b, None]
        cy = kind == HIT_CYLINDER
        rgb[cy] = _CYLINDER_COLOUR * shade[cy, None]
        p = kind == HIT_PEDESTRIAN
        z = hit[p, 2]
        shirt = _SHIRT_COLOURS[idx[p] % len(_SHIRT_COLOURS)]
        person = np.where((z < 0.85)[:, None], np.array([45.0, 45.0, 70.0]), shirt)
        person = np.where((z > 1.5)[:, None], np.array([215.0, 175.0, 140.0]), person)
        rgb[p] = person * shade[p, None]
        h, w_px = cam.shape
        rng = np.random.default_rng([self.sensors.seed, 2, int(round(t_s * 1e6))])
        image = rgb.reshape(h, w_px, 3) + rng.normal(0.0, self.sensors.scene.image_noise_std, (h, w_px, 3))
        return CameraFrame(image=np.clip(image, 0, 255).astype(np.uint8), camera=cam, stamp_s=t_s)
