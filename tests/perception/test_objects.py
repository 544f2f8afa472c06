"""Occupancy clusters: circle and rectangle fits, wall bands behind the observed surface, pedestrians."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from milo.perception.objects import (
    ClusterConfig,
    fit_circle,
    fit_footprint,
    fit_pedestrian,
    sort_occupancy,
    wall_bands,
)
from milo.perception.types import LidarScan
from milo.perception.voxel import VoxelMap

CFG = ClusterConfig()


def test_circle_fit_recovers_an_arc():
    a = np.linspace(-2.0, 2.0, 30) + math.pi
    xy = np.column_stack([3.0 + 0.3 * np.cos(a), 1.0 + 0.3 * np.sin(a)])
    c, r, res = fit_circle(xy)
    np.testing.assert_allclose(c, [3.0, 1.0], atol=1e-9)
    assert r == pytest.approx(0.3) and res < 1e-9


def test_footprint_prefers_a_disc_for_an_arc_and_a_box_for_an_l():
    a = np.linspace(-1.4, 1.4, 20) + math.pi
    arc = np.column_stack([3.0 + 0.3 * np.cos(a), 0.3 * np.sin(a)])
    disc = fit_footprint(arc, np.zeros(2), CFG)
    assert disc.shape == "disc" and disc.radius_m == pytest.approx(0.3, abs=0.01)
    l_shape = np.concatenate([np.column_stack([np.full(7, 2.0), np.linspace(-0.3, 0.3, 7)]),
                              np.column_stack([np.linspace(2.0, 2.4, 5), np.full(5, -0.3)])])
    box = fit_footprint(l_shape, np.zeros(2), CFG)
    assert box.shape == "box"
    np.testing.assert_allclose(box.center_xy_m, [2.2, 0.0], atol=0.01)
    assert sorted(box.half_size_m) == pytest.approx([0.2, 0.3], abs=0.01)


def test_single_face_grows_away_from_the_robot():
    face = np.column_stack([np.full(7, 2.0), np.linspace(-0.3, 0.3, 7)])
    box = fit_footprint(face, np.zeros(2), CFG)
    assert box.shape == "box" and box.center_xy_m[0] > 2.0 and min(box.half_size_m) == pytest.approx(0.05)


def test_pedestrian_centre_from_its_visible_side():
    a = np.linspace(-1.2, 1.2, 25) + math.pi
    front = np.column_stack([4.0 + 0.25 * np.cos(a), 0.5 + 0.25 * np.sin(a)])
    np.testing.assert_allclose(fit_pedestrian(front, np.zeros(2), CFG), [4.0, 0.5], atol=0.01)
    np.testing.assert_allclose(fit_pedestrian(front[10:13], np.zeros(2), CFG), [4.0, 0.5], atol=0.12)


def test_sorting_a_map_into_a_wall_band_an_object_and_a_pedestrian():
    wall = np.concatenate([np.column_stack([np.full(20, x), np.full(20, 1.02), np.linspace(0.0, 1.8, 20)])
                           for x in np.arange(-2.0, 3.0, 0.05)])
    box = np.concatenate([np.column_stack([np.full(15, 2.0), np.full(15, y), np.linspace(0.0, 0.9, 15)])
                          for y in np.arange(-0.35, -0.05, 0.05)])
    a = np.linspace(-1.2, 1.2, 20) + math.pi
    ped = np.concatenate([np.column_stack([2.0 + 0.25 * np.cos(a), -1.5 + 0.25 * np.sin(a), np.full(20, z)])
                          for z in np.arange(0.1, 1.7, 0.1)])
    pts = np.concatenate([wall, box, ped]).astype(np.float32)
    vm = VoxelMap()
    vm.update(LidarScan(points_odom_m=pts, point_dt_s=np.zeros(len(pts), np.float32), stamp_s=0.0,
                        sensor_origin_m=(0.28, 0.0, 0.3)), np.zeros(3))
    out = sort_occupancy(vm.occupancy(), np.zeros(3), vm.last_points(), np.array([0.28, 0.0]), CFG)
    assert len(out.objects) == 1 and len(out.pedestrians) == 1
    np.testing.assert_allclose(out.pedestrians[0].xy_m, [2.0, -1.5], atol=0.06)
    bands = out.wall_bands
    assert len(bands) >= 45
    # each band starts at the wall's face (y = 1.02) and extends away from the robot by one wall thickness
    np.testing.assert_allclose(bands[:, 1] - bands[:, 4], 1.02, atol=0.02)
    np.testing.assert_allclose(np.abs(np.sin(bands[:, 2])), 0.0, atol=0.1)


def _person_points(cx: float, cy: float) -> np.ndarray:
    """Points on the side of a 1.7 m, 0.25 m radius person facing the sensor at (0.28, 0)."""
    facing = math.atan2(0.0 - cy, 0.28 - cx)
    a = facing + np.linspace(-1.2, 1.2, 20)
    return np.concatenate([np.column_stack([cx + 0.25 * np.cos(a), cy + 0.25 * np.sin(a), np.full(20, z)])
                           for z in np.arange(0.2, 1.7, 0.1)])


def _map_of(*sweeps) -> VoxelMap:
    vm = VoxelMap()
    for t, pts in sweeps:
        pts = np.asarray(pts, dtype=np.float32)
        vm.update(LidarScan(points_odom_m=pts, point_dt_s=np.zeros(len(pts), np.float32), stamp_s=t,
                            sensor_origin_m=(0.28, 0.0, 0.3)), np.zeros(3))
    return vm


def test_people_side_by_side_are_split():
    vm = _map_of((0.0, np.concatenate([_person_points(4.0, -0.3), _person_points(4.0, 0.3)])))
    out = sort_occupancy(vm.occupancy(), np.zeros(3), vm.last_points(), np.array([0.28, 0.0]), CFG)
    assert len(out.pedestrians) == 2 and not out.objects and len(out.wall_bands) == 0
    ys = sorted(p.xy_m[1] for p in out.pedestrians)
    np.testing.assert_allclose(ys, [-0.3, 0.3], atol=0.1)


def test_a_person_attached_to_their_trail_is_found_and_the_trail_forgotten():
    # seen further away before being recognised (hidden from the carving by the person in front)
    early = [(0.2 * k, _person_points(5.0 - 0.4 * k, 0.0)) for k in range(3)]
    vm = _map_of(*early, (0.6, _person_points(3.8, 0.0)))
    out = sort_occupancy(vm.occupancy(), np.zeros(3), vm.last_points(), np.array([0.28, 0.0]), CFG)
    assert len(out.pedestrians) == 1 and out.pedestrians[0].xy_m[0] == pytest.approx(3.8, abs=0.1)
    assert len(out.trail_cells) > 0 and len(out.wall_bands) == 0
    assert vm.mark_dynamic_cells(out.trail_cells) > 0
    after = sort_occupancy(vm.occupancy(), np.zeros(3), vm.last_points(), np.array([0.28, 0.0]), CFG)
    assert len(after.pedestrians) == 1 and not after.objects and len(after.wall_bands) == 0


# the sorting and the wall bands against their versions before the kernels (bench/reference_perception.py),
# on the occupancies of shipped scenarios' synthetic sweeps
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import perception as bench  # noqa: E402
import reference_perception as reference  # noqa: E402


@pytest.mark.parametrize("scenario", ["zara_sidewalk", "narrow_doorway"])
def test_sorting_is_the_reference_sorting_bit_for_bit(scenario):
    rec = bench.record(scenario, 5.0, camera=False)
    vm, previous, people = VoxelMap(), None, 0
    for k, (scan, pose, twist) in enumerate(rec.sweeps):
        vm.update(scan, pose, twist)
        occ = vm.occupancy()
        tracked = np.array([p.xy_m for p in previous.pedestrians]).reshape(-1, 2) if previous else None
        args = (occ, pose, vm.last_points(), np.asarray(scan.sensor_origin_m[:2]), CFG, tracked)
        new, old = sort_occupancy(*args), reference.sort_occupancy(*args)
        assert bench.same_objects(new, old), k
        every = np.argwhere(occ.occupied)
        np.testing.assert_array_equal(wall_bands(occ, every, pose[:2], 0.1),
                                      reference.wall_bands(occ, every, pose[:2], 0.1))
        previous, people = new, people + len(new.pedestrians)
    assert people > 0 or scenario == "narrow_doorway"  # the sweep's points fitted to people
