"""The ``go2`` backend: a Unitree Go2 Air or Pro over WebRTC (``unitree-webrtc-connect``, the ``[go2]`` extra).

Connection: the robot's own Wi-Fi (AP mode, 192.168.12.1) or the local network, by IP or by serial number
(found by multicast), with the per-robot AES key that firmware 1.1.15 and later require, read from
``$MILO_GO2_AES_KEY`` or a key file (one line of 32 hex digits). The key is handed to the library only: it is
never logged, recorded, described or part of an error message.

The library is asyncio; its event loop runs in a thread of this backend and every message is converted there
on arrival, stamped on the backend's clock, into ``self.values``:

- ``rt/utlidar/voxel_map_compressed`` (native decoder: voxel corners in odom, the robot's accumulated local map
  of 128 x 128 x 38 voxels, 5-8 Hz) -> ``LidarScan`` of voxel centres, heights above the ground under the robot
  (the pose's height minus ``body_height_m``); a map is not a sweep, so every point's ``point_dt_s`` is 0;
- ``rt/utlidar/robot_pose`` (``header.stamp {sec, nanosec}``, ``pose.position``, ``pose.orientation``) ->
  ``Odometry``: yaw from the quaternion, the twist from the poses of the last 0.1 s, stamps moved from the
  robot's clock onto ours (``StampMapper``), or the receive time where the firmware freezes them;
- the front camera's video track (1280 x 720) -> rectified ``CameraFrame`` at ``camera_hz`` through the
  calibration file written by ``milo calibrate camera``.

Commands: ``send_velocity`` sends sport Move (api 1008, ``{x, y, z}`` = forward m/s, lateral m/s, yaw rad/s; a
zero once after motion, then nothing while still) and ``stop`` sends StopMove (api 1003). The robot keeps
walking a Move for about a second, so a deadman here sends StopMove when the runtime has sent no command for
``command_timeout_s`` after a moving one (a stalled runtime).

The link is watched every ``watch_period_s``: a closed peer connection or data channel, or no pose for
``link_timeout_s``, makes ``health()`` report the robot disconnected (the runtime stops and records why); the
backend reconnects every ``reconnect_interval_s``, and once the streams are back the runtime waits for the
handler's centre press. The library's failures become one-line ``BackendError`` messages that say what to do,
chosen by the exception's class name so that this module never imports the library (only ``start`` does).
The handle's encoders and D-pad come from a separate device (``milo.robot.handle``), opened first.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import contextlib
import importlib.util
import logging
import math
import os
import re
import stat
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from milo.geometry import body_to_world, world_to_body
from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry
from milo.rates import RATES
from milo.robot.base import BackendError, BackendHealth, Clock, RealClock, RobotBackend

log = logging.getLogger(__name__)

# The library's protocol constants (unitree_webrtc_connect.constants, 2.2.0), here so that the backend and
# its fakes need not import it; a test checks them against the library where it is installed.
RTC_TOPIC = {
    "ULIDAR_SWITCH": "rt/utlidar/switch",
    "ULIDAR_ARRAY": "rt/utlidar/voxel_map_compressed",
    "ROBOTODOM": "rt/utlidar/robot_pose",
    "SPORT_MOD": "rt/api/sport/request",
}
SPORT_CMD = {"StopMove": 1003, "Move": 1008}
AP_MODE_IP = "192.168.12.1"
"""The robot's address on its own Wi-Fi (the library's LocalAP)."""
KEY_ENV = "MILO_GO2_AES_KEY"
DEFAULT_KEY_FILE = "~/.config/milo/go2_aes_key"
CAMERA_CALIBRATION_ENV = "MILO_CAMERA_CALIBRATION"
DEFAULT_CAMERA_CALIBRATION = "~/.config/milo/go2_camera.yaml"
_HEX_KEY = re.compile(r"[0-9a-fA-F]{32}")


@dataclass(frozen=True, kw_only=True)
class Go2Config:
    """How to reach the robot and how its streams become the runtime's messages."""

    ip: str | None = None
    """The robot's address on the local network; with neither this nor ``serial_number``: its own Wi-Fi (AP)."""
    serial_number: str | None = None
    """Found on the local network by multicast when no ``ip`` is given."""
    key_file: str = DEFAULT_KEY_FILE
    """A file holding the AES key (one line), read when ``$MILO_GO2_AES_KEY`` is not set."""
    camera_calibration: str | None = None
    """Calibration file of the front camera (default ``$MILO_CAMERA_CALIBRATION`` or
    ``~/.config/milo/go2_camera.yaml``)."""
    camera: Literal["rectified", "raw", "off"] = "rectified"
    """rectified: ``CameraFrame`` through the calibration; raw: only ``raw_frame()``, no calibration needed (what
    ``milo calibrate camera --capture`` uses); off: no video."""
    connect_timeout_s: float = 20.0
    """Connecting gives up after this long (the library itself waits up to 15 s for its data channel)."""
    request_timeout_s: float = 1.0
    """A sport request not answered by then counts as unanswered."""
    link_timeout_s: float = 1.0
    """No pose for this long is a dropped link (poses come several times a second)."""
    reconnect_interval_s: float = 2.0
    """A dropped link is tried again this often."""
    command_timeout_s: float = 0.3
    """After a moving command, StopMove when no command followed for this long (3 control periods)."""
    watch_period_s: float = 0.02
    """How often the link and the deadman are checked."""
    camera_hz: float = RATES.camera_hz
    """Frames converted per second (the runtime uses 4; the robot streams more)."""
    body_height_m: float = 0.32
    """Standing height of the body centre (robot_pose z) above the ground."""
    lidar_mount_m: tuple[float, float, float] = (0.28, 0.0, 0.30)
    """The LiDAR's optical centre in the body frame, above the ground (as the simulated one; not measured)."""
    twist_window_s: float = 0.1
    """The odometry's twist is the motion over about this long."""
    frozen_stamp_count: int = 3
    """After this many poses with a stamp that does not advance, the receive time is used instead."""

    def describe(self) -> str:
        """Where the robot is looked for, in words."""
        if self.ip:
            return f"{self.ip} (local network)"
        if self.serial_number:
            return f"serial number {self.serial_number} (local network, by multicast)"
        return f"{AP_MODE_IP} (the robot's own Wi-Fi)"


# -- failures ---------------------------------------------------------------------------------

_LIBRARY_ERRORS: dict[str, str] = {
    "RobotBusyError": "the robot is connected to another client (the Unitree app?): close it on the phone, wait "
                      "10 s and try again",
    "AesKeyRequiredError": f"this robot's firmware needs its AES key: set ${KEY_ENV} or write it to "
                           f"{DEFAULT_KEY_FILE} (docs/robot.md, 'The AES key')",
    "AesKeyRejectedError": "the robot rejected the AES key: it is mistyped or belongs to another robot; fetch "
                           "this robot's key again (docs/robot.md, 'The AES key')",
    "LocalSignalingPortError": "no robot answers at {where} (signalling ports 9991 and 8081 closed): check the "
                               "address, that the robot is on and that this computer is on its network",
    "DataChannelTimeoutError": "the robot answered but its data channel did not open: another client may hold "
                               "the link; close it and try again in 10-20 s",
    "NoSdpAnswerError": "the robot's signalling gave no answer: check it is switched on and the Wi-Fi link is "
                        "stable, then try again",
}


def library_message(error: BaseException, config: Go2Config, secrets: tuple[str, ...] = ()) -> str:
    """One line that says what went wrong while connecting and what to do, for any library failure."""
    where = config.describe()
    for cls in type(error).__mro__:
        if cls.__name__ in _LIBRARY_ERRORS:
            return f"go2: {_LIBRARY_ERRORS[cls.__name__].format(where=where)}"
    text = str(error).splitlines()[0] if str(error) else ""
    if isinstance(error, ValueError) and config.serial_number and "found" in text:
        return (f"go2: no robot with serial number {config.serial_number} answered on this network: pass "
                "--go2-ip instead (the robot's app shows its address)")
    if isinstance(error, TimeoutError):
        return (f"go2: no robot answered at {where} within {config.connect_timeout_s:g} s: check the address, "
                "that the robot is on and that this computer is on its network")
    for s in secrets:
        text = text.replace(s, "<key>").replace(s[:8], "<key>")
    return f"go2: connecting to {where} failed ({type(error).__name__}: {text}): see docs/robot.md, 'Troubleshooting'"


def library_available() -> bool:
    """Whether the ``[go2]`` extra's robot library is installed (without importing it)."""
    return importlib.util.find_spec("unitree_webrtc_connect") is not None


def library_connection(config: Go2Config, aes_key: str | None) -> Any:
    """A ``UnitreeWebRTCConnection`` for ``config`` (not connected yet); ``BackendError`` when the library or
    the PortAudio library it needs is missing."""
    try:
        import unitree_webrtc_connect as lib
    except ModuleNotFoundError as e:
        raise BackendError(f"go2: the robot library is not installed ({e.name}): pip install -e '.[go2]' "
                           "(docs/robot.md)") from None
    except OSError as e:  # sounddevice raises OSError when the PortAudio shared library is missing
        raise BackendError("go2: the robot library needs the PortAudio library: sudo apt-get install libportaudio2 "
                           f"({e})") from None
    method = lib.WebRTCConnectionMethod
    if config.ip or config.serial_number:
        return lib.UnitreeWebRTCConnection(method.LocalSTA, ip=config.ip, serialNumber=config.serial_number,
                                           aes_128_key=aes_key)
    return lib.UnitreeWebRTCConnection(method.LocalAP, aes_128_key=aes_key)


ConnectionFactory = Callable[[Go2Config, str | None], Any]
"""(config, AES key or None) -> an unconnected connection with the library's interface."""


def read_key(config: Go2Config) -> tuple[str | None, str]:
    """(the AES key or None, where it came from); ``BackendError`` for a key that cannot be one."""
    env = os.environ.get(KEY_ENV, "").strip()
    if env:
        key, source = env, f"${KEY_ENV}"
    else:
        path = Path(config.key_file).expanduser()
        if not path.is_file():
            return None, "none (firmware before 1.1.15 needs none)"
        try:
            key, source = path.read_text().strip(), str(path)
        except OSError as e:
            raise BackendError(f"go2: cannot read the AES key file {path}: {e.strerror}") from None
        if path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("go2: the AES key file %s can be read by others: chmod 600 %s", path, path)
    if not _HEX_KEY.fullmatch(key):
        raise BackendError(f"go2: the AES key in {source} is not 32 hexadecimal digits ({len(key)} characters): "
                           "copy it again (docs/robot.md, 'The AES key')")
    return key, source


# -- conversions -------------------------------------------------------------------------------


class StampMapper:
    """A robot's stamps (its own clock) -> the backend's clock: ``stamp + offset``, the offset being the
    smallest ``receive - stamp`` seen (transport delay at its least; it follows a drifting clock up slowly, and a
    message that seems more than ``jump_s`` late means the robot's clock jumped: the offset starts again from it).
    Stamps that stop advancing (frozen by some firmware) give the receive time instead."""

    def __init__(self, frozen_count: int, jump_s: float = 0.5) -> None:
        self.frozen_count = frozen_count
        self.jump_s = jump_s
        self.offset_s: float | None = None
        self._last: float | None = None
        self._repeats = 0
        self.frozen = False
        """The stamps stopped advancing: receive times are used."""

    def map(self, robot_s: float, receive_s: float) -> float:
        if not math.isfinite(robot_s):
            return receive_s
        if self._last is not None and robot_s <= self._last:
            self._repeats += 1
            if self._repeats >= self.frozen_count and not self.frozen:
                self.frozen = True
                log.warning("go2: the robot's stamps stopped advancing (firmware freezes them): using receive times")
            return receive_s
        self._last, self._repeats, self.frozen = robot_s, 0, False
        candidate = receive_s - robot_s
        if self.offset_s is None or candidate < self.offset_s or candidate - self.offset_s > self.jump_s:
            self.offset_s = candidate
        else:
            self.offset_s += 0.01 * (candidate - self.offset_s)
        return min(robot_s + self.offset_s, receive_s)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about z) of an orientation quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def voxel_points(data: dict[str, Any], ground_z_m: float) -> np.ndarray:
    """(N, 3) float32 voxel centres of a decoded voxel-map message, heights above the ground."""
    pts = data["data"]["points"]
    res = float(data["resolution"])
    out = np.asarray(pts, dtype=np.float32).reshape(-1, 3) + np.float32(0.5 * res)
    out[:, 2] -= np.float32(ground_z_m)
    return out


async def _cancel_tasks() -> None:
    """Cancel every other task of the running loop (the watch, the video reader, the library's own) and wait."""
    tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


# -- the backend -------------------------------------------------------------------------------


class Go2Backend(RobotBackend):
    """A Go2 over WebRTC; see the module docstring.

    Args:
        config: where the robot is and the stream settings.
        clock: the real clock every stamp is on (the handle device's too).
        handle: the handle's encoders and D-pad (``SerialHandle`` or ``I2CHandle``); opened by ``start``.
        connection_factory: makes the library's connection (tests pass a fake of the library's interface).
    """

    name = "go2"
    starts_paused = True

    def __init__(self, config: Go2Config | None = None, *, clock: RealClock | None = None, handle: Any = None,
                 connection_factory: ConnectionFactory | None = None) -> None:
        super().__init__(clock or RealClock())
        self.config = config or Go2Config()
        self.handle_device = handle
        self._factory = connection_factory or library_connection
        self._key: str | None = None
        self._key_source = "not read yet"
        self._calibration: Any = None
        self._rectifier: Any = None
        self._conn: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._connected = False
        self._closed = False
        self._last_error: str | None = None
        self._refused: str | None = None
        self._moving = False
        self._last_command_s = -math.inf
        self._last_pose_recv_s = -math.inf
        self._next_reconnect_s = 0.0
        self._next_frame_s = -math.inf
        self._ground_z_m: float | None = None
        self._poses: deque[tuple[float, float, float, float]] = deque(maxlen=32)
        self._pose_stamps = StampMapper(self.config.frozen_stamp_count)
        self._lidar_stamps = StampMapper(self.config.frozen_stamp_count)
        self._raw_frame: tuple[np.ndarray, float] | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._watcher: concurrent.futures.Future[None] | None = None
        self.conversion_s: dict[str, deque[float]] = {s: deque(maxlen=2000) for s in ("lidar", "odometry", "camera")}
        """Wall seconds from a message's arrival to its converted value being readable, per stream."""
        self.conversion_cpu_s: dict[str, deque[float]] = {s: deque(maxlen=2000) for s in self.conversion_s}
        """The thread CPU seconds of the same (what the conversion costs, whatever else the machine runs)."""
        self.counts = dict.fromkeys(("lidar", "odometry", "camera", "bad", "moves", "stops", "stall_stops",
                                     "reconnects", "unanswered", "frames_dropped"), 0)
        """Messages converted, malformed ones, requests sent, deadman stops, reconnections."""

    # -- construction from the command line -------------------------------------------------

    @classmethod
    def from_cli(cls, args: argparse.Namespace, *, world: Any = None, seed: int = 0, episode: int = 0,
                 clock: Clock | None = None) -> Go2Backend:
        """The backend ``milo guide --robot go2`` options describe; ``BackendError`` (exit 2) for anything missing.

        ``world``, ``seed`` and ``episode`` mean nothing to a real robot and are ignored; a simulated clock is
        replaced by the real one.
        """
        from milo.robot.handle import handle_from_cli

        if not library_available():
            raise BackendError("go2: the robot library is not installed: pip install -e '.[go2]' (docs/robot.md)")
        config = Go2Config(ip=args.go2_ip, serial_number=args.go2_serial, key_file=args.go2_key_file,
                           camera_calibration=args.camera_calibration, connect_timeout_s=args.connect_timeout_s)
        if not (args.go2_ip or args.go2_serial or args.go2_ap):
            raise BackendError("go2: say where the robot is: --go2-ip IP, --go2-serial SN or --go2-ap (its own Wi-Fi)")
        real = clock if isinstance(clock, RealClock) else RealClock()
        backend = cls(config, clock=real, handle=handle_from_cli(args, clock=real))
        backend._key_source = read_key(config)[1]
        backend._load_camera()
        return backend

    # -- lifecycle -------------------------------------------------------------------------

    def _load_camera(self) -> None:
        if self.config.camera != "rectified" or self._calibration is not None:
            return
        from milo.perception.calibration import CalibrationError, load_camera_calibration

        path = self.config.camera_calibration or os.environ.get(CAMERA_CALIBRATION_ENV) or DEFAULT_CAMERA_CALIBRATION
        try:
            self._calibration = load_camera_calibration(path)
        except CalibrationError as e:
            raise BackendError(f"go2: {e}") from None
        self._rectifier = self._calibration.rectifier()

    def start(self) -> None:
        """Open the handle, connect, start the streams and the watch; ``BackendError`` says what to do."""
        if self._loop is not None:
            return
        self._key, self._key_source = read_key(self.config)
        self._load_camera()
        if self.handle_device is not None and hasattr(self.handle_device, "open"):
            self.handle_device.open()
        try:
            self._conn = self._factory(self.config, self._key)
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(target=self._loop.run_forever, name="milo-go2", daemon=True)
            self._thread.start()
            future = asyncio.run_coroutine_threadsafe(self._connect(), self._loop)
            try:
                future.result(timeout=self.config.connect_timeout_s + 2.0)
            except concurrent.futures.TimeoutError:
                future.cancel()
                raise BackendError(library_message(TimeoutError(), self.config)) from None
            self._connected = True
            self._watcher = asyncio.run_coroutine_threadsafe(self._watch(), self._loop)
        except BaseException:
            self.close()
            raise
        log.info("go2: connected to %s (AES key: %s)", self.config.describe(), self._key_source)

    async def _connect(self) -> None:
        """Connect and subscribe (also after a drop); library failures become ``BackendError``."""
        conn = self._conn
        try:
            await asyncio.wait_for(conn.connect(), timeout=self.config.connect_timeout_s)
            dc = conn.datachannel
            if not await dc.disableTrafficSaving(True):
                log.warning("go2: the robot did not confirm traffic saving off: the LiDAR map may come slowly")
            dc.set_decoder(decoder_type="native")
            dc.pub_sub.publish_without_callback(RTC_TOPIC["ULIDAR_SWITCH"], "on")
            dc.pub_sub.subscribe(RTC_TOPIC["ULIDAR_ARRAY"], self._on_lidar)
            dc.pub_sub.subscribe(RTC_TOPIC["ROBOTODOM"], self._on_pose)
            if self.config.camera != "off":
                conn.video.add_track_callback(self._on_track)  # before switching on: the first frame finds it
                conn.video.switchVideoChannel(True)
        except BackendError:
            raise
        except Exception as e:
            raise BackendError(library_message(e, self.config, (self._key,) if self._key else ())) from None
        self._last_pose_recv_s = self.clock.now()
        self._poses.clear()

    def close(self) -> None:
        """StopMove (waited for), disconnect, end the loop thread, close the handle; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        loop = self._loop
        if loop is not None and loop.is_running():
            if self._connected:
                with contextlib.suppress(Exception):
                    self._submit(self._request("StopMove")).result(timeout=self.config.request_timeout_s)
            if self._conn is not None:
                with contextlib.suppress(Exception):
                    asyncio.run_coroutine_threadsafe(self._conn.disconnect(), loop).result(timeout=2.0)
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(_cancel_tasks(), loop).result(timeout=2.0)
            loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
            if loop is not None and not loop.is_running():
                loop.close()
        self._connected = False
        if self.handle_device is not None and hasattr(self.handle_device, "close"):
            self.handle_device.close()

    # -- the link --------------------------------------------------------------------------

    def _link_problem(self, now_s: float) -> str | None:
        conn = self._conn
        state = getattr(getattr(conn, "pc", None), "connectionState", None)
        if state in ("failed", "closed") or getattr(conn, "isConnected", True) is False:
            return f"the WebRTC peer connection is {state or 'closed'}"
        if getattr(getattr(conn, "datachannel", None), "data_channel_opened", True) is False:
            return "the data channel closed"
        age = now_s - self._last_pose_recv_s
        if age > self.config.link_timeout_s:
            return f"no pose from the robot for {age:.1f} s"
        return None

    async def _watch(self) -> None:
        """Deadman and link watch, then reconnection after a drop, until closed."""
        cfg = self.config
        while not self._closed:
            await asyncio.sleep(cfg.watch_period_s)
            now = self.clock.now()
            if self._connected:
                with self._lock:
                    stalled = self._moving and now - self._last_command_s > cfg.command_timeout_s
                    self._moving = self._moving and not stalled
                if stalled:
                    self.counts["stall_stops"] += 1
                    log.warning("go2: no command for %.2f s while moving: StopMove", now - self._last_command_s)
                    self._spawn(self._request("StopMove"))
                problem = self._link_problem(now)
                if problem is not None:
                    self._connected = False
                    self._last_error = f"go2: link lost: {problem}; reconnecting every {cfg.reconnect_interval_s:.0f} s"
                    self._next_reconnect_s = now
                    log.warning(self._last_error)
            elif now >= self._next_reconnect_s:
                self._next_reconnect_s = now + cfg.reconnect_interval_s
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(self._conn.disconnect(), timeout=2.0)
                try:
                    await self._connect()
                except BackendError as e:
                    self._last_error = f"go2: link lost; reconnecting failed: {str(e).removeprefix('go2: ')}"
                    continue
                with self._lock:
                    self._moving = False
                self._connected = True
                self.counts["reconnects"] += 1
                log.warning("go2: reconnected to %s", cfg.describe())

    # -- incoming messages (the loop thread) -----------------------------------------------

    def _bad(self, what: str, error: Exception) -> None:
        """Count a malformed message (skipped) and say so now and then."""
        self.counts["bad"] += 1
        if self.counts["bad"] in (1, 10, 100, 1000):
            log.warning("go2: malformed %s message (%s: %s), skipped (%d so far)", what, type(error).__name__, error,
                        self.counts["bad"])

    def _on_pose(self, message: dict[str, Any]) -> None:
        w0, c0 = time.perf_counter(), time.thread_time()
        now = self.clock.now()
        try:
            data = message["data"]
            st = data["header"]["stamp"]
            p, q = data["pose"]["position"], data["pose"]["orientation"]
            robot_s = float(st["sec"]) + 1e-9 * float(st["nanosec"])
            x, y, z = float(p["x"]), float(p["y"]), float(p["z"])
            yaw = yaw_from_quaternion(float(q["x"]), float(q["y"]), float(q["z"]), float(q["w"]))
        except (KeyError, TypeError, ValueError) as e:
            self._bad("pose", e)
            return
        self._last_pose_recv_s = now
        stamp = self._pose_stamps.map(robot_s, now)
        self._ground_z_m = z - self.config.body_height_m
        self._poses.append((stamp, x, y, yaw))
        self.values.put("odometry", Odometry(pose=(x, y, yaw), twist=self._twist(), stamp_s=stamp))
        self.counts["odometry"] += 1
        self.conversion_s["odometry"].append(time.perf_counter() - w0)
        self.conversion_cpu_s["odometry"].append(time.thread_time() - c0)

    def _twist(self) -> tuple[float, float, float]:
        """Body-frame motion between the newest pose and the one about ``twist_window_s`` before it."""
        t1, x1, y1, yaw1 = self._poses[-1]
        older = [p for p in self._poses if p[0] <= t1 - self.config.twist_window_s]
        t0, x0, y0, yaw0 = older[-1] if older else self._poses[0]
        dt = t1 - t0
        if dt < 1e-3:
            return 0.0, 0.0, 0.0
        vx, vy = world_to_body(np.array([0.0, 0.0, yaw1]), np.array([x1 - x0, y1 - y0]) / dt)
        return float(vx), float(vy), math.remainder(yaw1 - yaw0, 2 * math.pi) / dt

    def _on_lidar(self, message: dict[str, Any]) -> None:
        w0, c0 = time.perf_counter(), time.thread_time()
        now = self.clock.now()
        if not self._poses or self._ground_z_m is None:
            return  # a map cannot be placed before the first pose
        try:
            data = message["data"]
            points = voxel_points(data, self._ground_z_m)
            robot_s = float(data["stamp"])
        except (KeyError, TypeError, ValueError) as e:
            self._bad("voxel map", e)
            return
        _, x, y, yaw = self._poses[-1]
        mx, my, mz = self.config.lidar_mount_m
        ox, oy = body_to_world(np.array([x, y, yaw]), np.array([mx, my]))
        origin = (float(ox), float(oy), mz)
        self.values.put("lidar", LidarScan(points_odom_m=points, point_dt_s=np.zeros(len(points), np.float32),
                                           stamp_s=self._lidar_stamps.map(robot_s, now), sensor_origin_m=origin))
        self.counts["lidar"] += 1
        self.conversion_s["lidar"].append(time.perf_counter() - w0)
        self.conversion_cpu_s["lidar"].append(time.thread_time() - c0)

    async def _on_track(self, track: Any) -> None:
        """Read the video track for good; every ``1 / camera_hz`` a frame is converted."""
        period = 1.0 / self.config.camera_hz
        while not self._closed:
            try:
                frame = await track.recv()
            except Exception as e:  # the track ends with the connection (aiortc's MediaStreamError)
                log.info("go2: video track ended (%s)", type(e).__name__)
                return
            now = self.clock.now()
            if now < self._next_frame_s:
                self.counts["frames_dropped"] += 1
                continue
            # one period after the last kept frame (so the rate is camera_hz on average), or from now after a gap
            self._next_frame_s = now + period if now - self._next_frame_s > period else self._next_frame_s + period
            w0, c0 = time.perf_counter(), time.thread_time()
            try:
                raw = frame.to_ndarray(format="rgb24")
                self._raw_frame = (raw, now)
                if self._rectifier is not None:
                    image = self._rectifier.rectify(raw)
                    self.values.put("camera", CameraFrame(image=image, camera=self._calibration.camera, stamp_s=now))
            except Exception as e:  # a frame of the wrong size (another calibration) or a broken one
                self._bad("video", e)
                continue
            self.counts["camera"] += 1
            self.conversion_s["camera"].append(time.perf_counter() - w0)
            self.conversion_cpu_s["camera"].append(time.thread_time() - c0)

    def raw_frame(self) -> tuple[np.ndarray, float] | None:
        """The newest unrectified camera frame (RGB) and its stamp, for ``milo calibrate camera --capture``."""
        return self._raw_frame

    # -- commands --------------------------------------------------------------------------

    def _submit(self, coro: Any) -> concurrent.futures.Future[Any]:
        """Run ``coro`` in the loop thread (from any other thread), not waiting for it."""
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    def _spawn(self, coro: Any) -> None:
        """Run ``coro`` as a task of the loop (from the loop thread), keeping a reference until it ends."""
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _request(self, api: str, parameter: dict[str, float] | None = None) -> None:
        """One sport request, as the library builds it; a refusal is kept for the next command."""
        options: dict[str, Any] = {"api_id": SPORT_CMD[api]}
        if parameter is not None:
            options["parameter"] = parameter
        self.counts["moves" if api == "Move" else "stops"] += 1
        try:
            response = await asyncio.wait_for(
                self._conn.datachannel.pub_sub.publish_request_new(RTC_TOPIC["SPORT_MOD"], options),
                timeout=self.config.request_timeout_s)
        except TimeoutError:
            self.counts["unanswered"] += 1
            return
        except Exception as e:  # a closed data channel: the watch reports the link
            self.counts["unanswered"] += 1
            log.debug("go2: %s not sent: %s", api, e)
            return
        code = (((response or {}).get("data") or {}).get("header") or {}).get("status", {}).get("code", 0)
        if code != 0 and api == "Move":
            self._refused = (f"go2: the robot refused Move (status {code}): is it standing in normal sport mode? "
                             "stand it up with the remote, then press centre")

    def send_velocity(self, vx_mps: float, vy_mps: float, wz_radps: float) -> None:
        twist = (float(vx_mps), float(vy_mps), float(wz_radps))
        if not all(math.isfinite(v) for v in twist):
            raise BackendError(f"go2: refusing a non-finite command {twist}")
        if not self._connected or self._loop is None:
            raise BackendError(self._last_error or "go2: not connected")
        if self._refused is not None:
            raise BackendError(self._refused)
        moving = any(v != 0.0 for v in twist)
        with self._lock:
            self._last_command_s = self.clock.now()
            was_moving, self._moving = self._moving, moving
        if moving or was_moving:
            self._submit(self._request("Move", {"x": twist[0], "y": twist[1], "z": twist[2]}))

    def stop(self) -> None:
        """StopMove now (not waited for); without a link there is nothing to send, and the robot ends the last
        Move by itself within about a second."""
        with self._lock:
            self._moving = False
        self._refused = None
        if self._connected and self._loop is not None:
            self._submit(self._request("StopMove"))

    def health(self) -> BackendHealth:
        connected = self._connected and self._refused is None
        return BackendHealth(connected=connected, last_error=None if connected else self._refused or self._last_error)

    # -- the handle device -------------------------------------------------------------------

    def handle(self) -> HandleReading | None:
        """Newest reading of the handle device (None without one)."""
        return self.handle_device.handle() if self.handle_device is not None else None

    def drain_dpad(self) -> list[DpadPress]:
        """The handle device's D-pad presses since the last call."""
        return self.handle_device.drain_dpad() if self.handle_device is not None else []

    def describe(self) -> dict[str, Any]:
        from milo.robot.handle import describe as describe_handle

        cal = self._calibration
        return {"backend": self.name, "robot": self.config.describe(), "aes_key": self._key_source,
                "camera_calibration": str(cal.path) if cal is not None else None,
                "handle": describe_handle(self.handle_device) if self.handle_device is not None else None}


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """``milo guide --robot go2``'s options, the handle device's included."""
    from milo.robot.handle import add_cli_arguments as add_handle_arguments

    g = parser.add_argument_group("go2 robot (--robot go2)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--go2-ip", default=None, help="the robot's IP address on the local network")
    where.add_argument("--go2-serial", default=None, help="instead: its serial number, found on the network")
    where.add_argument("--go2-ap", action="store_true", help=f"instead: on the robot's own Wi-Fi ({AP_MODE_IP})")
    g.add_argument("--go2-key-file", default=DEFAULT_KEY_FILE,
                   help=f"file holding the robot's AES key, read when ${KEY_ENV} is not set "
                        f"(default {DEFAULT_KEY_FILE})")
    g.add_argument("--camera-calibration", default=None,
                   help=f"front camera calibration (default ${CAMERA_CALIBRATION_ENV} or "
                        f"{DEFAULT_CAMERA_CALIBRATION}; milo calibrate camera writes it)")
    g.add_argument("--connect-timeout-s", type=float, default=20.0, help="give up connecting after this long")
    add_handle_arguments(parser)
