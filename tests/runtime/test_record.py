"""The run recorder and its reader: exact round trips, a file Foxglove (mcap's seeking reader) opens, a file
that survives SIGKILL, clear errors for files that are not recordings, and a recorder that never blocks."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import Writer

from milo.perception.camera import CameraExtrinsics, PinholeCamera
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry
from milo.runtime.record import SCHEMAS, TOPICS, Recorder
from milo.runtime.recording import RecordingError, read_recording, recover
from milo.spec import Label

HERE = Path(__file__).resolve().parent
CAMERA = PinholeCamera()
TILTED = replace(CAMERA, extrinsics=CameraExtrinsics(position_m=(0.3, 0.01, 0.4), pitch_down_rad=0.3))


def _scan(rng: np.random.Generator, t_s: float, n: int = 2000) -> LidarScan:
    pts = rng.normal(0.0, 3.0, (n, 3)).astype(np.float32)
    pts[7] = np.nan  # recorded as given; the voxel map drops it later
    return LidarScan(points_odom_m=pts, point_dt_s=rng.uniform(-0.2, 0.0, n).astype(np.float32), stamp_s=t_s,
                     sensor_origin_m=(0.1 * t_s, -0.2, 0.30000000000000004))


def _image(k: int) -> np.ndarray:
    v, u = np.mgrid[0:400, 0:900]
    return np.stack([u * 0.25 + 10 * k, v * 0.5, 128 + 60 * np.sin(u / 40.0)], axis=-1).astype(np.uint8)


def _labels(k: int) -> np.ndarray:
    labels = np.full((200, 200), int(Label.WALKABLE), np.uint8)
    labels[:, : 10 + k] = Label.WALL
    labels[40:50, 60:70] = Label.PEDESTRIAN
    labels[95:105, 97:103] = Label.ROBOT
    return labels


def _record_everything(path: Path, **kw) -> dict:
    """Record two of every kind (stamps not exactly representable as ns included); return what was given."""
    rng = np.random.default_rng(0)
    given = {
        "config": {"controller": {"name": "milo_cnn_v10"}, "backend": {"backend": "sim", "seed": 3},
                   "starts_paused": False, "rates_hz": np.array([5.0, 18.0])},
        "lidar": [_scan(rng, 0.1 * 3), _scan(rng, 0.2 * 3)],
        "odometry": [Odometry(pose=(1.0, -2.5, 0.1 * 3), twist=(0.9, 0.0, -0.05), stamp_s=1 / 18),
                     Odometry(pose=(1.05, -2.5, math.pi), twist=(0.9, 0.1, 0.0), stamp_s=2 / 18)],
        "camera": [CameraFrame(image=_image(0), camera=CAMERA, stamp_s=0.25),
                   CameraFrame(image=_image(1), camera=CAMERA, stamp_s=0.5),
                   CameraFrame(image=_image(2), camera=TILTED, stamp_s=0.75)],
        "handle": [HandleReading(azimuth_rad=-2.4, elevation_rad=0.6000000000000001, length_m=1.1, stamp_s=1 / 18)],
        "dpad": [DpadPress(button="center", stamp_s=0.7), DpadPress(button="left", stamp_s=0.9)],
        "bev": [(0.25, _labels(0), ()), (0.5, _labels(5), ("camera stale", "no lidar"))],
        "commands": [(0.1, (0.2, 0.5, -0.1), (0.2, 0.3, -0.1), ["lateral clipped"]), (0.2, (0, 0, 0), (0, 0, 0), [])],
        "states": [(0.0, {"mode": "paused", "speed_mps": 0.9}), (0.7, {"mode": "walking", "turn": "none"})],
        "faults": [(0.8, {"stream": "lidar", "reason": "stale", "age_s": 0.61})],
        "events": [(0.7, "resumed", "info"), (0.8, "lidar stale: stopping", "error")],
        "truth": [(0.5, {"pose": [1.0, 2.0, 0.0], "collision": False})],
        "timing": [(0.25, {"policy_ms": np.float32(1.5)})],
    }
    with Recorder(path, **kw) as rec:
        rec.config(given["config"])
        for scan in given["lidar"]:
            rec.lidar(scan)
        for odo in given["odometry"]:
            rec.odometry(odo)
        for frame in given["camera"]:
            rec.camera(frame)
        for reading in given["handle"]:
            rec.handle(reading)
        for press in given["dpad"][::-1]:  # out of order: the reader sorts by stamp
            rec.dpad(press)
        for t_s, labels, degraded in given["bev"]:
            rec.bev(t_s, labels, degraded)
        for args in given["commands"]:
            rec.command(*args)
        for t_s, data in given["states"]:
            rec.state(t_s, data)
        for t_s, data in given["faults"]:
            rec.fault(t_s, data)
        for args in given["events"]:
            rec.event(*args)
        for t_s, data in given["truth"]:
            rec.truth(t_s, data)
        for t_s, data in given["timing"]:
            rec.json("/perception/timing", t_s, data)
    return given


@pytest.mark.parametrize("compress", [False, True])
def test_every_message_kind_round_trips(tmp_path, compress):
    path = tmp_path / "run.mcap"
    given = _record_everything(path, compress=compress)
    rec = read_recording(path)
    assert not rec.truncated and rec.warnings == []
    assert rec.config == {**given["config"], "rates_hz": [5.0, 18.0]}
    assert len(rec.lidar) == 2
    for got, want in zip(rec.lidar, given["lidar"], strict=True):
        np.testing.assert_array_equal(got.points_odom_m, want.points_odom_m)
        assert got.points_odom_m.dtype == np.float32 and got.point_dt_s.dtype == np.float32
        np.testing.assert_array_equal(got.point_dt_s, want.point_dt_s)
        assert (got.stamp_s, got.sensor_origin_m) == (want.stamp_s, want.sensor_origin_m)
    assert rec.odometry == given["odometry"]
    assert rec.handle == given["handle"]
    assert rec.dpad == given["dpad"]
    assert len(rec.camera) == 3
    for got, want in zip(rec.camera, given["camera"], strict=True):
        assert got.stamp_s == want.stamp_s and got.camera == want.camera
        assert got.image.shape == want.image.shape and got.image.dtype == np.uint8
        assert np.abs(got.image.astype(int) - want.image).mean() < 2.0
    assert [b.t_s for b in rec.bev] == [0.25, 0.5]
    for got, (_, labels, degraded) in zip(rec.bev, given["bev"], strict=True):
        np.testing.assert_array_equal(got.labels, labels)
        assert got.degraded == degraded
    assert [(c.t_s, c.requested, c.sent, list(c.interventions)) for c in rec.commands] == [
        (t, tuple(map(float, r)), tuple(map(float, s)), i) for t, r, s, i in given["commands"]]
    assert [(s.t_s, s.data) for s in rec.states] == given["states"]
    assert [(s.t_s, s.data) for s in rec.faults] == given["faults"]
    assert [(e.t_s, e.text, e.level) for e in rec.events] == given["events"]
    assert [(s.t_s, s.data) for s in rec.truth] == given["truth"]
    assert [(s.t_s, s.data) for s in rec.other["/perception/timing"]] == [(0.25, {"policy_ms": 1.5})]
    assert rec.stats["dropped"] == {} and rec.stats["encode_errors"] == {}
    assert rec.stats["messages"]["/lidar"] == 2 and rec.stats["writer_cpu_s"] > 0


def test_the_file_opens_with_the_seeking_reader_with_foxglove_schemas(tmp_path):
    path = tmp_path / "run.mcap"
    _record_everything(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert {k: v for k, v in topics.items() if k in TOPICS} == {k: TOPICS[k] for k in topics if k in TOPICS}
        assert topics["/perception/timing"] == "milo.Json"
        names = set(topics.values())
        assert {"foxglove.PointCloud", "foxglove.CompressedImage", "foxglove.CameraCalibration",
                "foxglove.FrameTransform", "foxglove.Log"} <= names
        assert all(summary.schemas[c.schema_id].encoding == "jsonschema" and c.message_encoding == "json"
                   for c in summary.channels.values())
        assert {json.loads(s.data)["title"] for s in summary.schemas.values()} == names
        assert summary.chunk_indexes and summary.statistics.message_count > 0
        meta = next(m for m in reader.iter_metadata() if m.name == "milo")  # through the metadata index
        assert meta.metadata["format"] == "milo.recording/1"
        by_topic: dict[str, list] = {}
        for _, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
    cloud = by_topic["/lidar"][0]
    assert cloud["frame_id"] == "odom" and cloud["point_stride"] == 16
    assert [f["name"] for f in cloud["fields"]] == ["x", "y", "z", "dt"]
    assert by_topic["/camera/image"][0]["format"] == "jpeg" and by_topic["/bev"][0]["format"] == "png"
    assert len(by_topic["/camera/calibration"]) == 2  # written when the camera changes, not per frame
    tf = {(t["parent_frame_id"], t["child_frame_id"]) for t in by_topic["/tf"]}
    assert tf == {("odom", "base_link"), ("base_link", "camera")}
    odom_tf = next(t for t in by_topic["/tf"] if t["child_frame_id"] == "base_link")
    assert odom_tf["timestamp"] == {"sec": 0, "nsec": 55_555_556}
    q = odom_tf["rotation"]
    assert math.isclose(2 * math.atan2(q["z"], q["w"]), 0.1 * 3)
    assert set(SCHEMAS) >= names


def test_a_process_killed_mid_run_leaves_all_but_its_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, str(HERE / "realistic_stream.py"), str(path), "60"],
                            stdout=subprocess.PIPE, text=True)
    handed: dict[str, float] = {}
    try:
        for line in proc.stdout:
            stream, t_s = line.split()
            handed[stream] = float(t_s)
            if float(t_s) >= 3.0:
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL and handed["lidar"] >= 2.8
    rec = read_recording(path)
    assert rec.truncated and "cut short" in rec.warnings[0] and "recovered" in rec.warnings[0]
    assert rec.config["starts_paused"] is True
    got = {"lidar": rec.lidar, "camera": rec.camera, "odometry": rec.odometry, "handle": rec.handle,
           "bev": rec.bev, "command": rec.commands}
    for stream, messages in got.items():
        stamps = [getattr(m, "stamp_s", None) or getattr(m, "t_s", 0.0) for m in messages]
        hz = {"lidar": 5, "camera": 4, "odometry": 18, "handle": 18, "bev": 4, "command": 10}[stream]
        assert np.allclose(stamps, np.arange(len(stamps)) / hz), stream  # nothing missing before the cut
        assert stamps[-1] >= handed[stream] - 1.0, (stream, stamps[-1], handed[stream])
    assert rec.lidar[-1].points_odom_m.shape == (32_000, 3)
    assert rec.camera[-1].image.shape == (400, 900, 3)

    fixed = tmp_path / "recovered.mcap"
    n = recover(path, fixed)
    with open(fixed, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == n
    again = read_recording(fixed)
    assert not again.truncated and len(again.lidar) == len(rec.lidar) and len(again.camera) == len(rec.camera)


def test_a_running_recording_reaches_the_file_within_the_flush_interval(tmp_path):
    path = tmp_path / "live.mcap"
    with Recorder(path, flush_interval_s=0.2) as rec:
        rec.config({})
        for k in range(3):
            rec.odometry(Odometry(pose=(0.1 * k, 0.0, 0.0), twist=(0.9, 0.0, 0.0), stamp_s=k / 18))
        time.sleep(0.6)  # low traffic: nothing else comes to close the chunk
        live = read_recording(path)
    assert live.truncated and [o.stamp_s for o in live.odometry] == [0.0, 1 / 18, 2 / 18]
    assert not read_recording(path).truncated


def test_a_cut_file_gives_its_first_part_with_a_warning_and_recovers(tmp_path):
    path = tmp_path / "run.mcap"
    with Recorder(path, flush_interval_s=1e-3) as rec:
        rec.config({})
        rng = np.random.default_rng(1)
        for k in range(20):
            rec.lidar(_scan(rng, k / 5))
            time.sleep(0.003)  # let every scan land in a chunk of its own
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rec = read_recording(cut)
    assert rec.truncated and 5 <= len(rec.lidar) < 20
    n = len(rec.lidar) + 1  # and the config message
    assert f"recovered {n} messages" in rec.warnings[0] and str(cut) in rec.warnings[0]
    assert [s.stamp_s for s in rec.lidar] == [k / 5 for k in range(len(rec.lidar))]
    fixed = tmp_path / "fixed.mcap"
    assert recover(cut, fixed) == n
    with open(fixed, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == n
    streamed = 0
    with open(cut, "rb") as f, pytest.raises(EndOfFile):  # mcap's own stream reader gives as many, then stops
        for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
            streamed += 1
    assert streamed == n


def _plain_mcap(path: Path, metadata: dict[str, str] | None) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        if metadata is not None:
            w.add_metadata("milo", metadata)
        w.finish()


@pytest.mark.parametrize("content, expected", [
    (b"", "empty"),
    (b"not an mcap file at all\n" * 10, "not an MCAP file"),
    (b"\x89MCA", "not an MCAP file"),
    (None, "no 'milo' metadata"),
    ({"format": "milo.recording/2", "config": "{}"}, "'milo.recording/2'; expected 'milo.recording/1'"),
])
def test_files_that_are_not_recordings_give_a_one_line_error(tmp_path, content, expected):
    path = tmp_path / "bad.mcap"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        _plain_mcap(path, content)
    with pytest.raises(RecordingError, match=expected) as err:
        read_recording(path)
    assert isinstance(err.value, ValueError) and str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_full_queue_drops_and_counts_and_never_blocks(tmp_path):
    path = tmp_path / "flood.mcap"
    scan = _scan(np.random.default_rng(2), 0.0, n=32_000)
    calls_s = []
    with Recorder(path, queue_len=4) as rec:
        rec.config({})
        for k in range(300):
            t0 = time.perf_counter()
            rec.lidar(replace(scan, stamp_s=k / 5))
            calls_s.append(time.perf_counter() - t0)
        dropped = rec.dropped["/lidar"]
    assert dropped > 100 and max(calls_s) < 0.05 and np.median(calls_s) < 1e-3
    got = read_recording(path)
    assert got.stats["dropped"] == {"/lidar": dropped}
    assert len(got.lidar) == got.stats["messages"]["/lidar"] == 300 - dropped
    rec.lidar(scan)  # after close: counted, never raised
    assert rec.dropped["/lidar"] == dropped + 1


def test_bad_messages_are_counted_and_the_rest_recorded(tmp_path):
    path = tmp_path / "bad.mcap"
    with Recorder(path) as rec:
        rec.config({})
        rec.bev(0.0, np.zeros((2, 2, 3), np.uint8))
        rec.odometry(Odometry(pose=(0.0, 0.0, 0.0), twist=(0.0, 0.0, 0.0), stamp_s=float("nan")))
        rec.state(0.1, {"thing": object()})
        rec.state(0.2, {"mode": "fault", "age_s": float("inf")})
        with pytest.raises(ValueError, match="log level"):
            rec.event(0.0, "x", level="loud")
        with pytest.raises(ValueError, match="topic"):
            rec.json("/lidar", 0.0, {})
    got = read_recording(path)
    assert got.stats["encode_errors"] == {"/bev": 1, "/odom": 1, "/state": 1}
    assert [(s.t_s, s.data) for s in got.states] == [(0.2, {"mode": "fault", "age_s": float("inf")})]
