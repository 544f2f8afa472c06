"""Safety filter time: ``SafetyFilter.filter_verbose`` on synthetic LiDAR sweeps in the body frame
(walls, boxes, pedestrians and ground returns within 10 m, 24,000 points each, in scan order) with
random policy commands, against the plain NumPy filter in ``bench/reference_safety.py`` measured in
the same run on the same inputs.

    milo bench safety [--clouds 40] [--commands 10] [--points 24000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
from _common import emit, provenance, summary
from reference_safety import SafetyFilter as ReferenceFilter

from milo.geometry import GO2
from milo.nav.safety import SafetyDecision, SafetyFilter, footprint_distance

SENSOR_XYZ_M = (0.28, 0.0, 0.30)
"""LiDAR optical centre in the body frame (the Go2's, as in ``milo.robot.sim_sensors``)."""
AZIMUTH_STEPS = 720
"""Rays per ring over 360 degrees."""
RING_ELEVATIONS_RAD = np.radians(np.linspace(-35.0, 35.0, 64))
"""Elevation of each ring."""
MAX_RANGE_M = 10.0
"""No return beyond this range."""
RELIABLE_RANGE_M = 3.0
"""Every return up to here is kept; beyond, the keep probability falls linearly to 0.25 at 10 m."""


def _circle_hits(dirs: np.ndarray, centres: np.ndarray, radii: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(A, K) horizontal distance along each unit direction (A, 2) from ``origin`` to each circle, inf if missed."""
    rel = centres - origin
    along = dirs @ rel.T
    across_sq = (rel**2).sum(axis=1) - along**2
    half = np.sqrt(np.maximum(radii**2 - across_sq, 0.0))
    s = along - half
    return np.where((across_sq <= radii**2) & (s > 0), s, np.inf)


def _line_hits(dirs: np.ndarray, points: np.ndarray, normals: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(A, L) horizontal distance along each direction to each infinite wall line, inf if behind or parallel."""
    num = ((points - origin) * normals).sum(axis=1)
    den = dirs @ normals.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = num / den
    return np.where(np.isfinite(s) & (s > 0), s, np.inf)


def sweep(rng: np.random.Generator, n_points: int) -> np.ndarray:
    """(n_points, 3) body-frame returns of one sweep in a random street or corridor scene, in scan order
    (azimuth by azimuth, rings bottom-up): two walls 0.05-2.5 m beside the footprint at a slight angle,
    sometimes one across ahead, boxes and pedestrians as upright cylinders clear of the footprint, the
    ground between."""
    origin = np.array(SENSOR_XYZ_M[:2])
    h = SENSOR_XYZ_M[2]
    skew = rng.uniform(-0.2, 0.2)
    along, normal = np.array([math.cos(skew), math.sin(skew)]), np.array([-math.sin(skew), math.cos(skew)])
    # Gaps from the footprint: add the rectangle's extent along the wall's normal.
    gaps = rng.uniform(0.05, 2.5, 2) + GO2.half_length_m * abs(normal[0]) + GO2.half_width_m * abs(normal[1])
    wall_pts = [gaps[0] * normal, -gaps[1] * normal]
    wall_normals = [normal, normal]
    if rng.random() < 0.5:
        wall_pts.append(rng.uniform(1.0, 9.0) * along)
        wall_normals.append(along)
    k = rng.integers(2, 12)
    centres = np.column_stack([rng.uniform(-9, 9, k), rng.uniform(-3, 3, k)])
    radii = rng.uniform(0.15, 0.5, k)
    apart = footprint_distance(centres, GO2.half_length_m, GO2.half_width_m)[0] >= radii + 0.05
    centres, radii, k = centres[apart], radii[apart], int(apart.sum())
    heights = np.where(rng.random(k) < 0.4, 1.7, rng.uniform(0.3, 1.2, k))

    az = np.linspace(-math.pi, math.pi, AZIMUTH_STEPS, endpoint=False)
    dirs = np.column_stack([np.cos(az), np.sin(az)])
    s_obj = np.concatenate([_line_hits(dirs, np.array(wall_pts), np.array(wall_normals), origin),
                            _circle_hits(dirs, centres, radii, origin)], axis=1)
    height = np.concatenate([np.full(len(wall_pts), 2.0), heights])
    tan_e = np.tan(RING_ELEVATIONS_RAD)
    z_obj = h + s_obj[:, None, :] * tan_e[None, :, None]
    s_obj = np.where((z_obj >= 0) & (z_obj <= height), s_obj[:, None, :], np.inf).min(axis=2)
    with np.errstate(divide="ignore"):
        s_ground = np.where(tan_e < 0, -h / tan_e, np.inf)
    s = np.minimum(s_obj, s_ground[None, :])
    t = s / np.cos(RING_ELEVATIONS_RAD)[None, :]
    keep_p = np.clip(1.0 - 0.75 * (t - RELIABLE_RANGE_M) / (MAX_RANGE_M - RELIABLE_RANGE_M), 0.25, 1.0)
    hit = (t <= MAX_RANGE_M) & (rng.random(t.shape) < keep_p)
    a_i, r_i = np.nonzero(hit)
    t = t[hit] + rng.normal(0.0, 1.0, len(a_i)) * (0.01 + 0.002 * t[hit])
    cos_e, sin_e = np.cos(RING_ELEVATIONS_RAD[r_i]), np.sin(RING_ELEVATIONS_RAD[r_i])
    pts = np.column_stack([origin[0] + t * cos_e * dirs[a_i, 0], origin[1] + t * cos_e * dirs[a_i, 1], h + t * sin_e])
    if len(pts) < n_points:
        raise ValueError(f"a sweep has {len(pts)} returns, fewer than the {n_points} points asked for")
    return pts[np.sort(rng.choice(len(pts), n_points, replace=False))]


def same(a: SafetyDecision, b: object) -> bool:
    """Whether the filter and the reference made the same decision (command, reasons, clearances)."""
    clearances = ("nearest_m", "front_clearance_m", "left_clearance_m", "right_clearance_m")
    return (np.array_equal(a.command, b.command)
            and {str(w) for w in a.interventions} == {str(w) for w in b.interventions}
            and all(getattr(a, c) == getattr(b, c) for c in clearances))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clouds", type=int, default=40, help="random scenes, one sweep each")
    ap.add_argument("--commands", type=int, default=10, help="random commands filtered per cloud")
    ap.add_argument("--points", type=int, default=24_000, help="points per sweep")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes over all clouds and commands")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if min(args.clouds, args.commands, args.repeats) < 1:
        ap.error("--clouds, --commands and --repeats must be >= 1")

    rng = np.random.default_rng(args.seed)
    clouds = [sweep(rng, args.points) for _ in range(args.clouds)]
    # The policy's command range: 0.9 + 0.5 a forward, 1.5 a lateral, 0.5 a yaw, a in [-1, 1].
    a = rng.uniform(-1.0, 1.0, (args.clouds, args.commands, 3))
    commands = np.stack([0.9 + 0.5 * a[..., 0], 1.5 * a[..., 1], 0.5 * a[..., 2]], axis=-1)
    new, ref = SafetyFilter(), ReferenceFilter()  # construction loads or compiles the kernels
    # Consecutive calls take different clouds: onboard a sweep (5 Hz) meets about two control periods (10 Hz).
    order = [(i, j) for j in range(args.commands) for i in range(args.clouds)]

    def run(safety: SafetyFilter | ReferenceFilter, times_ms: list[float]) -> list:
        decisions = []
        for i, j in order:
            t0 = time.perf_counter()
            decisions.append(safety.filter_verbose(commands[i, j], clouds[i]))
            times_ms.append(1e3 * (time.perf_counter() - t0))
        return decisions

    new_ms, ref_ms = [], []
    for _ in range(args.repeats):
        new_decisions, ref_decisions = run(new, new_ms), run(ref, ref_ms)
    agree = sum(same(d, r) for d, r in zip(new_decisions, ref_decisions, strict=True))
    new_ms, ref_ms = np.array(new_ms), np.array(ref_ms)
    emit({
        "benchmark": "safety",
        **provenance(),
        "config": {"clouds": args.clouds, "commands_per_cloud": args.commands, "points_per_cloud": args.points,
                   "repeats": args.repeats, "seed": args.seed, "azimuth_steps": AZIMUTH_STEPS,
                   "rings": len(RING_ELEVATIONS_RAD), "max_range_m": MAX_RANGE_M,
                   "load_average_1min": os.getloadavg()[0]},
        "metrics": {
            "filter_verbose_ms": summary(new_ms),
            "reference_filter_verbose_ms": summary(ref_ms),
            "speedup_vs_reference": float(np.median(ref_ms) / np.median(new_ms)),
            "same_decision_as_reference_share": agree / len(order),
            "intervened_share": sum(d.intervened for d in new_decisions) / len(order),
            "meets_1_ms": bool(np.median(new_ms) <= 1.0),
        },
    })


if __name__ == "__main__":
    main()
