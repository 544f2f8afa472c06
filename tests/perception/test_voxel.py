"""Voxel map: height thresholds above the local ground, free-space forgetting, ageing, the window
following the robot, and bad scans (empty, NaN, out of order)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.types import LidarScan
from milo.perception.voxel import VoxelMap, VoxelMapConfig

POSE = np.array([0.0, 0.0, 0.0])
SENSOR = (0.28, 0.0, 0.30)


def scan(points, t: float, sensor=SENSOR) -> LidarScan:
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    return LidarScan(points_odom_m=p, point_dt_s=np.zeros(len(p), np.float32), stamp_s=t, sensor_origin_m=sensor)


def column(x: float, y: float, z0: float, z1: float, n: int = 30) -> np.ndarray:
    return np.column_stack([np.full(n, x), np.full(n, y), np.linspace(z0, z1, n)])


def ground(z: float = 0.0, half_m: float = 4.0, step: float = 0.1) -> np.ndarray:
    g = np.arange(-half_m, half_m, step) + 0.5 * step
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


def cells(vm: VoxelMap) -> set[tuple[int, int]]:
    occ = vm.occupancy()
    i, j = np.nonzero(occ.occupied)
    xy = occ.centroid_xy_m[i, j]
    return {(int(np.floor(x / 0.1)), int(np.floor(y / 0.1))) for x, y in xy}


def test_ground_and_canopy_are_removed_obstacles_kept():
    vm = VoxelMap()
    pts = np.concatenate([ground(), column(2.05, 0.05, 0.0, 1.0), column(-1.05, 1.05, 2.2, 2.4)])
    vm.update(scan(pts, 0.0), POSE)
    assert cells(vm) == {(20, 0)}


def test_thresholds_follow_a_raised_ground_tile():
    vm = VoxelMap()
    # a 25 cm platform over the ground tiles x in [1, 2), y in [-1, 1): its floor is ground there,
    # a 40 cm box standing on it is an obstacle
    g = ground()
    on = (g[:, 0] > 1.0) & (g[:, 0] < 2.0) & (np.abs(g[:, 1]) < 1.0)
    g[on, 2] = 0.25
    pts = np.concatenate([g, column(1.45, 0.05, 0.25, 0.65)])
    vm.update(scan(pts, 0.0), POSE)
    assert cells(vm) == {(14, 0)}


def test_obstacle_that_leaves_is_carved_by_the_rays_that_now_pass_through():
    vm = VoxelMap()
    box = column(2.05, 0.05, 0.0, 1.0)
    wall_far = np.concatenate([ground(), *[column(5.05, y, 0.0, 2.4, 60) for y in np.arange(-1.0, 1.0, 0.02)]])
    vm.update(scan(np.concatenate([box, wall_far]), 0.0), POSE)
    assert (20, 0) in cells(vm)
    report = vm.update(scan(wall_far, 0.2), POSE)
    assert (20, 0) not in cells(vm) and report.carved > 0
    assert (50, 0) in cells(vm)


def test_unseen_voxels_age_out():
    vm = VoxelMap(VoxelMapConfig(max_age_s=1.0))
    # 4 m away: beyond the range where a missing return proves free space
    vm.update(scan(column(4.35, 0.05, 0.0, 1.0), 0.0), POSE)
    vm.update(scan(column(-3.05, 0.05, 0.0, 1.0), 0.8), POSE)
    assert (43, 0) in cells(vm)
    vm.update(scan(column(-3.05, 0.05, 0.0, 1.0), 1.5), POSE)
    assert (43, 0) not in cells(vm) and (-31, 0) in cells(vm)


def test_no_return_close_by_is_free_space():
    vm = VoxelMap()
    vm.update(scan(column(2.05, 0.05, 0.0, 1.0), 0.0), POSE)
    vm.update(scan(column(-2.05, 0.05, 0.0, 1.0), 0.2), POSE)
    assert cells(vm) == {(-21, 0)}


def test_dynamic_voxels_leave_no_trail():
    vm = VoxelMap()
    vm.update(scan(column(2.05, 0.05, 0.0, 1.7), 0.0), POSE)
    assert vm.mark_dynamic(np.array([[2.05, 0.05]]), 0.4) > 0
    # the person moved 30 cm sideways; the old voxels (hidden from no ray) disappear from the occupancy at once
    vm.update(scan(column(2.05, 0.35, 0.0, 1.7), 0.2), POSE)
    assert cells(vm) == {(20, 3)}


def test_window_follows_the_robot_and_keeps_what_it_knew():
    vm = VoxelMap(VoxelMapConfig(window_xy_m=8.0))
    vm.update(scan(column(-0.05, 0.05, 0.0, 1.0), 0.0), POSE)
    far_pose = np.array([3.0, 0.0, 0.0])
    vm.update(scan(column(4.05, 0.05, 0.0, 1.0), 0.2, sensor=(3.28, 0.0, 0.3)), far_pose)
    assert vm.origin_xy_m[0] == pytest.approx(-1.0)
    assert {(-1, 0), (40, 0)} <= cells(vm)


def test_bad_scans():
    vm = VoxelMap()
    vm.update(scan(column(2.05, 0.05, 0.0, 1.0), 1.0), POSE)
    empty = vm.update(scan(np.zeros((0, 3)), 1.2), POSE)
    assert empty.degraded == "empty scan" and (20, 0) in cells(vm)
    nan = vm.update(scan(np.full((10, 3), np.nan), 1.3), POSE)
    assert nan.degraded and "non-finite" in nan.degraded
    partial = vm.update(scan(np.concatenate([column(2.05, 0.05, 0.0, 1.0), np.full((5, 3), np.nan)]), 1.4), POSE)
    assert partial.degraded is None and partial.points_used == 30
    with pytest.raises(TimestampError, match="older than the map"):
        vm.update(scan(column(2.05, 0.05, 0.0, 1.0), 0.5), POSE)
    with pytest.raises(PerceptionInputError, match=r"\(N, 3\)"):
        vm.update(LidarScan(points_odom_m=np.zeros((4, 2), np.float32), point_dt_s=np.zeros(4, np.float32),
                            stamp_s=2.0, sensor_origin_m=SENSOR), POSE)
    with pytest.raises(PerceptionInputError, match="pose"):
        vm.update(scan(column(2.05, 0.05, 0.0, 1.0), 2.0), np.array([np.nan, 0.0, 0.0]))


def wall_ahead() -> np.ndarray:
    """A wall across the robot's way 1.5 m ahead, 2 m wide and 1.2 m tall, on the ground."""
    y, z = np.meshgrid(np.arange(-1.0, 1.0, 0.02) + 0.01, np.arange(0.0, 1.2, 0.05) + 0.025)
    return np.concatenate([ground(half_m=1.4), np.column_stack([np.full(y.size, 1.55), y.ravel(), z.ravel()])])


def test_a_bad_twist_is_refused_and_carves_nothing():
    vm = VoxelMap()
    vm.update(scan(wall_ahead(), 0.0), POSE)
    before = cells(vm)
    assert len({c for c in before if c[0] == 15}) == 20
    for bad in ([np.nan, 0.0, 0.0], [0.0, 0.0, np.inf], [0.9, 0.0]):
        with pytest.raises(PerceptionInputError, match="twist"):
            vm.update(scan(wall_ahead(), 0.2), POSE, np.array(bad))
    # finite, but so large that motion correction overflows: the sweep is reported, the map kept
    s = scan(wall_ahead(), 0.4)
    far = LidarScan(points_odom_m=s.points_odom_m, point_dt_s=np.full(len(s.points_odom_m), -10.0, np.float32),
                    stamp_s=0.4, sensor_origin_m=SENSOR)
    report = vm.update(far, POSE, np.array([1e308, 0.0, 0.0]))
    assert report.degraded and "non-finite" in report.degraded and report.carved == 0 and report.points_used == 0
    assert cells(vm) == before and vm.stamp_s == 0.0


# the map against its version before the kernels (bench/reference_perception.py) on the synthetic
# sweeps of shipped scenarios, compared after every sweep: reports, occupancies, sorted objects and
# every stored voxel (order, hits, point sums, last hit, dynamic flag)
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import perception as bench  # noqa: E402
import reference_perception as reference  # noqa: E402


@pytest.mark.parametrize(("scenario", "window_m"), [("demo_crossing", 16.0), ("zara_sidewalk", 16.0),
                                                    ("narrow_doorway", 8.0)])
def test_the_map_is_the_reference_map_bit_for_bit(scenario, window_m):
    rec = bench.record(scenario, 6.0, camera=False)
    cfg = VoxelMapConfig(window_xy_m=window_m)
    new_map, old_map = VoxelMap(cfg), reference.VoxelMap(cfg)
    new = bench.run_lidar(new_map, bench.sort_occupancy, rec, keep_state=True)
    old = bench.run_lidar(old_map, reference.sort_occupancy, rec, keep_state=True)
    assert sum(s.report.carved for s in old) > 0
    assert len({s.state["origin"].tobytes() for s in old}) > 1  # the window moved with the robot
    for k, (p, q) in enumerate(zip(new, old, strict=True)):
        assert p.report == q.report, k
        assert bench.same_occupancy(p.occupancy, q.occupancy), k
        assert bench.same_objects(p.objects, q.objects), k
        for name, value in q.state.items():
            np.testing.assert_array_equal(p.state[name], value, err_msg=f"sweep {k}: {name}")
    # a pedestrian's trail, with a cell outside the window, and a pedestrian that leaves
    occ = old[-1].occupancy
    trail = np.concatenate([np.argwhere(occ.occupied)[::7], [[0, cfg.shape[1] + 3], [-1, 5]]])
    assert new_map.mark_dynamic_cells(trail) == old_map.mark_dynamic_cells(trail) > 0
    centre = occ.centroid_xy_m[occ.occupied][:1]
    assert new_map.mark_dynamic(centre, 0.6) == old_map.mark_dynamic(centre, 0.6) > 0
    scan, pose, twist = rec.sweeps[-1]
    late = LidarScan(points_odom_m=scan.points_odom_m[::3], point_dt_s=scan.point_dt_s[::3], stamp_s=scan.stamp_s + 0.4,
                     sensor_origin_m=scan.sensor_origin_m)
    assert new_map.update(late, pose, twist) == old_map.update(late, pose, twist)
    assert bench.same_occupancy(new_map.occupancy(), old_map.occupancy())
    for name, value in bench.map_state(old_map).items():
        np.testing.assert_array_equal(bench.map_state(new_map)[name], value, err_msg=name)
