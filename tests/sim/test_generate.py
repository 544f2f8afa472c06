"""Invariants of the procedurally generated worlds."""

from __future__ import annotations

import numpy as np
import pytest

from milo.sim import WorldGenConfig, generate_world, make_vec_env
from milo.spec import Label
from milo.world.raster import rasterize

SEEDS = range(60)


@pytest.fixture(scope="module")
def worlds():
    return [generate_world(np.random.default_rng(s)) for s in SEEDS]


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * ab - p, axis=1).min())


def test_roads_widths_walls_and_layouts(worlds):
    cfg = WorldGenConfig()
    counts = {len(w.paths) for w in worlds}
    assert counts == {1, 2}  # single roads and tee/cross intersections both occur
    kinds = {p.kind for w in worlds for p in w.paths}
    assert kinds == {"bezier", "polyline"}
    walls = {p.walls for w in worlds for p in w.paths}
    assert walls == {"none", "left", "right", "both"}
    for w in worlds:
        for p in w.paths:
            assert cfg.width_range_m[0] <= p.width_m <= cfg.width_range_m[1]


def test_spawn_on_the_road_near_the_edge_facing_along_it(worlds):
    cfg = WorldGenConfig()
    for w in worlds:
        raster = rasterize(w)
        x, y, yaw = w.start
        assert raster.label_at(np.array([x, y])) == Label.WALKABLE
        assert 0 <= x <= cfg.size_m and 0 <= y <= cfg.size_m
        line = w.paths[0].centerline()
        k = int(np.argmin(np.linalg.norm(line - [x, y], axis=1)))
        t = line[min(k + 1, len(line) - 1)] - line[max(k - 1, 0)]
        diff = abs((np.arctan2(t[1], t[0]) - yaw + np.pi) % (2 * np.pi) - np.pi)
        assert min(diff, np.pi - diff) <= cfg.spawn_yaw_jitter_rad + 0.05
        edge = min(x, y, cfg.size_m - x, cfg.size_m - y)
        centre = np.linalg.norm(np.array([x, y]) - cfg.size_m / 2)
        assert edge < cfg.size_m / 4 or centre > cfg.size_m / 4  # near the edge, not in the middle


def test_obstacles_between_centre_line_and_edge_and_clear_of_the_start(worlds):
    cfg = WorldGenConfig()
    n = 0
    for w in worlds:
        for o in w.obstacles:
            n += 1
            c = np.array(o.center)
            assert min(_dist_to_polyline(c, p.centerline()) - p.width_m / 2 for p in w.paths) <= 0.05
            assert np.linalg.norm(c - np.array(w.start[:2])) >= cfg.obstacle_clear_start_m
    assert n > 50
    shapes = {o.shape for w in worlds for o in w.obstacles}
    assert shapes == {"box", "cylinder"}


def test_pedestrians_walk_the_roads_in_both_directions(worlds):
    directions = set()
    for w in worlds:
        heading = np.array([np.cos(w.start[2]), np.sin(w.start[2])])
        for tr in w.pedestrians:
            for p in tr.xy[:: max(1, len(tr.xy) // 5)]:
                assert min(_dist_to_polyline(p, q.centerline()) - q.width_m / 2 for q in w.paths) <= 0.01
            v = tr.xy[-1] - tr.xy[0]
            if _dist_to_polyline(tr.xy[0], w.paths[0].centerline()) < w.paths[0].width_m and np.linalg.norm(v):
                directions.add("overtaking" if v @ heading > 0 else "oncoming")
            speeds = np.linalg.norm(np.diff(tr.xy, axis=0), axis=1) / np.diff(tr.times_s)
            assert np.allclose(speeds, speeds[0], rtol=1e-6)  # fixed speed
    assert directions == {"oncoming", "overtaking"}


def test_handler_sides_lengths_and_clearance():
    env = make_vec_env(32, seed=3)
    env.reset()
    sides = np.sign(env.handler_body[:, 1])
    assert set(sides) == {-1.0, 1.0}
    assert (env.handler_body[:, 0] < 0).all()  # behind the mount
    g = env.cfg.geometry
    gap = np.hypot(np.maximum(np.abs(env.handler_body[:, 0]) - g.half_length_m, 0),
                   np.maximum(np.abs(env.handler_body[:, 1]) - g.half_width_m, 0))
    assert (gap >= g.handler_radius_m + env.cfg.handler_clearance_m - 1e-9).all()
    reach = np.linalg.norm(env.handler_body - np.array(g.handle_mount_xy_m), axis=1)
    assert (reach <= g.handle_length_range_m[1] + 1e-9).all()


def test_goal_lies_ahead_on_the_start_road(worlds):
    for w in worlds:
        g = np.array(w.goal.center)
        assert _dist_to_polyline(g, w.paths[0].centerline()) < 1e-6
        assert np.linalg.norm(g - np.array(w.start[:2])) > 5.0
