"""Local obstacle safety filter: the paper's 3 x 3 x 3 example table, a one-control-period safety
property over random point clouds, yaw, height, the self-mask and the stop for points inside the
footprint, bad-input handling, and the same decisions as the plain NumPy reference
(``bench/reference_safety.py``) on random clouds."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from milo.geometry import GO2, integrate_twist, world_to_body
from milo.nav.safety import Intervention, SafetyConfig, SafetyDecision, SafetyFilter, footprint_distance

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import reference_safety
from safety import sweep

CFG = SafetyConfig()
HL, HW = GO2.half_length_m, GO2.half_width_m
PERIOD_S = 0.1
PUSH = CFG.push_speed_mps
SLOW, BLOCK, PUSHED, LIMIT = (
    Intervention.SLOW_FORWARD,
    Intervention.BLOCK_LATERAL,
    Intervention.PUSH_AWAY,
    Intervention.CRITICAL_LIMIT,
)

GAP_M = {"safe": 1.5, "near": 0.35, "critical": 0.15}
"""Wall-to-footprint gap per distance class: beyond slow_distance_m, between the critical and the
lateral-block distances, inside the critical distance."""
MOTION = {"forward": (0.9, 0.0, 0.0), "lateral": (0.0, 0.5, 0.0), "diagonal": (0.6, 0.4, 0.0)}
"""Desired motions; lateral is always toward the wall side (left)."""


def wall(placement: str, gap_m: float) -> np.ndarray:
    """Dense 4 m point line (1 cm spacing) whose nearest point is ``gap_m`` from the footprint."""
    s = np.arange(-2.0, 2.0 + 1e-9, 0.01)
    if placement == "facing":
        return np.stack([np.full_like(s, HL + gap_m), s], axis=1)
    if placement == "side":
        return np.stack([s, np.full_like(s, HW + gap_m)], axis=1)
    # 45 degrees ahead-left, nearest to the front-left corner.
    normal, along = np.array([1.0, 1.0]) / math.sqrt(2), np.array([1.0, -1.0]) / math.sqrt(2)
    return np.array([HL, HW]) + gap_m * normal + np.outer(s, along)


# (placement, distance, motion) -> expected forward, lateral, interventions.
# same: unchanged; zero: set to 0; reduced: 0 < out < in; push: -push_speed_mps (away from the wall).
TABLE = {
    ("facing", "safe", "forward"): ("same", "same", set()),
    ("facing", "safe", "lateral"): ("same", "same", set()),
    ("facing", "safe", "diagonal"): ("same", "same", set()),
    ("facing", "near", "forward"): ("reduced", "same", {SLOW}),
    ("facing", "near", "lateral"): ("same", "same", set()),
    ("facing", "near", "diagonal"): ("reduced", "same", {SLOW}),
    ("facing", "critical", "forward"): ("zero", "same", {SLOW}),
    # Wall points lie beyond both front corners, so sliding either way approaches some of them.
    ("facing", "critical", "lateral"): ("same", "zero", {LIMIT}),
    ("facing", "critical", "diagonal"): ("zero", "zero", {SLOW, LIMIT}),
    ("side", "safe", "forward"): ("same", "same", set()),
    ("side", "safe", "lateral"): ("same", "same", set()),
    ("side", "safe", "diagonal"): ("same", "same", set()),
    ("side", "near", "forward"): ("same", "same", set()),
    ("side", "near", "lateral"): ("same", "zero", {BLOCK}),
    ("side", "near", "diagonal"): ("same", "zero", {BLOCK}),
    # Forward creeps only as fast as the push keeps wall points ahead of the corner from closing in.
    ("side", "critical", "forward"): ("reduced", "push", {PUSHED, LIMIT}),
    ("side", "critical", "lateral"): ("same", "push", {BLOCK, PUSHED}),
    ("side", "critical", "diagonal"): ("reduced", "push", {BLOCK, PUSHED, LIMIT}),
    ("diagonal", "safe", "forward"): ("same", "same", set()),
    ("diagonal", "safe", "lateral"): ("same", "same", set()),
    ("diagonal", "safe", "diagonal"): ("same", "same", set()),
    ("diagonal", "near", "forward"): ("reduced", "same", {SLOW}),
    ("diagonal", "near", "lateral"): ("same", "zero", {BLOCK}),
    ("diagonal", "near", "diagonal"): ("reduced", "zero", {SLOW, BLOCK}),
    ("diagonal", "critical", "forward"): ("zero", "push", {SLOW, PUSHED}),
    ("diagonal", "critical", "lateral"): ("same", "push", {BLOCK, PUSHED}),
    ("diagonal", "critical", "diagonal"): ("zero", "push", {SLOW, BLOCK, PUSHED}),
}


def check_component(kind: str, requested: float, got: float) -> None:
    if kind == "same":
        assert got == requested
    elif kind == "zero":
        assert requested != 0 and got == 0
    elif kind == "reduced":
        assert 0 < got < requested
    else:
        assert got == pytest.approx(-PUSH)


def closer_critical_points(xy: np.ndarray, command: np.ndarray) -> np.ndarray:
    """Points within the critical distance that one control period of ``command`` brings closer."""
    before, _ = footprint_distance(xy, HL, HW)
    pose = integrate_twist(np.zeros(3), command, PERIOD_S)
    after, _ = footprint_distance(world_to_body(pose, xy), HL, HW)
    critical = before <= CFG.critical_distance_m
    return xy[critical & (after < before - 1e-9)]


def test_table_covers_every_case() -> None:
    assert len(TABLE) == 27
    assert {k[0] for k in TABLE} == {"facing", "side", "diagonal"}


@pytest.mark.parametrize(("placement", "distance", "motion"), list(TABLE), ids="-".join)
def test_paper_table(placement: str, distance: str, motion: str) -> None:
    forward, lateral, why = TABLE[placement, distance, motion]
    points = wall(placement, GAP_M[distance])
    requested = np.array(MOTION[motion])
    decision = SafetyFilter().filter_verbose(requested, points)
    out = decision.command
    check_component(forward, requested[0], out[0])
    check_component(lateral, requested[1], out[1])
    assert out[2] == 0
    assert decision.interventions == why
    assert len(closer_critical_points(points, out)) == 0


@pytest.mark.parametrize("gap_m", [0.1, 0.2, 0.45, 0.7, 1.0, 1.2, 2.0])
def test_forward_ramp_is_linear_from_slow_to_critical(gap_m: float) -> None:
    out = SafetyFilter().filter((0.8, 0.0, 0.0), wall("facing", gap_m))
    ramp = (gap_m - CFG.critical_distance_m) / (CFG.slow_distance_m - CFG.critical_distance_m)
    assert out[0] == pytest.approx(0.8 * min(max(ramp, 0.0), 1.0))


def test_backward_away_from_front_wall_passes_but_not_into_rear_wall() -> None:
    safety = SafetyFilter()
    np.testing.assert_array_equal(safety.filter((-0.4, 0.0, 0.0), wall("facing", 0.1)), [-0.4, 0.0, 0.0])
    rear = wall("facing", 0.1) * [-1.0, 1.0]
    decision = safety.filter_verbose((-0.4, 0.0, 0.0), rear)
    assert decision.command[0] == 0 and decision.interventions == {LIMIT}


def test_yaw_passes_in_the_open_and_beside_a_near_wall() -> None:
    safety = SafetyFilter()
    assert safety.filter((0.5, 0.0, 0.5), np.empty((0, 2)))[2] == 0.5
    assert safety.filter((0.5, 0.0, -0.5), wall("side", 0.35))[2] == -0.5


def test_yaw_blocked_when_facing_a_critical_wall() -> None:
    decision = SafetyFilter().filter_verbose((0.0, 0.0, 0.5), wall("facing", 0.15))
    np.testing.assert_array_equal(decision.command, [0.0, 0.0, 0.0])
    assert decision.interventions == {Intervention.BLOCK_YAW}


def test_yaw_blocked_only_toward_a_corner_swing() -> None:
    point = np.array([[HL + CFG.critical_distance_m + 5e-4, -HW]])  # just outside, ahead-right
    safety = SafetyFilter()
    assert safety.filter((0.0, 0.0, 0.5), point)[2] == 0  # front-right corner swings forward
    assert safety.filter((0.0, 0.0, -0.5), point)[2] == -0.5


def test_height_band_for_3d_points() -> None:
    flat = wall("facing", 0.35)
    safety = SafetyFilter()
    expected = safety.filter((0.9, 0.0, 0.0), flat)
    at = lambda z: np.column_stack([flat, np.full(len(flat), z)])  # noqa: E731
    np.testing.assert_array_equal(safety.filter((0.9, 0.0, 0.0), at(0.3)), expected)
    for ignored_z in (0.0, 1.5):
        np.testing.assert_array_equal(safety.filter((0.9, 0.0, 0.0), at(ignored_z)), [0.9, 0.0, 0.0])


def test_non_finite_rows_dropped_and_empty_cloud_passes() -> None:
    safety = SafetyFilter()
    near = wall("side", 0.35)
    nan_rows = np.array([[np.nan, 0.0], [HL + 0.1, np.inf]])
    np.testing.assert_array_equal(
        safety.filter((0.2, 0.5, 0.1), np.vstack([near, nan_rows])), safety.filter((0.2, 0.5, 0.1), near)
    )
    for empty in (nan_rows, np.empty((0, 2)), np.empty((0, 3))):
        decision = safety.filter_verbose([0.2, 0.5, 0.1], empty)
        np.testing.assert_array_equal(decision.command, [0.2, 0.5, 0.1])
        assert not decision.intervened and decision.nearest_m == math.inf


@pytest.mark.parametrize("shape", [(0, 2), (0, 3)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64])
def test_empty_cloud_passes_the_command_through(shape: tuple[int, int], dtype: type) -> None:
    for command in ([0.9, 0.0, 0.0], [-0.3, -0.6, 0.4], [0.0, 0.0, 0.0]):
        decision = SafetyFilter().filter_verbose(command, np.empty(shape, dtype=dtype))
        np.testing.assert_array_equal(decision.command, command)
        assert not decision.intervened
        assert decision.nearest_m == decision.front_clearance_m == decision.left_clearance_m == math.inf


AHEAD_OF_CENTRE = np.array([[0.2, 0.0, 0.3]])
"""An obstacle point 0.2 m ahead of the body origin, inside the footprint, at obstacle height."""
ROBOT_NOSE_BOX = (0.1, 0.3, -0.05, 0.05, 0.2, 0.4)
"""A self-mask box around that point."""


@pytest.mark.parametrize("dims", [2, 3])
@pytest.mark.parametrize("command", [(0.9, 0.0, 0.0), (-0.4, 0.5, -0.3), (0.0, 0.0, 0.2)])
def test_point_inside_footprint_stops_the_robot(dims: int, command: tuple) -> None:
    far = wall("side", 1.5)
    points = np.vstack([AHEAD_OF_CENTRE[:, :dims], np.column_stack([far, np.full(len(far), 0.3)])[:, :dims]])
    decision = SafetyFilter().filter_verbose(command, points)
    np.testing.assert_array_equal(decision.command, [0.0, 0.0, 0.0])
    assert decision.interventions == {Intervention.INSIDE_FOOTPRINT}
    assert decision.nearest_m == 0
    assert decision.left_clearance_m == pytest.approx(1.5)


def test_points_on_the_footprint_edge_stop_and_ground_inside_does_not() -> None:
    safety = SafetyFilter()
    for touching in ([HL, 0.0], [-HL, HW], [0.1, -HW]):
        assert safety.filter_verbose((0.9, 0.0, 0.0), np.array([touching])).interventions == {
            Intervention.INSIDE_FOOTPRINT}
    ground_and_overhead = np.array([[0.2, 0.0, 0.0], [0.2, 0.0, 1.0], [0.2, 0.0, np.nan]])
    np.testing.assert_array_equal(safety.filter((0.9, 0.0, 0.0), ground_and_overhead), [0.9, 0.0, 0.0])
    assert safety.filter_verbose((0.0, 0.0, 0.0), AHEAD_OF_CENTRE).intervened  # reported even standing still


@pytest.mark.parametrize("dims", [2, 3])
def test_self_mask_drops_the_robots_own_returns(dims: int) -> None:
    masked = SafetyFilter(SafetyConfig(self_mask_boxes_m=((-1.0, -0.5, -1.0, 1.0, 0.0, 1.0), ROBOT_NOSE_BOX)))
    decision = masked.filter_verbose((0.9, 0.0, 0.0), AHEAD_OF_CENTRE[:, :dims])
    np.testing.assert_array_equal(decision.command, [0.9, 0.0, 0.0])
    assert not decision.intervened and decision.nearest_m == math.inf
    # The box masks only what lies in it: the same point elsewhere, or above the box, still stops.
    for elsewhere in ([[0.2, 0.08, 0.3]], [[-0.2, 0.0, 0.3]]):
        assert masked.filter_verbose((0.9, 0.0, 0.0), np.array(elsewhere)[:, :dims]).command[0] == 0
    assert masked.filter((0.9, 0.0, 0.0), np.array([[0.2, 0.0, 0.5]]))[0] == 0


def test_output_is_a_fresh_float_array() -> None:
    requested = np.array([0.9, 0.0, 0.0])
    out = SafetyFilter().filter(requested, wall("facing", 0.35))
    assert out.dtype == np.float64 and out.shape == (3,)
    np.testing.assert_array_equal(requested, [0.9, 0.0, 0.0])


def test_footprint_distance_by_hand() -> None:
    xy = np.array([[HL + 0.3, 0.0], [HL + 0.3, HW + 0.4], [0.0, -HW - 0.2], [0.0, 0.0]])
    dist, normal = footprint_distance(xy, HL, HW)
    np.testing.assert_allclose(dist, [0.3, 0.5, 0.2, 0.0])
    np.testing.assert_allclose(normal, [[1, 0], [0.6, 0.8], [0, -1], [0, 0]])


@pytest.mark.parametrize(
    ("command", "message"),
    [
        ((0.1, 0.2), "shape"),
        ([[0.1, 0.2, 0.3]], "shape"),
        ((math.nan, 0.0, 0.0), "forward_mps=nan"),
        ((0.0, math.inf, 0.0), "lateral_mps=inf"),
    ],
)
def test_bad_command(command: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SafetyFilter().filter(command, np.empty((0, 2)))


@pytest.mark.parametrize("shape", [(5,), (5, 4), (5, 1), (2, 2, 2)])
def test_bad_points_shape(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="points"):
        SafetyFilter().filter((0.5, 0.0, 0.0), np.zeros(shape))


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="slow_distance_m"):
        SafetyConfig(slow_distance_m=0.1)
    with pytest.raises(ValueError, match="critical_distance_m"):
        SafetyConfig(critical_distance_m=0.0)


@pytest.mark.parametrize(
    ("box", "message"),
    [
        ((0.3, 0.1, -0.1, 0.1, 0.0, 0.5), r"self_mask_boxes_m\[1\]: x_min 0.3 must be < x_max 0.1"),
        ((0.1, 0.3, 0.1, 0.1, 0.0, 0.5), r"self_mask_boxes_m\[1\]: y_min 0.1 must be < y_max 0.1"),
        ((0.1, 0.3, -0.1, 0.1, 0.5, 0.0), r"self_mask_boxes_m\[1\]: z_min 0.5 must be < z_max 0"),
        ((0.1, 0.3, -0.1, 0.1, 0.0, math.inf), r"self_mask_boxes_m\[1\] must be finite"),
        ((0.1, 0.3, -0.1, 0.1), r"self_mask_boxes_m\[1\] must be 6 numbers"),
    ],
)
def test_bad_self_mask_box(box: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SafetyConfig(self_mask_boxes_m=(ROBOT_NOSE_BOX, box))


@settings(max_examples=200, deadline=None)
@given(
    xy=hnp.arrays(
        np.float64, st.tuples(st.integers(0, 30), st.just(2)), elements=st.floats(-1.0, 1.0, width=32)
    ),
    command=st.tuples(st.floats(-1.0, 1.5), st.floats(-1.5, 1.5), st.floats(-0.5, 0.5)),
)
def test_one_period_never_approaches_critical_points(xy: np.ndarray, command: tuple) -> None:
    xy = xy * [1.0, 0.6]  # most clouds then hold points inside the critical distance
    requested = np.array(command)
    decision = SafetyFilter().filter_verbose(requested, xy)
    out = decision.command
    assert len(closer_critical_points(xy, out)) == 0
    for i in (0, 2):
        assert abs(out[i]) <= abs(requested[i]) and out[i] * requested[i] >= 0
    if Intervention.PUSH_AWAY in decision.interventions:
        assert abs(out[1]) == PUSH
    else:
        assert abs(out[1]) <= abs(requested[1]) and out[1] * requested[1] >= 0


def random_cloud(seed: int, dims: int, n_near: int, n_far: int, wall_gap_m: float, n_bad: int) -> np.ndarray:
    """A shuffled (N, dims) cloud: points around the footprint, a wall line ``wall_gap_m`` from it at a
    random angle, far points up to 10 m, rows with non-finite values; for 3-D, heights of the ground,
    the obstacle band and above it, some exactly on the band's limits."""
    rng = np.random.default_rng(seed)
    near = rng.uniform([-1.2, -0.9], [1.2, 0.9], (n_near, 2))
    angle = rng.uniform(-math.pi, math.pi)
    normal, along = np.array([math.cos(angle), math.sin(angle)]), np.array([-math.sin(angle), math.cos(angle)])
    s = rng.uniform(-2.0, 2.0, 200)
    wall = normal * (HL + wall_gap_m) + np.outer(s, along)
    far = rng.uniform(-10.0, 10.0, (n_far, 2))
    xy = np.vstack([near, wall, far])
    if dims == 3:
        z = rng.choice([0.0, CFG.min_height_m, 0.3, CFG.max_height_m, 1.5], len(xy), p=[0.3, 0.05, 0.4, 0.05, 0.2])
        xy = np.column_stack([xy, z + rng.normal(0.0, 0.01, len(xy)) * (rng.random(len(xy)) < 0.5)])
    bad = xy[rng.integers(0, len(xy), n_bad)].copy()
    bad[np.arange(n_bad), rng.integers(0, dims, n_bad)] = rng.choice([np.nan, np.inf, -np.inf], n_bad)
    return rng.permutation(np.vstack([xy, bad]))


def inside_footprint(points: np.ndarray) -> np.ndarray:
    """(N,) whether each row is an obstacle point (finite, in the height band) on or inside the footprint."""
    obstacle = np.isfinite(points).all(axis=1)
    if points.shape[1] == 3:
        obstacle &= (points[:, 2] >= CFG.min_height_m) & (points[:, 2] <= CFG.max_height_m)
    return obstacle & (np.abs(points[:, 0]) <= HL) & (np.abs(points[:, 1]) <= HW)


def in_box(points: np.ndarray, box: tuple) -> np.ndarray:
    """(N,) whether each row lies in an (x_min, x_max, y_min, y_max, z_min, z_max) box (x, y for (N, 2))."""
    lo, hi = np.array(box[0::2])[: points.shape[1]], np.array(box[1::2])[: points.shape[1]]
    return ((points >= lo) & (points <= hi)).all(axis=1)


def same_decision(new: SafetyDecision, ref: reference_safety.SafetyDecision) -> None:
    np.testing.assert_array_equal(new.command, ref.command)
    assert {str(w) for w in new.interventions} == {str(w) for w in ref.interventions}
    for name in ("nearest_m", "front_clearance_m", "left_clearance_m", "right_clearance_m"):
        assert getattr(new, name) == getattr(ref, name), name


REFERENCE_CONFIGS = [{}, {"control_period_s": 0.25}, {"corridor_margin_m": 0.0, "push_speed_mps": 0.0}]
"""Configurations both filters are compared under: the defaults, the evaluation's 4 Hz hold, no margins."""

speed = st.one_of(st.just(0.0), st.floats(-1.5, 1.5))


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    dims=st.sampled_from([2, 3]),
    n_near=st.integers(0, 400),
    n_far=st.integers(0, 2000),
    wall_gap_m=st.floats(0.0, 1.5),
    n_bad=st.integers(0, 5),
    command=st.tuples(speed, speed, st.one_of(st.just(0.0), st.floats(-1.0, 1.0))),
    config=st.sampled_from(REFERENCE_CONFIGS),
    mask=st.one_of(st.none(), st.tuples(st.floats(-1.2, 0.6), st.floats(0.05, 0.6), st.floats(-0.9, 0.5),
                                        st.floats(0.05, 0.4), st.floats(0.0, 0.4), st.floats(0.05, 0.4))),
)
def test_same_decisions_as_the_numpy_reference(seed: int, dims: int, n_near: int, n_far: int, wall_gap_m: float,
                                               n_bad: int, command: tuple, config: dict, mask: tuple | None) -> None:
    """Where the reference saw no point inside the footprint; a self-mask box is the reference without
    the points in it."""
    points = random_cloud(seed, dims, n_near, n_far, wall_gap_m, n_bad)
    boxes = () if mask is None else ((mask[0], mask[0] + mask[1], mask[2], mask[2] + mask[3], mask[4],
                                      mask[4] + mask[5]),)
    masked = in_box(points, boxes[0]) if boxes else np.zeros(len(points), dtype=bool)
    points = points[masked | ~inside_footprint(points)]
    new = SafetyFilter(SafetyConfig(**config, self_mask_boxes_m=boxes)).filter_verbose(command, points)
    ref = reference_safety.SafetyFilter(reference_safety.SafetyConfig(**config)).filter_verbose(
        command, points[~in_box(points, boxes[0])] if boxes else points)
    same_decision(new, ref)


def test_same_decisions_as_the_reference_on_lidar_sweeps() -> None:
    rng = np.random.default_rng(1)
    new, ref = SafetyFilter(), reference_safety.SafetyFilter()
    for _ in range(10):
        cloud = sweep(rng, 24_000)
        for command in rng.uniform([-0.5, -1.5, -0.5], [1.4, 1.5, 0.5], (5, 3)):
            same_decision(new.filter_verbose(command, cloud), ref.filter_verbose(command, cloud))
