"""The junction guide (``milo.nav.turns``) on BEVs of hand-built junctions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.nav.turns import JunctionGuide, JunctionGuideConfig, find_exits
from milo.sim.env import render_world
from milo.spec import Label, body_to_pixel
from milo.world.scenario import world_from_dict

ARMS = {"left": [[12, 0], [12, 10]], "right": [[12, 0], [12, -10]], "straight": [[12, 0], [22, 0]]}


def _frame(arms: tuple[str, ...], x_m: float = 11.0, width_m: float = 2.0) -> np.ndarray:
    """Labels seen at (x_m, 0) facing +x on a road along +x meeting ``arms`` at x = 12 m."""
    paths = [{"kind": "polyline", "points": [[0, 0], [12, 0]], "width_m": width_m}]
    paths += [{"kind": "polyline", "points": ARMS[a], "width_m": width_m} for a in arms]
    world = world_from_dict({"name": "junction", "paths": paths, "start": [1, 0, 0]})
    return render_world(world, np.array([x_m, 0.0, 0.0]), handler_xy=None)


def _label_at(labels: np.ndarray, x_m: float, y_m: float) -> int:
    row, col = body_to_pixel(x_m, y_m)
    return int(labels[int(row), int(col)])


def test_exits_of_a_cross_are_ahead_left_right_and_back():
    exits, _ = find_exits(_frame(("left", "right", "straight")), JunctionGuideConfig())
    bearings = [math.degrees(e.bearing_rad) for e in exits]
    assert len(bearings) == 4
    for lo, hi in ((-20, 20), (60, 120), (-120, -60)):
        assert sum(lo < b < hi for b in bearings) == 1
    assert sum(abs(b) > 150 for b in bearings) == 1


@pytest.mark.parametrize("turn, kept, hidden", [("left", (1.0, 1.5), [(1.0, -1.5), (1.9, 0.0)]),
                                                ("right", (1.0, -1.5), [(1.0, 1.5), (1.9, 0.0)]),
                                                ("none", (1.9, 0.0), [(1.0, 1.5), (1.0, -1.5)])])
def test_at_a_cross_only_the_way_to_take_stays_walkable(turn, kept, hidden):
    guide = JunctionGuide()
    step = guide.step(_frame(("left", "right", "straight")), 0.0, turn)
    assert step.junction and step.turn_taken == (turn != "none") and step.waiting is None
    assert _label_at(step.labels, *kept) == Label.WALKABLE
    for where in hidden:
        assert _label_at(step.labels, *where) == Label.OFFROAD
    assert _label_at(step.labels, -0.8, 0.0) == Label.WALKABLE  # the way back is never hidden


def test_a_request_for_a_side_the_junction_lacks_stays_pending_and_goes_straight():
    step = JunctionGuide().step(_frame(("left", "straight")), 0.0, "right")
    assert step.junction and not step.turn_taken
    assert _label_at(step.labels, 1.9, 0.0) == Label.WALKABLE
    assert _label_at(step.labels, 1.0, 1.5) == Label.OFFROAD


def test_the_end_of_a_tee_without_a_request_is_a_place_to_wait():
    """Once the far side of the tee's bar is in view (1.7 m ahead), there is no way on."""
    assert JunctionGuide().step(_frame(("left", "right"), x_m=11.3), 0.0, "none").waiting is not None
    step = JunctionGuide().step(_frame(("left", "right"), x_m=11.3), 0.0, "left")
    assert step.turn_taken and step.waiting is None


def test_a_plain_road_is_left_alone():
    labels = _frame(("straight",), x_m=4.0)
    step = JunctionGuide().step(labels, 0.0, "left")
    assert not step.junction and not step.turn_taken and step.waiting is None
    np.testing.assert_array_equal(step.labels, labels)


def test_a_taken_turn_is_followed_through_the_junction_by_its_world_direction():
    guide = JunctionGuide()
    assert guide.step(_frame(("left", "right", "straight")), 0.0, "left").turn_taken
    assert guide.taken_world_rad is not None and guide.taken_world_rad > 1.0
    # the request is gone (taken); halfway through the turn the guide still hides the other ways
    step = guide.step(_frame(("left", "right", "straight"), x_m=11.8), 0.0, "none")
    assert step.junction and _label_at(step.labels, 1.9, 0.0) == Label.OFFROAD
