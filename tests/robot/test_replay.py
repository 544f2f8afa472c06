"""The replay backend: recorded messages come out in stamp order on a simulated clock, with their original
timing in real time, and the replay's commands are kept, never sent."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from milo.perception.camera import PinholeCamera
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry
from milo.robot.base import STREAMS, BackendError, LatestValues, RealClock, SimClock, Steppable, backend_class
from milo.robot.replay import ReplayBackend
from milo.runtime.record import Recorder
from milo.runtime.recording import read_recording

CAMERA = PinholeCamera()
IMAGE = np.full((400, 900, 3), 90, np.uint8)


def _scan(t_s: float) -> LidarScan:
    rng = np.random.default_rng(int(t_s * 1000))
    return LidarScan(points_odom_m=rng.normal(0, 2, (500, 3)).astype(np.float32),
                     point_dt_s=rng.uniform(-0.2, 0, 500).astype(np.float32), stamp_s=t_s,
                     sensor_origin_m=(t_s, 0.0, 0.3))


def _record(path, duration_s: float = 1.0, start_s: float = 0.0, config: dict | None = None) -> None:
    """A small run: odometry and handle 18 Hz, LiDAR 5 Hz, camera 4 Hz, two D-pad presses, handed over
    in an order other than the stamps' (as several loop threads would)."""
    with Recorder(path) as rec:
        rec.config(config if config is not None else {"starts_paused": True})
        for k in range(math.ceil(duration_s * 5)):
            rec.lidar(_scan(start_s + k / 5))
        for k in range(math.ceil(duration_s * 18)):
            t = start_s + k / 18
            rec.odometry(Odometry(pose=(0.9 * t, 0.0, 0.0), twist=(0.9, 0.0, 0.0), stamp_s=t))
            rec.handle(HandleReading(azimuth_rad=-2.4, elevation_rad=0.6, length_m=1.0, stamp_s=t))
        for k in range(math.ceil(duration_s * 4)):
            rec.camera(CameraFrame(image=IMAGE, camera=CAMERA, stamp_s=start_s + k / 4))
        rec.dpad(DpadPress(button="up", stamp_s=start_s + 0.61))
        rec.dpad(DpadPress(button="center", stamp_s=start_s + 0.3))
        rec.command(start_s + 0.1, (0.5, 0.0, 0.0), (0.4, 0.0, 0.0), ["slowed"])


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    _record(path, start_s=2.0)
    return read_recording(path)


def test_replay_is_the_registered_backend_and_names_its_file(recording):
    assert backend_class("replay") is ReplayBackend
    b = ReplayBackend(recording.path)
    assert b.describe()["path"] == str(recording.path) and b.describe()["backend"] == "replay"
    assert b.describe()["messages"] == 5 + 18 + 18 + 4 + 2


def test_advance_to_publishes_every_message_in_stamp_order_then_finishes(recording):
    b = ReplayBackend(recording)
    assert isinstance(b, Steppable) and isinstance(b.clock, SimClock)
    assert b.clock.now() == b.first_stamp_s == 2.0  # the clock gives the recorded stamps
    b.start()
    seen: list[tuple[float, str]] = []
    latest = dict.fromkeys(STREAMS)
    while math.isfinite(t := b.next_event_s()):
        assert t >= b.clock.now()
        b.clock.advance(t)  # what the simulated scheduler does
        b.advance_to(t)
        for stream in STREAMS:
            m = b.values.latest(stream)
            if m is not None and m is not latest[stream]:
                assert m.stamp_s == t and b.clock.now() - m.stamp_s == 0.0
                latest[stream] = m
                seen.append((m.stamp_s, stream))
        seen += [(p.stamp_s, "dpad") for p in b.drain_dpad()]
    assert [t for t, _ in seen] == sorted(t for t, _ in seen)
    assert len(seen) == 5 + 18 + 18 + 4 + 2
    assert [s for _, s in seen if s == "dpad"] == ["dpad"] * 2
    assert b.health().finished and b.health().connected
    last = b.lidar()
    np.testing.assert_array_equal(last.points_odom_m, recording.lidar[-1].points_odom_m)
    assert last == recording.lidar[-1] and b.camera().camera == CAMERA and b.camera().image.shape == (400, 900, 3)


def test_advance_to_publishes_a_whole_interval_at_once_in_order(recording):
    b = ReplayBackend(recording)
    b.clock.advance(2.65)
    b.advance_to(2.65)
    assert b.odometry().stamp_s == 2.0 + 11 / 18 and b.lidar().stamp_s == 2.6 and b.camera().stamp_s == 2.5
    assert [(p.button, p.stamp_s) for p in b.drain_dpad()] == [("center", 2.3), ("up", 2.61)]
    assert b.next_event_s() == 2.0 + 12 / 18 and not b.health().finished


def test_commands_are_kept_on_the_recorded_time_line_and_move_nothing(recording):
    b = ReplayBackend(recording)
    with b:
        b.clock.advance(2.5)
        b.send_velocity(0.3, 0.0, 0.1)
        b.stop()
    assert b.commands[:2] == [(2.5, 0.3, 0.0, 0.1), (2.5, "stop")]
    assert b.commands[-1] == (2.5, "stop") and not b.health().connected
    assert recording.commands[0].sent == (0.4, 0.0, 0.0)  # what the original run sent, to compare with


@pytest.mark.parametrize("config, paused", [({"starts_paused": False}, False), ({"starts_paused": True}, True),
                                            ({}, True)])
def test_a_replay_walks_at_once_only_if_the_original_run_did(tmp_path, config, paused):
    path = tmp_path / "run.mcap"
    _record(path, duration_s=0.2, config=config)
    assert ReplayBackend(path).starts_paused is paused


def test_clocks_that_would_break_staleness_checks_are_refused(recording):
    with pytest.raises(BackendError, match=r"after the first recorded stamp 2\.0 s"):
        ReplayBackend(recording, clock=SimClock(5.0))
    b = ReplayBackend(recording, clock=RealClock())
    with pytest.raises(BackendError, match="needs a SimClock"):
        b.advance_to(3.0)


class TimedValues(LatestValues):
    """Latest values that note the clock's time of every message put, to measure when the backend publishes."""

    def __init__(self, clock: RealClock) -> None:
        super().__init__()
        self.clock = clock
        self.puts: list[tuple[str, float, float]] = []
        """(stream, clock time of the put, message stamp)."""

    def put(self, stream, message) -> None:
        self.puts.append((stream, self.clock.now(), message.stamp_s))
        super().put(stream, message)


def test_real_time_replay_keeps_the_original_timing(recording):
    clock = RealClock()
    b = ReplayBackend(recording, clock=clock)
    b.values = values = TimedValues(clock)
    time.sleep(0.05)
    t_start = clock.now()
    b.start()
    assert b.wait_newer("lidar", -math.inf, timeout_s=1.0)
    deadline = time.monotonic() + 5.0
    while not b.health().finished and time.monotonic() < deadline:
        time.sleep(0.01)
    b.close()
    assert b.health().finished
    assert {s: sum(1 for p in values.puts if p[0] == s) for s in STREAMS} == {
        "odometry": 18, "handle": 18, "lidar": 5, "camera": 4}
    assert len(b.drain_dpad()) == 2
    first = values.puts[0][2]
    assert t_start <= first <= t_start + 0.05  # the first message at the clock's time at start
    offset = first - b.first_stamp_s
    originals = {"odometry": [m.stamp_s for m in recording.odometry], "lidar": [m.stamp_s for m in recording.lidar],
                 "handle": [m.stamp_s for m in recording.handle], "camera": recording.camera.stamps_s}
    for stream, _, stamp_s in values.puts:
        assert min(abs(t + offset - stamp_s) for t in originals[stream]) < 1e-9, stream  # re-based, spacing kept
    lags_s = np.array([put - stamp for _, put, stamp in values.puts])
    assert lags_s.min() > -1e-4  # never early
    # on time within a few ms (the percentile and the bound leave room for a loaded 2-core test machine)
    median, p90, worst = np.median(lags_s), np.percentile(lags_s, 90), lags_s.max()
    assert median < 1e-3 and p90 < 5e-3 and worst < 0.03, (median, p90, worst)
