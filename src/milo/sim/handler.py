"""The handler who follows: a person on the 2-DoF handle, walking beside the robot where they can.

The paper's simulator fixes the handler rigidly at the handle's sampled offset, so a gap narrower
than robot and handler side by side is a contact no controller avoids (22 of the 24 validation
worlds that defeat every controller, ``policies/README.md``). A real handler holds the handle on a
2-DoF joint and falls in behind the dog in a narrow place. Each step, in world coordinates:

1. the *place* the handler heads for: the preferred body-frame offset (the episode's handle
   azimuth, elevation and length); where walls or obstacles take it, the first free place on the
   arc from it toward straight behind the robot (``settle``), so in a corridor they fall in behind;
2. a person's walk toward it: velocity = the place's own velocity + the distance to it over
   ``catch_s``, within ``max_speed_mps`` and ``max_accel_mps2``; a step that would enter a wall or
   obstacle slides along it or stops;
3. the handle's pull: the handler's ground point stays within the handle's horizontal reach of the
   joint (``length * cos(min_elevation_rad)``) and outside the robot's footprint. The pull wins
   over step 2, so a robot that drags its handler into a wall still makes a handler contact.

The handler neither sees the kerb (off-road ground is no obstacle to a blind person) nor dodges
pedestrians. The handle angles the encoders read follow from where the handler is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from milo.spec import Label

_WALL = np.uint8(Label.WALL)


@dataclass(frozen=True, kw_only=True)
class HandlerFollowConfig:
    """How the simulated handler walks (``SimConfig.handler_model == "follow"``)."""

    max_speed_mps: float = 2.0
    """Fastest walk (a brisk adult walk is 1.5-2 m/s); the handle pulls a handler who falls behind."""
    max_accel_mps2: float = 2.0
    """Largest change of the walking velocity per second (gait starts and stops, ~1-2 m/s^2)."""
    catch_s: float = 0.5
    """Time over which the handler closes the distance to the place they head for."""
    min_elevation_rad: float = 0.2
    """Flattest handle: the ground point is at most ``length * cos`` of this from the joint."""
    clearance_m: float = 0.05
    """Gap the handler keeps from walls and obstacles when choosing a place (beyond their radius)."""
    arc_steps: int = 8
    """Places tried on the arc from the preferred azimuth to straight behind."""

    def __post_init__(self) -> None:
        for name, lo, hi in (("max_speed_mps", 0.1, 5.0), ("max_accel_mps2", 0.1, 20.0), ("catch_s", 0.01, 10.0),
                             ("min_elevation_rad", 0.0, 1.2), ("clearance_m", 0.0, 0.5)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
                raise ValueError(f"HandlerFollowConfig.{name}: expected a number within [{lo:g}, {hi:g}], "
                                 f"got {value!r}")
        if isinstance(self.arc_steps, bool) or not isinstance(self.arc_steps, int) or not 1 <= self.arc_steps <= 64:
            raise ValueError(f"HandlerFollowConfig.arc_steps: expected a whole number within [1, 64], "
                             f"got {self.arc_steps!r}")


@njit(cache=True, inline="always")
def _free(grid, ox, oy, res, obstacles, n_obstacles, x, y, r):
    """Whether a circle (x, y, r) touches no wall cell of ``grid`` and no obstacle row."""
    gh, gw = grid.shape
    i0 = max(int(math.floor((y - r - oy) / res)), 0)
    i1 = min(int(math.floor((y + r - oy) / res)), gh - 1)
    j0 = max(int(math.floor((x - r - ox) / res)), 0)
    j1 = min(int(math.floor((x + r - ox) / res)), gw - 1)
    r2 = r * r
    for i in range(i0, i1 + 1):
        # nearest point of the cell to the centre, per axis
        cy = min(max(y, oy + i * res), oy + (i + 1) * res) - y
        for j in range(j0, j1 + 1):
            if grid[i, j] == _WALL:
                cx = min(max(x, ox + j * res), ox + (j + 1) * res) - x
                if cx * cx + cy * cy < r2:
                    return False
    for k in range(n_obstacles):
        o = obstacles[k]
        dx, dy = x - o[1], y - o[2]
        if o[0] == 0.0:
            c, s = math.cos(o[3]), math.sin(o[3])
            u = abs(c * dx + s * dy) - o[4]
            v = abs(-s * dx + c * dy) - o[5]
            d = math.hypot(max(u, 0.0), max(v, 0.0))
        else:
            d = math.hypot(dx, dy) - o[4]
        if d < r:
            return False
    return True


@njit(cache=True, inline="always")
def _clear_of_robot(bx, by, mx, my, r, half_length, half_width, max_reach):
    """Body-frame point pushed radially out from the joint (mx, my) until a circle of radius ``r``
    there clears the robot's footprint, no farther than ``max_reach`` from the joint."""
    dx, dy = bx - mx, by - my
    reach = math.hypot(dx, dy)
    if reach < 1e-9:
        dx, dy, reach = -1.0, 0.0, 1.0
    ux, uy = dx / reach, dy / reach
    for _ in range(64):
        gap = math.hypot(max(abs(bx) - half_length, 0.0), max(abs(by) - half_width, 0.0))
        if gap >= r or reach >= max_reach:
            break
        reach = min(reach + 0.02, max_reach)
        bx, by = mx + ux * reach, my + uy * reach
    return bx, by


@njit(cache=True, inline="always")
def _settle_one(pose, pref, grid, ox, oy, res, obstacles, n_obstacles, mx, my, r, half_length, half_width,
                max_reach, clearance, arc_steps):
    """World (x, y) of the first free place on the arc from the preferred offset ``pref`` (body
    frame) toward straight behind; the preferred place itself when none is free."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = pref[0] - mx, pref[1] - my
    reach = min(math.hypot(dx, dy), max_reach)
    az = math.atan2(dy, dx)
    sign = 1.0 if az >= 0.0 else -1.0
    sweep = sign * math.pi - az
    first_x, first_y = 0.0, 0.0
    for k in range(arc_steps + 1):
        a = az + sweep * k / arc_steps
        bx, by = _clear_of_robot(mx + reach * math.cos(a), my + reach * math.sin(a), mx, my, r, half_length,
                                 half_width, max_reach)
        wx = pose[0] + c * bx - s * by
        wy = pose[1] + s * bx + c * by
        if k == 0:
            first_x, first_y = wx, wy
        if _free(grid, ox, oy, res, obstacles, n_obstacles, wx, wy, r + clearance):
            return wx, wy
    return first_x, first_y


@njit(cache=True, parallel=True)
def settle_handlers(out, poses, pref, grids, grid_origins, grid_res, env_grid, obstacles, n_obstacles, mount_x,
                    mount_y, radius, half_length, half_width, max_reach, clearance, arc_steps):
    """(M, 2) places the handlers head for at robot ``poses`` (M, 3) with preferred body offsets
    ``pref`` (M, 2) and horizontal reaches ``max_reach`` (M,), written into ``out``."""
    for e in prange(poses.shape[0]):
        g = env_grid[e]
        out[e, 0], out[e, 1] = _settle_one(
            poses[e], pref[e], grids[g], grid_origins[g, 0], grid_origins[g, 1], grid_res, obstacles[e],
            n_obstacles[e], mount_x, mount_y, radius, half_length, half_width, max_reach[e], clearance, arc_steps)


@njit(cache=True, parallel=True)
def follow_handlers(xy, vel, goal, poses, pref, grids, grid_origins, grid_res, env_grid, obstacles, n_obstacles,
                    mount_x, mount_y, radius, half_length, half_width, max_reach, clearance, arc_steps, dt,
                    max_speed, max_accel, catch_s):
    """One step of every handler (module docstring), in place: positions ``xy`` (N, 2), velocities
    ``vel`` (N, 2) and last places ``goal`` (N, 2), for the robots' new ``poses`` (N, 3)."""
    for e in prange(poses.shape[0]):
        g = env_grid[e]
        grid = grids[g]
        ox, oy = grid_origins[g, 0], grid_origins[g, 1]
        obs = obstacles[e]
        n_obs = n_obstacles[e]
        gx, gy = _settle_one(poses[e], pref[e], grid, ox, oy, grid_res, obs, n_obs, mount_x, mount_y, radius,
                             half_length, half_width, max_reach[e], clearance, arc_steps)
        x0, y0 = xy[e, 0], xy[e, 1]
        # walk: the place's own velocity plus closing the distance to where it was (both at the
        # step's start, so a steady walk tracks it exactly), within a person's limits
        wx = (gx - goal[e, 0]) / dt + (goal[e, 0] - x0) / catch_s
        wy = (gy - goal[e, 1]) / dt + (goal[e, 1] - y0) / catch_s
        goal[e, 0], goal[e, 1] = gx, gy
        speed = math.hypot(wx, wy)
        if speed > max_speed:
            wx, wy = wx * max_speed / speed, wy * max_speed / speed
        ax, ay = wx - vel[e, 0], wy - vel[e, 1]
        acc = math.hypot(ax, ay)
        if acc > max_accel * dt:
            ax, ay = ax * max_accel * dt / acc, ay * max_accel * dt / acc
        vx, vy = vel[e, 0] + ax, vel[e, 1] + ay
        nx, ny = x0 + vx * dt, y0 + vy * dt
        # a handler already touching something (pulled there) may always step out of it
        if _free(grid, ox, oy, grid_res, obs, n_obs, x0, y0, radius) and \
                not _free(grid, ox, oy, grid_res, obs, n_obs, nx, ny, radius):
            if _free(grid, ox, oy, grid_res, obs, n_obs, nx, y0, radius):
                ny = y0
            elif _free(grid, ox, oy, grid_res, obs, n_obs, x0, ny, radius):
                nx = x0
            else:
                nx, ny = x0, y0
        # the handle's pull: within reach of the joint, outside the robot's footprint
        c, s = math.cos(poses[e, 2]), math.sin(poses[e, 2])
        rx, ry = nx - poses[e, 0], ny - poses[e, 1]
        bx, by = c * rx + s * ry, -s * rx + c * ry
        dx, dy = bx - mount_x, by - mount_y
        reach = math.hypot(dx, dy)
        if reach > max_reach[e]:
            bx, by = mount_x + dx * max_reach[e] / reach, mount_y + dy * max_reach[e] / reach
        bx, by = _clear_of_robot(bx, by, mount_x, mount_y, radius, half_length, half_width, max_reach[e])
        nx = poses[e, 0] + c * bx - s * by
        ny = poses[e, 1] + s * bx + c * by
        vel[e, 0], vel[e, 1] = (nx - x0) / dt, (ny - y0) / dt
        xy[e, 0], xy[e, 1] = nx, ny
