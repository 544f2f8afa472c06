"""Where a pedestrian is at time t: the one implementation, used by the world model
(``PedestrianTrack.position``), the simulator (every step, with per-episode timing shifts and
sideways give-way offsets) and everything that draws or measures pedestrians after it."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, nogil=True)
def track_positions(t_s, times, xy, lengths, radii, lateral, out, heading):
    """Interpolate padded piecewise-linear tracks at per-env times into (N, P, 3) x, y, r.

    ``t_s`` (N,) times; ``times`` (N, P, K) and ``xy`` (N, P, K, 2) the tracks' samples, of which the
    first ``lengths`` (N, P) are used; ``radii`` (N, P). Each position is shifted by ``lateral``
    (N, P) metres to the left of the walking direction, and the unit walking direction goes to
    ``heading`` (N, P, 2). A pedestrian outside its track's time span gets radius 0 (absent).
    """
    n, p = lengths.shape
    for e in range(n):
        t = t_s[e]
        for k in range(p):
            m = lengths[e, k]
            out[e, k, 2] = 0.0
            if m < 2 or t < times[e, k, 0] or t > times[e, k, m - 1]:
                continue
            j = 1
            while j < m - 1 and times[e, k, j] < t:
                j += 1
            t0, t1 = times[e, k, j - 1], times[e, k, j]
            a = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
            dx = xy[e, k, j, 0] - xy[e, k, j - 1, 0]
            dy = xy[e, k, j, 1] - xy[e, k, j - 1, 1]
            norm = math.hypot(dx, dy)
            ux, uy = (dx / norm, dy / norm) if norm > 1e-9 else (1.0, 0.0)
            heading[e, k, 0] = ux
            heading[e, k, 1] = uy
            out[e, k, 0] = xy[e, k, j - 1, 0] + a * dx - lateral[e, k] * uy
            out[e, k, 1] = xy[e, k, j - 1, 1] + a * dy + lateral[e, k] * ux
            out[e, k, 2] = radii[e, k]
