"""The go2 backend against a fake Go2 behind the library's own interface (``UnitreeWebRTCConnection``: connect,
the data channel's pub/sub, the video track), in the library's message shapes at the robot's rates, recording
every request it receives; and the real runtime driving it (``run_session``) with the handle on a loopback port.

The fake's rates: voxel map 7 Hz (the robot sends 5-8 Hz), pose 18 Hz (the paper's odometry rate; the topic's
own rate is not measured here), video 30 frames a second at 1280 x 720. Nothing here has met a real robot.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import logging
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest
import serial

from milo.calibrate import CameraCalibration
from milo.nav.controller import NavDecision
from milo.perception.camera import CameraIntrinsics, FisheyeModel, PinholeCamera
from milo.perception.pipeline import PerceptionPipeline
from milo.robot.base import BackendError, RealClock, backend_class
from milo.robot.go2 import (
    KEY_ENV,
    RTC_TOPIC,
    SPORT_CMD,
    Go2Backend,
    Go2Config,
    StampMapper,
    add_cli_arguments,
    library_message,
)
from milo.robot.handle import SerialHandle
from milo.runtime.dpad import Mode
from milo.runtime.session import SessionConfig, run_session

from .test_handle import BACK_RIGHT, FakeFirmware, counts_for

KEY = "0123456789abcdef0123456789ABCDEF"
RES_M = 0.05
GROUND_Z_M = -0.05
"""Where the fake's odom frame has the ground (the backend must take heights from the pose, not assume 0)."""
ROBOT_EPOCH_S = 1_746_565_669.0
"""The robot's clock at the fake's start (its stamps are Unix times)."""


# -- the library's error types, by name (the backend maps them by class name) ------------------------


class RobotBusyError(RuntimeError):
    pass


class AesKeyRequiredError(RuntimeError):
    pass


class AesKeyRejectedError(RuntimeError):
    def __init__(self, hex_key: str) -> None:  # the library's message shows the key's first 8 digits
        super().__init__(f"AES-128 key rejected by the robot (key={hex_key[:8]}…).")


class LocalSignalingPortError(RuntimeError):
    pass


class DataChannelTimeoutError(RuntimeError):
    pass


class NoSdpAnswerError(RuntimeError):
    pass


# -- the fake robot -----------------------------------------------------------------------------------


@dataclass
class Request:
    """One message the library would put on the data channel, and when the fake got it (backend clock)."""

    t_s: float
    message: dict[str, Any]


def _world_voxels() -> np.ndarray:
    """Voxel corners of a corridor along +x: 2.4 m wide, walls 1 m high, the ground between them."""
    xs = np.arange(-60, 800)
    ys = np.arange(-24, 24)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    ground = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size, int)])
    walls = [np.column_stack([gx.ravel(), np.full(gx.size, y), gz.ravel()])
             for y in (-24, 23) for gx, gz in [np.meshgrid(xs, np.arange(1, 21), indexing="ij")]]
    return np.concatenate([ground, *walls]) * RES_M + np.array([0.0, 0.0, GROUND_Z_M])


class FakeVideoFrame:
    """What aiortc's track gives: an ``av.VideoFrame`` holding decoded YUV 4:2:0, converted by
    ``to_ndarray(format=...)`` as PyAV does (so the conversion's cost is in the measurements)."""

    def __init__(self, i420: np.ndarray, pts: int) -> None:
        self._i420 = i420
        self.pts = pts
        self.height, self.width = i420.shape[0] * 2 // 3, i420.shape[1]

    def to_ndarray(self, format: str) -> np.ndarray:
        import cv2

        codes = {"rgb24": cv2.COLOR_YUV2RGB_I420, "bgr24": cv2.COLOR_YUV2BGR_I420}
        return cv2.cvtColor(self._i420, codes[format])


class FakeTrack:
    kind = "video"

    def __init__(self, robot: FakeGo2) -> None:
        self.robot = robot
        self._n = 0

    async def recv(self) -> FakeVideoFrame:
        self._n += 1
        await asyncio.sleep(1.0 / self.robot.video_fps)
        while not self.robot.link_up:
            await asyncio.sleep(0.05)
        return FakeVideoFrame(self.robot.image, self._n)


class FakeGo2:
    """A simulated Go2: state, motion (a Move is held for 1 s, StopMove ends it), rates, failures, and the
    record of every request; ``connection`` is the factory the backend is given."""

    lidar_hz = 7.0
    pose_hz = 18.0
    video_fps = 30.0

    def __init__(self, clock: RealClock, *, frozen_stamps: bool = False, connect_error: Exception | None = None,
                 hang_on_connect: bool = False) -> None:
        self.clock = clock
        self.frozen_stamps = frozen_stamps
        self.connect_error = connect_error
        self.hang_on_connect = hang_on_connect
        self.requests: list[Request] = []
        self.pose = np.array([0.0, 0.0, 0.1])
        self.velocity = np.zeros(3)
        self.move_until_s = -math.inf
        self.link_up = True
        self.muted: set[str] = set()
        """Streams the robot has stopped sending (the link stays up)."""
        self.garbled: set[str] = set()
        """Streams whose next message comes without its payload (then this stream is taken out again)."""
        self.move_status = 0
        """The status code the robot answers Move with (0: done)."""
        self.factory_calls: list[tuple[Go2Config, str | None]] = []
        self.connections = 0
        self.sent: dict[str, int] = {"lidar": 0, "odometry": 0}
        self.voxels = _world_voxels()
        import cv2

        rgb = (np.indices((720, 1280)).sum(axis=0) % 256).astype(np.uint8)[..., None].repeat(3, axis=2)
        self.image = cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_I420)
        """The camera's picture as the decoder gives it (I420, 1080 x 1280 bytes)."""

    def connection(self, config: Go2Config, aes_key: str | None) -> FakeConnection:
        self.factory_calls.append((config, aes_key))
        return FakeConnection(self)

    def record(self, message: dict[str, Any]) -> None:
        self.requests.append(Request(self.clock.now(), message))

    def requests_of(self, kind: str, topic: str | None = None) -> list[Request]:
        return [r for r in self.requests
                if r.message["type"] == kind and (topic is None or r.message["topic"] == topic)]

    def sport(self, api: str) -> list[Request]:
        return [r for r in self.requests_of("req", RTC_TOPIC["SPORT_MOD"])
                if r.message["data"]["header"]["identity"]["api_id"] == SPORT_CMD[api]]

    def moves(self) -> list[tuple[float, float, float, float]]:
        return [(r.t_s, *(json.loads(r.message["data"]["parameter"])[k] for k in "xyz")) for r in self.sport("Move")]

    def command(self, api_id: int, parameter: dict[str, float] | None) -> None:
        if api_id == SPORT_CMD["Move"]:
            self.velocity = np.array([parameter["x"], parameter["y"], parameter["z"]])
            self.move_until_s = self.clock.now() + 1.0
        elif api_id == SPORT_CMD["StopMove"]:
            self.velocity = np.zeros(3)

    def step(self, dt_s: float) -> None:
        v = self.velocity if self.clock.now() < self.move_until_s else np.zeros(3)
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        self.pose += dt_s * np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

    def robot_time_s(self) -> float:
        return ROBOT_EPOCH_S if self.frozen_stamps else ROBOT_EPOCH_S + self.clock.now() - 0.004

    def pose_message(self) -> dict[str, Any]:
        t = self.robot_time_s()
        x, y, yaw = self.pose
        return {"type": "msg", "topic": RTC_TOPIC["ROBOTODOM"],
                "data": {"header": {"stamp": {"sec": int(t), "nanosec": int((t % 1) * 1e9)}, "frame_id": "odom"},
                         "pose": {"position": {"x": x, "y": y, "z": GROUND_Z_M + 0.32},
                                  "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}}}

    def lidar_message(self) -> dict[str, Any]:
        """``rt/utlidar/voxel_map_compressed`` after the library's native decoder: voxel corners in odom."""
        origin = np.floor(self.pose[:2] / RES_M) * RES_M - 64 * RES_M
        lo = np.array([*origin, GROUND_Z_M])
        hi = lo + np.array([128, 128, 38]) * RES_M
        pts = self.voxels[((self.voxels >= lo - 1e-9) & (self.voxels < hi - 1e-9)).all(axis=1)]
        return {"type": "msg", "topic": RTC_TOPIC["ULIDAR_ARRAY"],
                "data": {"frame_id": "odom", "stamp": self.robot_time_s(), "resolution": RES_M, "src_size": 77824,
                         "origin": [float(v) for v in lo], "width": [128, 128, 38], "data": {"points": pts}}}


class FakePubSub:
    """``WebRTCDataChannelPubSub``: what it sends is recorded in the library's wire format."""

    def __init__(self, robot: FakeGo2) -> None:
        self.robot = robot
        self.subscriptions: dict[str, Any] = {}
        self._ids = itertools.count(1)

    def subscribe(self, topic: str, callback: Any = None) -> None:
        if callback:
            self.subscriptions[topic] = callback
        self.robot.record({"type": "subscribe", "topic": topic})

    def publish_without_callback(self, topic: str, data: Any = None, msg_type: str | None = None) -> None:
        message = {"type": msg_type or "msg", "topic": topic}
        if data is not None:
            message["data"] = data
        self.robot.record(message)

    async def publish_request_new(self, topic: str, options: dict[str, Any]) -> dict[str, Any]:
        identity = {"id": next(self._ids), "api_id": options["api_id"]}
        parameter = options.get("parameter", "")
        payload = {"header": {"identity": identity},
                   "parameter": parameter if isinstance(parameter, str) else json.dumps(parameter)}
        self.robot.record({"type": "req", "topic": topic, "data": payload})
        code = self.robot.move_status if options["api_id"] == SPORT_CMD["Move"] else 0
        if code == 0:
            self.robot.command(options["api_id"], options.get("parameter"))
        return {"type": "res", "topic": topic, "data": {"header": {"identity": identity, "status": {"code": code}},
                                                        "data": ""}}


class FakeDataChannel:
    def __init__(self, robot: FakeGo2) -> None:
        self.robot = robot
        self.pub_sub = FakePubSub(robot)
        self.data_channel_opened = False
        self.decoder = "libvoxel"

    async def disableTrafficSaving(self, switch: bool) -> bool:
        self.robot.record({"type": "rtc_inner_req", "topic": "",
                           "data": {"req_type": "disable_traffic_saving", "instruction": "on" if switch else "off"}})
        return True

    def set_decoder(self, decoder_type: str) -> None:
        assert decoder_type in ("libvoxel", "native")
        self.decoder = decoder_type


class FakeVideoChannel:
    def __init__(self, robot: FakeGo2) -> None:
        self.robot = robot
        self.track_callbacks: list[Any] = []
        self.task: asyncio.Task[None] | None = None

    def add_track_callback(self, callback: Any) -> None:
        self.track_callbacks.append(callback)

    def switchVideoChannel(self, switch: bool) -> None:
        self.robot.record({"type": "vid", "topic": "", "data": "on" if switch else "off"})
        if switch:
            self.task = asyncio.get_running_loop().create_task(self._on_track(FakeTrack(self.robot)))

    async def _on_track(self, track: FakeTrack) -> None:
        """The library's ``on_track``: the first frame is discarded, then the callbacks get the track."""
        await track.recv()
        for callback in self.track_callbacks:
            await callback(track)


class FakeConnection:
    """``UnitreeWebRTCConnection`` on the fake robot."""

    class _PeerConnection:
        connectionState = "new"

    def __init__(self, robot: FakeGo2) -> None:
        self.robot = robot
        self.isConnected = False
        self.pc: FakeConnection._PeerConnection | None = None
        self._tasks: list[asyncio.Task[None]] = []

    async def connect(self) -> None:
        robot = self.robot
        if robot.hang_on_connect:
            await asyncio.sleep(3600)
        if robot.connect_error is not None:
            raise robot.connect_error
        if not robot.link_up:
            raise LocalSignalingPortError("Robot at 192.168.8.181 is not exposing a signaling port")
        await asyncio.sleep(0.05)
        self.pc = self._PeerConnection()
        self.pc.connectionState = "connected"
        self.datachannel = FakeDataChannel(robot)
        self.video = FakeVideoChannel(robot)
        self.datachannel.data_channel_opened = True
        self.isConnected = True
        robot.connections += 1
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._emit("odometry", RTC_TOPIC["ROBOTODOM"], robot.pose_hz)),
                       loop.create_task(self._emit("lidar", RTC_TOPIC["ULIDAR_ARRAY"], robot.lidar_hz))]

    async def _emit(self, stream: str, topic: str, hz: float) -> None:
        robot, period = self.robot, 1.0 / hz
        next_t = time.monotonic()
        while True:
            next_t += period
            await asyncio.sleep(max(next_t - time.monotonic(), 0.0))
            if stream == "odometry":
                robot.step(period)
            callback = self.datachannel.pub_sub.subscriptions.get(topic)
            if robot.link_up and stream not in robot.muted and callback is not None:
                message = robot.pose_message() if stream == "odometry" else robot.lidar_message()
                if stream in robot.garbled:
                    robot.garbled.discard(stream)
                    message = {"type": "msg", "topic": topic, "data": {"frame_id": "odom"}}
                callback(message)
                robot.sent[stream] += 1

    async def disconnect(self) -> None:
        for t in self._tasks:
            t.cancel()
        if self.video is not None and getattr(self.video, "task", None) is not None:
            self.video.task.cancel()
        self.isConnected = False
        if self.pc is not None:
            self.pc.connectionState = "closed"

    video: FakeVideoChannel | None = None


# -- fixtures -----------------------------------------------------------------------------------------


SMALL_CAMERA = PinholeCamera(intrinsics=CameraIntrinsics(width_px=300, height_px=134, fx_px=150.0, fy_px=150.0,
                                                         cx_px=150.0, cy_px=67.0))
RAW = FisheyeModel(matrix=np.array([[520.0, 0.0, 640.0], [0.0, 520.0, 360.0], [0.0, 0.0, 1.0]]),
                   distortion=np.array([0.05, 0.01, 0.0, 0.0]), raw_size_px=(1280, 720))


@pytest.fixture
def camera_file(tmp_path):
    return str(CameraCalibration(fisheye=RAW, camera=SMALL_CAMERA, rms_px=0.3, images=20).save(tmp_path / "cam.yaml"))


@pytest.fixture
def no_key(monkeypatch, tmp_path):
    monkeypatch.delenv(KEY_ENV, raising=False)
    return str(tmp_path / "no_key")


@dataclass
class Rig:
    """A fake robot, its backend, the handle's fake firmware on a loopback port, and a script of actions timed
    from the moment the runtime is first ready (after its warm-up, which loads compiled kernels)."""

    robot: FakeGo2
    backend: Go2Backend
    firmware: FakeFirmware
    clock: RealClock
    actions: list[tuple[float, str, Any]] = field(default_factory=list)
    t0: float | None = None
    """When the runtime was first ready (backend clock)."""
    ran: dict[str, float] = field(default_factory=dict)
    """When each named action really ran (backend clock)."""
    end_s: float = math.inf
    finished: bool = False

    def at(self, t_s: float, action: Any, name: str = "") -> None:
        """Run ``action`` ``t_s`` after the runtime is first ready."""
        self.actions.append((t_s, name, action))

    def press(self, t_s: float, name: str = "", button: str = "center") -> None:
        self.at(t_s, lambda: self.firmware.press(button), name)

    def on_step(self, runtime: Any, now_s: float) -> None:
        if self.t0 is None:
            if not runtime.ready:
                return
            self.t0 = now_s
        while self.actions and self.t0 + self.actions[0][0] <= now_s:
            _, name, action = self.actions.pop(0)
            self.ran[name] = self.clock.now()
            action()
        self.finished = now_s >= self.t0 + self.end_s

    def session(self, end_s: float, sinks: tuple[Any, ...] = ()) -> Any:
        """Run the script on the real runtime; the session ends ``end_s`` after the runtime was ready."""
        self.actions.sort(key=lambda a: a[0])
        self.end_s = end_s
        health = self.backend.health
        self.backend.health = lambda: replace(health(), finished=self.finished)
        return run_session(self.backend, Forward(), PerceptionPipeline(),
                           SessionConfig(max_duration_s=end_s + 60.0, auto_resume_s=None), sinks=sinks,
                           on_step=self.on_step)


@pytest.fixture
def rig(camera_file, no_key):
    clock = RealClock()
    port = serial.serial_for_url("loop://", timeout=0)
    az, el = counts_for(BACK_RIGHT, -2.5, 0.5)
    firmware = FakeFirmware(port, azimuth_counts=az, elevation_counts=el).start()
    robot = FakeGo2(clock)
    backend = Go2Backend(Go2Config(ip="192.168.8.181", key_file=no_key, camera_calibration=camera_file),
                         clock=clock, handle=SerialHandle(port, clock=clock, calibration=BACK_RIGHT),
                         connection_factory=robot.connection)
    yield Rig(robot, backend, firmware, clock)
    firmware.stop()
    backend.close()


class Forward:
    """A controller that always asks for 0.5 m/s straight on."""

    name = "forward"
    takes_turn_requests = False

    def reset(self) -> None:
        pass

    def decide(self, inp: Any) -> NavDecision:
        return NavDecision(twist=np.array([0.5, 0.0, 0.0]))

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


def _first_after(requests: list[Request], t_s: float) -> float | None:
    return next((r.t_s for r in requests if r.t_s >= t_s), None)


# -- the module and the library ------------------------------------------------------------------------


def test_importing_the_backend_needs_no_robot_library():
    code = ("import sys, milo.robot.go2, milo.robot.handle; "
            "print(','.join(m for m in ('unitree_webrtc_connect', 'sounddevice', 'aiortc', 'serial', 'smbus2') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
    assert backend_class("go2") is Go2Backend


def test_the_protocol_constants_are_the_librarys():
    constants = pytest.importorskip("unitree_webrtc_connect.constants", exc_type=ImportError)
    for name, topic in RTC_TOPIC.items():
        assert constants.RTC_TOPIC[name] == topic
    for name, api in SPORT_CMD.items():
        assert constants.SPORT_CMD[name] == api


def test_stamps_move_onto_our_clock_and_frozen_ones_give_the_receive_time():
    m = StampMapper(frozen_count=3)
    assert m.map(1000.0, 5.010) == pytest.approx(5.010)
    assert m.map(1000.1, 5.130) == pytest.approx(5.110, abs=1e-3)  # 20 ms more transport delay: the stamp keeps it
    assert m.map(1000.2, 5.205) == pytest.approx(5.205)  # a quicker one lowers the offset
    for k in range(4):
        m.map(1000.2, 5.3 + 0.05 * k)
    assert m.frozen and m.map(1000.2, 6.0) == 6.0
    assert m.map(1000.5, 6.1) == pytest.approx(6.1, abs=0.01) and not m.frozen  # the clock jumped: re-anchored


# -- streams, without the runtime ------------------------------------------------------------------------


def test_it_subscribes_converts_every_stream_at_its_rate_within_5_ms(camera_file, no_key):
    clock = RealClock()
    robot = FakeGo2(clock)
    backend = Go2Backend(Go2Config(ip="192.168.8.181", key_file=no_key, camera_calibration=camera_file), clock=clock,
                         connection_factory=robot.connection)
    backend.start()
    try:
        t0 = clock.now()
        time.sleep(3.0)
        elapsed = clock.now() - t0
        odo, scan, frame = backend.odometry(), backend.lidar(), backend.camera()
    finally:
        backend.close()
    kinds = [(r.message["type"], r.message["topic"]) for r in robot.requests]
    assert kinds[:6] == [("rtc_inner_req", ""), ("msg", RTC_TOPIC["ULIDAR_SWITCH"]),
                         ("subscribe", RTC_TOPIC["ULIDAR_ARRAY"]), ("subscribe", RTC_TOPIC["ROBOTODOM"]), ("vid", ""),
                         ("req", RTC_TOPIC["SPORT_MOD"])]  # the last: StopMove at close
    assert robot.requests[1].message["data"] == "on" and robot.requests[4].message["data"] == "on"
    assert robot.factory_calls[0][1] is None  # no key configured: none handed over
    rates = {s: backend.counts[s] / elapsed for s in ("odometry", "lidar", "camera")}
    assert rates["odometry"] == pytest.approx(18, rel=0.15) and rates["lidar"] == pytest.approx(7, rel=0.2)
    assert rates["camera"] == pytest.approx(4, rel=0.2)
    assert backend.counts["odometry"] >= robot.sent["odometry"] - 2
    assert backend.counts["lidar"] >= robot.sent["lidar"] - 1
    # conversions: the pose, heights above the ground, voxel centres, the rectified frame
    assert odo.pose == pytest.approx((*robot.pose[:2], robot.pose[2]), abs=1e-6)
    assert clock.now() - odo.stamp_s < 0.1
    z = scan.points_odom_m[:, 2]
    assert z.min() == pytest.approx(0.5 * RES_M, abs=1e-6) and z.max() == pytest.approx(1.0 + 0.5 * RES_M, abs=1e-5)
    assert scan.point_dt_s.shape == (len(z),) and not scan.point_dt_s.any()
    assert scan.sensor_origin_m[2] == 0.30 and abs(scan.points_odom_m[:, 1]).max() < 1.25
    assert frame.image.shape == (134, 300, 3) and frame.camera == SMALL_CAMERA
    latency_ms = {s: 1e3 * np.percentile(backend.conversion_s[s], [50, 95, 100])
                  for s in ("odometry", "lidar", "camera")}
    cpu_ms = {s: 1e3 * np.percentile(backend.conversion_cpu_s[s], [50, 95, 100]) for s in latency_ms}
    print("go2 conversion ms (p50, p95, max): wall", {s: np.round(v, 3).tolist() for s, v in latency_ms.items()},
          "thread CPU", {s: np.round(v, 3).tolist() for s, v in cpu_ms.items()})
    # wall times on this shared 2-core machine include other jobs' turns: the bound is on the conversion's CPU
    assert cpu_ms["odometry"][1] <= 5.0 and cpu_ms["lidar"][1] <= 5.0 and cpu_ms["camera"][0] <= 5.0


def test_full_size_frame_conversion_is_measured(tmp_path, no_key):
    """The paper's 900 x 400 view from the robot's 1280 x 720 frames (YUV -> RGB, fisheye remap), one OpenCV
    thread. On this 2-core machine it does not meet the 5 ms the small view meets: the guard is 10 ms of CPU."""
    import cv2

    cv2.setNumThreads(1)
    path = CameraCalibration(fisheye=RAW, camera=PinholeCamera(), rms_px=0.3, images=20).save(tmp_path / "c.yaml")
    clock = RealClock()
    robot = FakeGo2(clock)
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=no_key, camera_calibration=str(path), camera_hz=10.0),
                         clock=clock, connection_factory=robot.connection)
    backend.start()
    try:
        time.sleep(3.0)
    finally:
        backend.close()
    assert backend.camera().image.shape == (400, 900, 3)
    wall = 1e3 * np.percentile(backend.conversion_s["camera"], [50, 95, 100])
    cpu = 1e3 * np.percentile(backend.conversion_cpu_s["camera"], [50, 95, 100])
    print(f"go2 1280x720 -> 900x400 frame conversion ms (p50, p95, max): wall {np.round(wall, 2).tolist()}, "
          f"thread CPU {np.round(cpu, 2).tolist()} over {len(backend.conversion_s['camera'])} frames")
    assert cpu[0] <= 10.0


def test_frozen_robot_stamps_fall_back_to_the_receive_time(camera_file, no_key):
    clock = RealClock()
    robot = FakeGo2(clock, frozen_stamps=True)
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=no_key, camera="off"), clock=clock,
                         connection_factory=robot.connection)
    backend.start()
    try:
        stamps = []
        for _ in range(10):
            time.sleep(0.1)
            stamps.append(backend.odometry().stamp_s)
        lidar_age = clock.now() - backend.lidar().stamp_s
    finally:
        backend.close()
    assert all(b > a for a, b in itertools.pairwise(stamps)) and clock.now() - stamps[-1] < 0.2
    assert lidar_age < 0.3


def test_malformed_messages_are_skipped_and_counted(no_key):
    robot = FakeGo2(RealClock())
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=no_key, camera="off"), connection_factory=robot.connection)
    backend.start()
    try:
        time.sleep(0.5)
        robot.garbled |= {"odometry", "lidar"}
        time.sleep(0.5)
        fresh = backend.clock.now() - backend.odometry().stamp_s
    finally:
        backend.close()
    assert backend.counts["bad"] == 2 and fresh < 0.3 and backend.health().last_error is None


def test_a_refused_move_is_a_fault_naming_the_fix(no_key):
    robot = FakeGo2(RealClock())
    robot.move_status = 7002
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=no_key, camera="off"), connection_factory=robot.connection)
    backend.start()
    try:
        backend.send_velocity(0.3, 0.0, 0.0)
        time.sleep(0.2)
        health = backend.health()
        with pytest.raises(BackendError, match="refused Move"):
            backend.send_velocity(0.3, 0.0, 0.0)
        backend.stop()  # the runtime's halt: the next centre press may try again
        assert backend.health().connected
    finally:
        backend.close()
    assert not health.connected and "stand it up with the remote" in health.last_error


# -- failures -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("error", "fix"), [
    (RobotBusyError("Robot is connected by another WebRTC client."), "close it on the phone"),
    (AesKeyRequiredError("needs key"), f"set ${KEY_ENV}"),
    (AesKeyRejectedError(KEY), "fetch this robot's key again"),
    (LocalSignalingPortError("Robot at 10.0.0.2 is not exposing a signaling port"), "no robot answers at 10.0.0.2"),
    (DataChannelTimeoutError("Data channel setup timed out"), "another client may hold the link"),
    (NoSdpAnswerError("no SDP"), "switched on"),
    (ValueError("The provided serial number wasn't found on the network."), "pass --go2-ip instead"),
])
def test_each_library_failure_is_one_line_naming_the_fix_and_never_the_key(error, fix, no_key, monkeypatch, caplog):
    monkeypatch.setenv(KEY_ENV, KEY)
    robot = FakeGo2(RealClock(), connect_error=error)
    serial_number = "B42D2000XXXXXXXX" if isinstance(error, ValueError) else None
    backend = Go2Backend(Go2Config(ip=None if serial_number else "10.0.0.2", serial_number=serial_number,
                                   camera="off"), connection_factory=robot.connection)
    caplog.set_level(logging.DEBUG)
    with pytest.raises(BackendError) as e:
        backend.start()
    text = str(e.value)
    assert fix in text and "\n" not in text and text.startswith("go2: ")
    assert robot.factory_calls[0][1] == KEY  # the key reaches the library ...
    for where in (text, caplog.text, json.dumps(backend.describe()), str(backend.health())):
        assert KEY not in where and KEY[:8] not in where  # ... and nothing else


def test_unknown_failures_are_one_line_with_the_key_scrubbed():
    text = library_message(RuntimeError(f"handshake failed with key {KEY}\ntraceback..."), Go2Config(ip="10.0.0.2"),
                           (KEY,))
    assert KEY not in text and "<key>" in text and "\n" not in text and "RuntimeError" in text


def test_no_robot_answering_gives_up_after_the_timeout(no_key):
    robot = FakeGo2(RealClock(), hang_on_connect=True)
    backend = Go2Backend(Go2Config(ip="10.0.0.99", key_file=no_key, camera="off", connect_timeout_s=0.5),
                         connection_factory=robot.connection)
    t0 = time.monotonic()
    with pytest.raises(BackendError, match=r"no robot answered at 10\.0\.0\.99 .* within 0\.5 s"):
        backend.start()
    assert time.monotonic() - t0 < 3.0


def test_the_key_comes_from_the_environment_or_a_file_and_a_malformed_one_is_refused(tmp_path, monkeypatch, caplog):
    key_file = tmp_path / "key"
    key_file.write_text(KEY + "\n")
    key_file.chmod(0o644)
    monkeypatch.delenv(KEY_ENV, raising=False)
    robot = FakeGo2(RealClock())
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=str(key_file), camera="off"),
                         connection_factory=robot.connection)
    backend.start()
    backend.close()
    assert robot.factory_calls[-1][1] == KEY and "chmod 600" in caplog.text and KEY not in caplog.text
    assert backend.describe()["aes_key"] == str(key_file)
    monkeypatch.setenv(KEY_ENV, "not-a-key-" + KEY[:10])
    with pytest.raises(BackendError, match=f"the AES key in \\${KEY_ENV} is not 32 hexadecimal digits") as e:
        Go2Backend(Go2Config(ip="10.0.0.2", camera="off"), connection_factory=robot.connection).start()
    assert KEY[:10] not in str(e.value)


def _cli_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_cli_arguments(p)
    return p.parse_args(argv)


def test_from_cli_finds_every_missing_piece_before_the_robot_moves(camera_file, tmp_path, no_key, monkeypatch):
    import milo.robot.go2 as go2

    args = _cli_args(["--go2-ip", "10.0.0.2", "--go2-key-file", no_key, "--camera-calibration", camera_file,
                      "--handle-port", "loop://", "--handle-calibration", str(BACK_RIGHT.save(tmp_path / "h.yaml"))])
    monkeypatch.setattr(go2, "library_available", lambda: False)
    with pytest.raises(BackendError, match=r"pip install -e '\.\[go2\]'"):
        Go2Backend.from_cli(args, clock=RealClock())
    monkeypatch.setattr(go2, "library_available", lambda: True)
    backend = Go2Backend.from_cli(args, world=None, seed=0, episode=0, clock=None)
    assert isinstance(backend.clock, RealClock) and backend.config.ip == "10.0.0.2" and backend._loop is None
    assert isinstance(backend.handle_device, SerialHandle) and backend.handle_device.calibration == BACK_RIGHT
    for argv, message in [
        (["--go2-key-file", no_key, "--camera-calibration", camera_file], "say where the robot is"),
        (["--go2-ap", "--go2-key-file", no_key, "--camera-calibration", camera_file, "--handle-calibration",
          str(tmp_path / "h.yaml")], "no handle device: pass --handle-port"),
        (["--go2-ap", "--go2-key-file", no_key, "--camera-calibration", camera_file, "--handle-port", "loop://",
          "--handle-calibration", str(tmp_path / "none.yaml")], "run `milo calibrate handle"),
        (["--go2-ap", "--go2-key-file", no_key, "--camera-calibration", str(tmp_path / "none.yaml"), "--handle-port",
          "loop://", "--handle-calibration", str(tmp_path / "h.yaml")], "run `milo calibrate camera`"),
    ]:
        monkeypatch.delenv("MILO_HANDLE_PORT", raising=False)
        with pytest.raises(BackendError, match=message):
            Go2Backend.from_cli(_cli_args(argv), clock=RealClock())


# -- the runtime on the fake robot ------------------------------------------------------------------------


def test_the_runtime_walks_the_robot_with_move_at_the_control_rate_and_stops_it_at_exit(rig):
    rig.press(0.5)
    result = rig.session(3.5)
    rt, robot = result.runtime, rig.robot
    assert result.error is None and rt.errors == [], rt.errors
    walking = [m for m in robot.moves() if m[1] > 0]
    assert len(walking) >= 20 and all(m[1] <= 0.5 + 1e-9 and m[2] == 0.0 for m in walking)
    assert np.median(np.diff([m[0] for m in walking])) == pytest.approx(0.1, abs=0.02)  # the control rate
    sent = {round(c[1], 6) for c in rt.commands if c[1] > 0}
    assert {round(m[1], 6) for m in walking} <= sent  # the payload is what the runtime sent, unchanged
    assert robot.pose[0] > 0.5  # it walked
    end = next(s for s in rt.stops if s.why == "end of run")
    stops = robot.sport("StopMove")
    assert stops[-1].t_s >= walking[-1][0] and abs(_first_after(stops, walking[-1][0]) - end.t_s) <= 0.1
    assert robot.velocity.tolist() == [0.0, 0.0, 0.0]


def test_pause_and_fault_stops_reach_the_robot_within_one_control_period(rig):
    """Trials: three pauses, three faults that come from the robot and the handle (the voxel map stops, a pose
    is not finite, the handle's frames stop), and the exit; each from the runtime's call of ``stop()`` to the
    fake robot's receipt of StopMove."""
    robot, fw = rig.robot, rig.firmware
    for k in range(3):
        rig.press(0.5 + 2 * k)  # walk
        rig.press(1.5 + 2 * k)  # pause
    saved = []

    def lose_pose() -> None:
        saved.append(robot.pose.copy())
        robot.pose = robot.pose * np.nan

    faults = [("lidar_stale", lambda: robot.muted.add("lidar"), lambda: robot.muted.discard("lidar")),
              ("odometry_invalid", lose_pose, lambda: setattr(robot, "pose", saved[-1])),
              ("handle_stale", lambda: setattr(fw, "running", False), lambda: setattr(fw, "running", True))]
    for k, (_, begin, end) in enumerate(faults):
        t = 6.5 + 3.0 * k
        rig.press(t)  # walk again (after the previous fault has cleared)
        rig.at(t + 0.8, begin)
        rig.at(t + 1.8, end)
    calls: list[float] = []
    stop = rig.backend.stop

    def timed_stop() -> None:
        calls.append(rig.clock.now())
        stop()

    rig.backend.stop = timed_stop
    result = rig.session(16.0)
    whys = [s.why for s in result.runtime.stops]
    assert whys.count("paused") == 3 and {f[0] for f in faults} <= set(whys) and whys[-1] == "end of run", whys
    stops = robot.sport("StopMove")
    latencies = [_first_after(stops, t) - t for t in calls]
    print(f"go2 stop latencies s, stop() to the robot over {len(calls)} stops ({', '.join(whys)}): "
          f"max {max(latencies):.4f}, median {np.median(latencies):.4f}")
    assert len(calls) >= 7 and max(latencies) <= 0.1


class _StallingSink:
    """A sink that blocks the control loop once for ``stall_s`` (a runtime that hangs)."""

    def __init__(self, rig: Rig, after_s: float, stall_s: float) -> None:
        self.rig, self.after_s, self.stall_s = rig, after_s, stall_s
        self.stalled_at: float | None = None

    def command(self, t_s: float, requested: Any, sent: Any, interventions: Any) -> None:
        t0 = self.rig.t0
        if self.stalled_at is None and t0 is not None and t_s >= t0 + self.after_s and sent[0] > 0:
            self.stalled_at = t_s
            time.sleep(self.stall_s)


def test_a_stalled_runtime_is_stopped_by_the_backend_itself(rig):
    rig.press(0.5)
    sink = _StallingSink(rig, after_s=2.0, stall_s=1.2)
    rig.session(4.0, sinks=(sink,))
    robot = rig.robot
    assert rig.backend.counts["stall_stops"] == 1 and sink.stalled_at is not None
    stop = _first_after(robot.sport("StopMove"), sink.stalled_at)
    last_move = max(m[0] for m in robot.moves() if m[0] < stop)
    print(f"go2 stall stop: StopMove {stop - last_move:.3f} s after the last Move (deadman 0.3 s)")
    assert stop - last_move <= 0.3 + 0.05
    assert not [m for m in robot.moves() if stop < m[0] < sink.stalled_at + sink.stall_s - 0.05]


def test_a_dropped_link_stops_the_robot_and_it_walks_again_only_after_a_centre_press(rig):
    rig.press(0.5)
    rig.at(2.0, lambda: setattr(rig.robot, "link_up", False), "drop")
    rig.at(3.5, lambda: setattr(rig.robot, "link_up", True), "back")
    rig.press(7.0, "press")
    result = rig.session(8.5)
    rt, robot = result.runtime, rig.robot
    drop, back, press = rig.ran["drop"], rig.ran["back"], rig.ran["press"]
    assert any(s.why == "odometry_stale" and drop < s.t_s < drop + 0.5 for s in rt.stops)
    assert any(s.why == "disconnected" and drop < s.t_s < back for s in rt.stops)
    assert rig.backend.counts["reconnects"] == 1 and robot.connections == 2
    assert len(robot.requests_of("subscribe", RTC_TOPIC["ROBOTODOM"])) == 2  # subscribed again
    assert not [m for m in robot.moves() if drop + 0.3 < m[0] < press and m[1] > 0]  # stopped until the press
    assert any(tr.text.startswith("wait_resume") and back < tr.t_s < press for tr in rt.transitions)
    assert any(m[1] > 0 for m in robot.moves() if m[0] > press)
    assert rt.mode == Mode.WALKING


def test_the_handle_cable_pulled_mid_walk_stops_the_robot(rig):
    rig.press(0.5)
    rig.at(2.0, lambda: setattr(rig.firmware, "running", False), "pulled")
    result = rig.session(3.0)
    stop = next(s for s in result.runtime.stops if s.why == "handle_stale")
    # the last frame is read within one odometry period (55 ms), goes stale 0.25 s later, is seen within 55 ms
    assert rig.ran["pulled"] + 0.25 - 0.01 < stop.t_s < rig.ran["pulled"] + 0.25 + 0.15
    assert not [m for m in rig.robot.moves() if m[0] > stop.t_s and m[1] > 0]
