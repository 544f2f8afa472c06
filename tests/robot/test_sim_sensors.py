"""Synthetic sensors: deterministic under a seed, LiDAR returns where the world has surfaces, a camera
whose walkable ground looks different from off-road ground, motion distortion that the voxel map's
correction undoes, pedestrians and handle angles where the caller's simulator has them, and the
column kernels against the per-ray reference in ``bench/reference_sim_sensors.py``."""

from __future__ import annotations

import math
import sys
from pathlib import Path as FilePath

import numpy as np
import pytest

from milo.geometry import handler_to_handle_angles
from milo.perception.voxel import motion_correct
from milo.robot.sim_sensors import HandleSensorConfig, LidarConfig, SceneConfig, SimSensors
from milo.spec import Label
from milo.world.model import Obstacle, Path, PedestrianTrack, World
from milo.world.scenario import load_scenario

sys.path.insert(0, str(FilePath(__file__).resolve().parents[2] / "bench"))
from reference_sim_sensors import ReferenceSimSensors

POSE = np.array([3.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def sensors():
    return SimSensors(world=load_scenario("demo_crossing"), seed=3)


def test_same_seed_same_data_other_seed_other_noise(sensors):
    a = sensors.lidar(POSE, 4.0, (0.9, 0.0, 0.0))
    b = sensors.lidar(POSE, 4.0, (0.9, 0.0, 0.0))
    np.testing.assert_array_equal(a.points_odom_m, b.points_odom_m)
    np.testing.assert_array_equal(sensors.camera_frame(POSE, 4.0).image, sensors.camera_frame(POSE, 4.0).image)
    other = SimSensors(world=sensors.world, seed=4).lidar(POSE, 4.0, (0.9, 0.0, 0.0))
    assert not np.array_equal(a.points_odom_m[:100], other.points_odom_m[:100])


def test_lidar_sees_ground_walls_and_obstacles_within_range(sensors):
    scan = sensors.lidar(POSE, 4.0)
    p = scan.points_odom_m.astype(np.float64)
    assert len(p) >= 30_000 and p.dtype == np.float64
    assert scan.point_dt_s.min() >= -LidarConfig().sweep_s and scan.point_dt_s.max() <= 0.0
    r = np.linalg.norm(p - np.asarray(scan.sensor_origin_m), axis=1)
    assert r.max() <= LidarConfig().max_range_m + 0.1
    ground = np.abs(p[:, 2]) < 0.05
    assert ground.mean() > 0.3
    # the left wall's face is at y = +1.0..1.05 (path half width), up to 2 m high
    wall = (p[:, 1] > 0.95) & (p[:, 1] < 1.12) & (p[:, 2] > 0.2)
    assert wall.sum() > 1000 and p[wall, 2].max() <= 2.05
    # the box at (5, 0.4) is 1 m tall
    box = (np.hypot(p[:, 0] - 5.0, p[:, 1] - 0.4) < 0.45) & (p[:, 2] > 0.1)
    assert box.sum() > 50 and p[box, 2].max() < 1.05


def test_far_returns_are_sparser_than_near_ones():
    world = World(name="open", paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [30.0, 0.0]]), width_m=30.0),))
    cfg = LidarConfig()
    scan = SimSensors(world=world, seed=0, lidar_config=cfg).lidar(np.array([5.0, 0.0, 0.0]), 1.0)
    rel = scan.points_odom_m.astype(np.float64) - np.asarray(scan.sensor_origin_m)
    el = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1]))
    rings = np.linspace(*cfg.elevation_range_rad, cfg.rings)
    ring = np.abs(el[:, None] - rings[None, :]).argmin(axis=1)
    kept = np.bincount(ring, minlength=cfg.rings) / cfg.azimuth_steps
    ground_range = np.where(rings < 0, cfg.mount_xyz_m[2] / np.sin(-np.minimum(rings, -1e-9)), np.inf)
    np.testing.assert_allclose(kept[ground_range < cfg.reliable_range_m], 1.0)
    far = (ground_range > 5.5) & (ground_range < cfg.max_range_m)
    assert far.any() and kept[far].max() < 0.8
    assert kept[ground_range > cfg.max_range_m + 0.5].max() == 0.0


def test_pedestrian_is_a_1_7_m_cylinder():
    track = PedestrianTrack(times_s=np.array([0.0, 10.0]), xy=np.array([[3.0, 0.0], [3.0, 0.0]]), radius_m=0.25)
    world = World(name="ped", paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [10.0, 0.0]]), width_m=4.0),),
                  pedestrians=(track,))
    s = SimSensors(world=world, seed=0)
    p = s.lidar(np.array([0.0, 0.0, 0.0]), 1.0).points_odom_m
    on = (np.hypot(p[:, 0] - 3.0, p[:, 1]) < 0.3) & (p[:, 2] > 0.05)
    assert on.sum() > 30
    assert 1.3 < p[on, 2].max() <= 1.72
    side = on & (p[:, 2] < 1.65)
    assert np.percentile(np.abs(np.hypot(p[side, 0] - 3.0, p[side, 1]) - 0.25), 95) < 0.03


def test_camera_frame_shows_walkable_and_offroad_differently(sensors):
    frame = sensors.camera_frame(POSE, 4.0)
    assert frame.image.shape == (400, 900, 3) and frame.image.dtype == np.uint8
    cam = frame.camera
    # pixel columns of ground points 2 m ahead: on the path (y = 0) and on the grass right of it (y = -1.6)
    uv, ok = cam.project_body(np.array([[2.0, 0.0, 0.0], [2.0, -1.6, 0.0]]))
    assert ok.all()
    (u0, v0), (u1, v1) = uv.astype(int)
    path_rgb = frame.image[v0 - 3:v0 + 3, u0 - 3:u0 + 3].reshape(-1, 3).mean(axis=0)
    grass_rgb = frame.image[v1 - 3:v1 + 3, u1 - 3:u1 + 3].reshape(-1, 3).mean(axis=0)
    assert sensors.raster.label_at(np.array([[5.0, 0.0]]))[0] == Label.WALKABLE
    assert np.abs(path_rgb - grass_rgb).max() > 40
    # the box (1 m tall at x = 5) covers the pixel of a point 0.5 m up its front face
    uv_box, _ = cam.project_body(np.array([[5.0 - 3.0 - 0.25, 0.35, 0.5]]))
    u, v = uv_box[0].astype(int)
    assert np.abs(frame.image[v, u].astype(int) - path_rgb).max() > 30


def test_motion_distortion_is_undone_by_the_odometry_correction():
    world = World(name="box", paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [10.0, 0.0]]), width_m=3.0),),
                  obstacles=(Obstacle(shape="box", center=(3.0, 1.0), size_m=(0.4, 0.4)),))
    twist = np.array([1.2, 0.0, 0.4])
    pose = np.array([1.0, 0.0, 0.2])
    raw = SimSensors(world=world, seed=0).lidar(pose, 2.0, twist)
    clean = SimSensors(world=world, seed=0, lidar_config=LidarConfig(motion_distortion=False)).lidar(pose, 2.0, twist)
    fixed = motion_correct(raw.points_odom_m, raw.point_dt_s, pose, twist)
    before = np.abs(raw.points_odom_m - clean.points_odom_m).max()
    after = np.abs(fixed - clean.points_odom_m).max()
    assert before > 0.1 and after < 1e-3


def test_handle_reading_includes_encoder_offsets_and_quantisation(sensors):
    s = SimSensors(world=sensors.world, seed=0, handle_config=HandleSensorConfig(azimuth_zero_rad=0.3))
    true_az, true_el, _ = s.handle_angles()
    r = s.handle(1.0)
    q = 2 * math.pi / 4096
    assert abs(math.remainder(r.azimuth_rad - 0.3 - true_az, 2 * math.pi)) <= q
    assert abs(r.elevation_rad - true_el) <= q


def _standing_world(*xy: tuple[float, float]) -> World:
    """A wide straight path with people standing still at ``xy`` for the first 10 s."""
    peds = tuple(PedestrianTrack(times_s=np.array([0.0, 10.0]), xy=np.array([p, p]), radius_m=0.25) for p in xy)
    return World(name="standing", paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [12.0, 0.0]]),
                                              width_m=6.0),), pedestrians=peds)


def _points_near(p: np.ndarray, xy: tuple[float, float]) -> int:
    """LiDAR returns above the ground within 0.3 m of ``xy``."""
    return int(((np.hypot(p[:, 0] - xy[0], p[:, 1] - xy[1]) < 0.3) & (p[:, 2] > 0.1)).sum())


def test_pedestrians_are_seen_where_the_caller_puts_them():
    s = SimSensors(world=_standing_world((3.0, 0.0), (4.0, -1.5)), seed=0, scene=SceneConfig(image_noise_std=0.0))
    pose = np.zeros(3)
    moved = np.array([[3.0, 1.0, 0.25], [4.0, -1.5, 0.0]])  # the first stepped aside, the second is gone
    on_track = s.lidar(pose, 1.0).points_odom_m
    assert _points_near(on_track, (3.0, 0.0)) > 30 and _points_near(on_track, (4.0, -1.5)) > 30
    p = s.lidar(pose, 1.0, pedestrians=moved).points_odom_m
    assert _points_near(p, (3.0, 1.0)) > 30
    assert _points_near(p, (3.0, 0.0)) == 0 and _points_near(p, (4.0, -1.5)) == 0
    empty = s.camera_frame(pose, 1.0, pedestrians=np.zeros((2, 3))).image.astype(int)
    image = s.camera_frame(pose, 1.0, pedestrians=moved).image.astype(int)
    uv, ok = s.camera.project_body(np.array([[3.0, 1.0, 0.5], [3.0, 0.0, 0.5], [4.0, -1.5, 0.5]]))
    h, w = s.camera.shape
    assert ok.all() and (uv >= 0).all() and (uv[:, 0] < w).all() and (uv[:, 1] < h).all()
    (u_new, v_new), (u_old, v_old), (u_gone, v_gone) = uv.astype(int)
    assert np.abs(image[v_new, u_new] - empty[v_new, u_new]).max() > 40
    np.testing.assert_array_equal(image[v_old, u_old], empty[v_old, u_old])
    np.testing.assert_array_equal(image[v_gone, u_gone], empty[v_gone, u_gone])
    np.testing.assert_array_equal(s.camera_frame(pose, 1.0).image, s.camera_frame(pose, 1.0, pedestrians=np.array(
        [[3.0, 0.0, 0.25], [4.0, -1.5, 0.25]])).image)


def test_pedestrians_need_one_row_per_track():
    s = SimSensors(world=_standing_world((3.0, 0.0)), seed=0)
    with pytest.raises(ValueError, match=r"expected \(1, 3\)"):
        s.lidar(np.zeros(3), 1.0, pedestrians=np.zeros((2, 3)))


def test_handle_reading_reproduces_the_given_angles(sensors):
    s = SimSensors(world=sensors.world, seed=0, handle_config=HandleSensorConfig(elevation_zero_rad=-0.1))
    q = s.handle_config.resolution_rad
    az, el = handler_to_handle_angles(np.array([-0.6, -0.5]), 1.1, s.geometry)
    r = s.handle(2.0, (az, el, 1.1))
    assert abs(math.remainder(r.azimuth_rad - az, 2 * math.pi)) <= q
    assert abs(r.elevation_rad + 0.1 - el) <= q and r.length_m == 1.1 and r.stamp_s == 2.0
    np.testing.assert_allclose(s.handler_xy_world(np.array([1.0, 2.0, 0.0]), (az, el, 1.1)), [0.4, 1.5], atol=1e-9)
    assert s.handle(2.0) == s.handle(2.0, s.handle_angles())


def test_lidar_matches_the_per_ray_reference(sensors):
    pose, twist = np.array([3.5, 0.1, 0.3]), np.array([0.9, 0.0, 0.4])
    a, b = sensors.lidar(pose, 4.0, twist), ReferenceSimSensors(sensors).lidar(pose, 4.0, twist)
    assert len(a.points_odom_m) == len(b.points_odom_m)
    np.testing.assert_array_equal(a.point_dt_s, b.point_dt_s)
    err = np.linalg.norm(a.points_odom_m - b.points_odom_m, axis=1)
    # the others graze the foot of a wall, which the reference's march can step over onto the ground
    off = err > 1e-4
    assert off.mean() < 0.002 and err.max() < 0.05 and np.abs(b.points_odom_m[off, 2]).max() < 0.05


def test_camera_matches_the_per_ray_reference_and_noise_is_gaussian(sensors):
    clean = SimSensors(world=sensors.world, seed=3, scene=SceneConfig(image_noise_std=0.0))
    pose = np.array([3.5, 0.1, 0.3])
    a = clean.camera_frame(pose, 4.0).image.astype(int)
    b = ReferenceSimSensors(clean).camera_frame(pose, 4.0).image.astype(int)
    # differences: the foot of the walls (see above) and shirts, coloured by track instead of by cylinder
    assert (np.abs(a - b).max(axis=2) > 1).mean() < 0.005
    noise = sensors.camera_frame(pose, 4.0).image.astype(float) - a
    inside = (a > 20) & (a < 235)
    assert abs(noise[inside].std() - 3.0) < 0.1 and abs(noise[inside].mean()) < 0.1
    assert not np.array_equal(sensors.camera_frame(pose, 4.25).image, sensors.camera_frame(pose, 4.0).image)
