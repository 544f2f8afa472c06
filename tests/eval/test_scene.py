"""Ground-truth clearances and synthetic LiDAR points on hand-built maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.eval.scene import SceneGeometry, obstacle_distance
from milo.nav.safety import SafetyFilter
from milo.spec import Label

RES = 0.04


def corridor(wall_y_m: float = 1.0) -> np.ndarray:
    """A 10 x 4 m walkable map (origin (-5, -2)) with a wall row whose cells start at y = wall_y_m."""
    grid = np.full((100, 250), Label.WALKABLE, dtype=np.uint8)
    grid[int(round((wall_y_m + 2.0) / RES)):, :] = Label.WALL
    return grid


def test_clearances_to_wall_box_cylinder_and_pedestrian() -> None:
    obstacles = np.array([[0.0, 2.0, 0.0, 0.0, 0.25, 0.25],    # box 0.5 x 0.5 at x = 2
                          [1.0, -2.0, -1.0, 0.0, 0.3, 0.3]])    # cylinder r 0.3
    scene = SceneGeometry(corridor(1.0), (-5.0, -2.0), RES, obstacles)
    peds = np.array([[0.0, -1.0, 0.25], [9.0, 9.0, 0.0]])      # second one absent
    c = scene.clearances(np.zeros(3), np.array([-0.8, -0.4]), peds)
    assert c[0, 0] == pytest.approx(1.0 - 0.155, abs=0.03)        # robot side to the wall
    assert c[0, 1] == pytest.approx(2.0 - 0.25 - 0.35, abs=0.01)  # robot front to the box face
    assert c[0, 2] == pytest.approx(1.0 - 0.155 - 0.25, abs=1e-6)  # robot side to the pedestrian
    assert c[1, 0] == pytest.approx(1.4 - 0.25, abs=0.03)         # handler to the wall
    assert c[1, 2] == pytest.approx(math.hypot(0.8, 0.6) - 0.5, abs=1e-6)
    handler_to_cylinder = math.hypot(-2.0 + 0.8, -1.0 + 0.4) - 0.3 - 0.25
    assert c[1, 1] == pytest.approx(handler_to_cylinder, abs=1e-6)


def test_overlap_is_zero_and_no_walls_is_none() -> None:
    grid = np.full((100, 250), Label.WALKABLE, dtype=np.uint8)
    scene = SceneGeometry(grid, (-5.0, -2.0), RES, np.array([[1.0, 0.0, 0.0, 0.0, 0.1, 0.1]]))
    c = scene.clearances(np.zeros(3), np.array([-0.8, -0.4]), np.zeros((0, 3)))
    assert c[0, 1] == 0.0  # cylinder inside the footprint
    assert math.isinf(c[0, 0]) and math.isinf(c[0, 2])


def test_obstacle_distance_rotated_box() -> None:
    box = np.array([[0.0, 0.0, 0.0, math.pi / 4, 0.5, 0.1]])
    d = obstacle_distance(np.array([[0.0, 1.0], [0.0, 0.0]]), box)
    r = math.sqrt(0.5)  # the point in the box frame is (r, r)
    assert d[0, 0] == pytest.approx(math.hypot(r - 0.5, r - 0.1))
    assert d[1, 0] == 0.0


def test_lidar_points_are_in_the_body_frame_and_a_wall_ahead_stops_the_filter() -> None:
    # a wall across the corridor 0.5 m ahead of a robot facing +y: footprint front at 0.35 m
    grid = np.full((100, 250), Label.WALKABLE, dtype=np.uint8)
    grid[int(round((0.5 + 2.0) / RES)):, :] = Label.WALL
    scene = SceneGeometry(grid, (-5.0, -2.0), RES, np.zeros((0, 6)))
    pts = scene.lidar_points(np.array([0.0, 0.0, math.pi / 2]), np.zeros((0, 3)))
    ahead = pts[np.abs(pts[:, 1]) < 0.2]
    assert ahead[:, 0].min() == pytest.approx(0.5, abs=0.05)
    assert np.hypot(pts[:, 0], pts[:, 1]).max() <= scene.lidar.range_m
    safe = SafetyFilter().filter(np.array([0.9, 0.0, 0.0]), pts)
    assert safe[0] == 0.0  # 0.15 m from the front face: inside the critical distance


def test_walkable_counts_gaps_and_off_map_is_off() -> None:
    grid = np.full((10, 10), Label.WALKABLE, dtype=np.uint8)
    grid[0, 0] = 7  # a segmentation gap is still walkable ground
    grid[5, 5] = Label.OFFROAD
    scene = SceneGeometry(grid, (0.0, 0.0), RES, np.zeros((0, 6)))
    xy = np.array([[0.01, 0.01], [5.5 * RES, 5.5 * RES], [-1.0, 0.0]])
    np.testing.assert_array_equal(scene.on_walkable(xy), [True, False, False])
