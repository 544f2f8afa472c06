"""Costmap baseline: candidate choice on hand-built walkable masks, tie-breaking, blind zone, tracking."""

from __future__ import annotations

import numpy as np
import pytest

from milo.nav.costmap import CANDIDATES, CostmapConfig, CostmapPlanner, CostmapTracker
from milo.spec import pixel_to_body

CFG = CostmapConfig()


def mask(fn) -> np.ndarray:
    """Walkable BEV mask (planner frame) from a predicate on body-frame (x, y)."""
    rows, cols = np.mgrid[0: CFG.size_px, 0: CFG.size_px]
    x, y = pixel_to_body(rows, cols, CFG.viewport_m, CFG.size_px)
    return fn(x, y)


@pytest.fixture(scope="module")
def planner() -> CostmapPlanner:
    return CostmapPlanner(CFG)


def test_straight_road_goes_straight(planner: CostmapPlanner) -> None:
    road = mask(lambda x, y: np.abs(y) < 0.9)
    decision = planner.plan(road, 0.9)
    assert decision.choice == "straight"
    assert decision.costs[CANDIDATES.index("straight")] == 0.0
    assert decision.command[0] == pytest.approx(0.9) and decision.command[2] == pytest.approx(0.0)


def test_road_bending_right_picks_a_right_candidate(planner: CostmapPlanner) -> None:
    # a 1.8 m road that turns right 1 m ahead: centre line y = -(x - 1)^2 / 2 beyond x = 1
    road = mask(lambda x, y: np.abs(y + np.where(x > 1.0, (x - 1.0) ** 2, 0.0)) < 0.9)
    decision = planner.plan(road, 0.9)
    assert decision.choice in ("right", "extreme_right")
    assert decision.costs[CANDIDATES.index("straight")] > 0
    assert decision.command[2] < 0  # yaw to the right


def test_road_bending_left_picks_a_left_candidate(planner: CostmapPlanner) -> None:
    road = mask(lambda x, y: np.abs(y - np.where(x > 1.0, (x - 1.0) ** 2, 0.0)) < 0.9)
    assert planner.plan(road, 0.9).choice in ("left", "extreme_left")


@pytest.mark.parametrize(("costs", "expected"), [
    ((0.0, 0.0, 0.0, 0.0, 0.0), "straight"),
    ((0.0, 0.0, 0.5, 0.0, 0.0), "extreme_right"),
    ((0.0, 0.0, 0.5, 0.0, 0.3), "right"),
    ((0.2, 0.0, 0.5, 0.2, 0.2), "left"),
    ((0.0, 0.5, 0.5, 0.5, 0.5), "extreme_left"),
    ((0.0, 0.0, 0.01, 0.0, 0.0), "straight"),  # within one cost level: still a tie
])
def test_ties_go_to_straight_then_the_rightmost(planner: CostmapPlanner, costs: tuple, expected: str) -> None:
    assert CANDIDATES[planner.choose(np.array(costs))] == expected


def test_blind_zone_and_sides_are_not_seen(planner: CostmapPlanner) -> None:
    open_ground = mask(lambda x, y: np.ones_like(x, dtype=bool))
    base = planner.costs(open_ground & planner.visible)

    def with_hole(cx: float, cy: float) -> np.ndarray:
        return mask(lambda x, y: np.hypot(x - cx, y - cy) > 0.25) & planner.visible

    # 0.5 m ahead of the robot centre is 0.2 m from the camera: under the image, not seen
    np.testing.assert_array_equal(planner.costs(with_hole(0.5, 0.0)), base)
    # beside and behind the robot: outside the field of view
    np.testing.assert_array_equal(planner.costs(with_hole(0.0, 1.0)), base)
    np.testing.assert_array_equal(planner.costs(with_hole(-1.0, 0.0)), base)
    # the same hole 1.5 m ahead blocks the straight candidate
    ahead = planner.costs(with_hole(1.5, 0.0))
    assert ahead[CANDIDATES.index("straight")] > 0
    assert planner.visible[0: CFG.size_px // 2].any() and not planner.visible[CFG.size_px // 2 + 5:].any()


def test_tracker_holds_its_goal_when_the_obstacle_enters_the_blind_zone() -> None:
    tracker = CostmapTracker(CFG)
    blocked = mask(lambda x, y: np.hypot(x - 1.6, y) > 0.4)
    first = tracker.step(blocked & tracker.planner.visible, np.zeros(3), 0.9)
    assert tracker.last is not None and tracker.last.choice != "straight"
    # a little later the obstacle is under the camera: the mask shows free ground, the goal still steers
    free = mask(lambda x, y: np.ones_like(x, dtype=bool)) & tracker.planner.visible
    later = tracker.step(free, np.array([0.3, 0.0, 0.0]), 0.9)
    assert np.sign(later[2]) == np.sign(first[2]) != 0


def test_tracking_slows_for_tight_arcs(planner: CostmapPlanner) -> None:
    v, vy, yaw = planner.track(np.array([0.5, 0.8]), 0.9)
    assert vy == 0.0 and yaw == pytest.approx(CFG.max_yaw_radps)
    assert CFG.min_speed_frac * 0.9 <= v < 0.9


def test_wrong_mask_shape_is_an_error(planner: CostmapPlanner) -> None:
    with pytest.raises(ValueError, match="walkable mask"):
        planner.costs(np.ones((10, 10), bool))


def test_facing_a_wall_turns_in_place_to_the_right() -> None:
    tracker = CostmapTracker(CFG)
    wall = mask(lambda x, y: x < 0.6) & tracker.planner.visible  # nothing walkable beyond the blind zone
    command = tracker.step(wall, np.zeros(3), 0.9)
    assert tracker.last is not None and tracker.last.choice == "turn_in_place"
    np.testing.assert_allclose(command, [0.0, 0.0, CFG.recover_yaw_radps])
    assert tracker.goal_world_m is None  # plans afresh on the next frame
