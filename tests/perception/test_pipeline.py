"""The assembled pipeline closed-loop on a scenario's synthetic sensors, its degraded flags, and
``milo perceive`` writing its JSON report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from milo.cli import main
from milo.eval.perception import PerceptionEvalConfig, iou, run_scenario
from milo.perception.errors import TimestampError
from milo.perception.pipeline import PerceptionPipeline
from milo.perception.types import HandleReading, LidarScan
from milo.spec import Label


@pytest.fixture(scope="module")
def short_run(demo_world):
    return run_scenario(demo_world, config=PerceptionEvalConfig(duration_s=2.5, warmup_s=1.5))


def test_closed_loop_bev_matches_the_simulator(short_run):
    s = short_run["summary"]
    assert s["iou_walls_obstacles_mean"] >= 0.8
    assert s["iou_walkable_mean"] >= 0.6
    assert s["handler_error_m_max"] < 0.01
    for stage in ("voxel_update", "segmentation", "floor_projection", "fusion"):
        assert short_run["timings_ms"][stage]["n"] > 0
    assert "segmentation: weight-free ground-seed" in short_run["steps"][-1]["degraded"]


def test_iou_of_a_layer():
    a = np.zeros((4, 4), np.uint8)
    b = np.zeros((4, 4), np.uint8)
    a[:2] = Label.WALL
    b[1:3] = Label.OBJECT
    assert iou(a, b, (Label.WALL, Label.OBJECT)) == pytest.approx(1 / 3)
    assert iou(a, b, (Label.PEDESTRIAN,)) is None


def test_missing_stale_and_bad_inputs_are_flagged(demo_sensors):
    pipe = PerceptionPipeline()
    pose = np.array([2.0, 0.0, 0.0])
    out = pipe.bev(pose, 1.0)
    assert {"lidar missing or stale", "camera missing or stale", "handle missing or stale"} <= set(out.degraded)
    assert (out.labels == Label.ROBOT).any() and not (out.labels == Label.WALL).any()
    pipe.on_lidar(demo_sensors.lidar(pose, 1.0), pose)
    pipe.on_camera(demo_sensors.camera_frame(pose, 1.0), pose)
    pipe.on_handle(demo_sensors.handle(1.0))
    ok = pipe.bev(pose, 1.0)
    assert not any("stale" in r for r in ok.degraded) and (ok.labels == Label.HANDLER).any()
    pipe.on_handle(HandleReading(azimuth_rad=0.0, elevation_rad=0.5, length_m=1.0, stamp_s=1.05))
    bad = pipe.bev(pose, 1.05)
    assert any(r.startswith("handle:") and "points forward" in r for r in bad.degraded)
    assert not (bad.labels == Label.HANDLER).any()
    empty = LidarScan(points_odom_m=np.zeros((0, 3), np.float32), point_dt_s=np.zeros(0, np.float32), stamp_s=1.6,
                      sensor_origin_m=(2.28, 0.0, 0.3))
    pipe.on_lidar(empty, pose)
    assert "lidar: empty scan" in pipe.bev(pose, 1.7).degraded
    with pytest.raises(TimestampError):
        pipe.on_camera(demo_sensors.camera_frame(pose, 0.5), pose)


def test_milo_perceive_writes_the_report(tmp_path):
    out = tmp_path / "perceive.json"
    pics = tmp_path / "pics"
    rc = main(["perceive", "--scenario", "demo_crossing", "--json", str(out), "--duration-s", "0.75",
               "--warmup-s", "0", "--detector", "lidar", "--pictures", str(pics)])
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["scenario"] == "demo_crossing" and report["pipeline"]["segmenter"] == "ground-seed"
    assert {"iou_walls_obstacles_mean", "iou_walkable_mean", "pedestrian_error_m_mean"} <= set(report["summary"])
    assert sorted(p.name for p in pics.iterdir()) == [
        "bev_fused_vs_sim.png", "camera.png", "detections.png", "mask.png", "voxel_map.png"]


def test_tracked_pedestrians_are_predicted_to_the_bev_time():
    from milo.robot.sim_sensors import SimSensors
    from milo.world.model import Path, PedestrianTrack, World

    track = PedestrianTrack(times_s=np.array([0.0, 10.0]), xy=np.array([[6.0, 1.0], [6.0, -9.0]]))  # 1 m/s to the right
    world = World(name="crossing", paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [10.0, 0.0]]),
                                               width_m=6.0),), pedestrians=(track,))
    sensors = SimSensors(world=world, seed=0)
    pipe = PerceptionPipeline()
    pose = np.array([3.0, 0.0, 0.0])
    for t in (0.2, 0.4, 0.6, 0.8):
        pipe.on_lidar(sensors.lidar(pose, t), pose)
    (p,) = pipe.lidar_objects.pedestrians
    assert p.velocity_mps[1] == pytest.approx(-1.0, abs=0.25)
    (q,) = pipe.bev(pose, 0.95).pedestrians
    assert np.linalg.norm(np.array(q.xy_m) - track.position(0.95)) < 0.08
