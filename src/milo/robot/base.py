"""The robot backend interface: one small contract for the real Go2, the simulated robot and a
recorded session, so the onboard runtime never knows which one it drives.

A backend keeps the newest message of every sensor stream (``LidarScan`` in odom, ``Odometry``,
``CameraFrame``, and, where the backend supplies the handle, ``HandleReading`` and D-pad presses),
each stamped by the backend's clock, and takes body-frame velocity commands. Readers get the
latest value, never a queue; only D-pad presses, being events, are drained (bounded).

Backends that can run on a simulated clock (``sim``, ``replay``) also implement ``Steppable``:
the runtime's simulated scheduler moves their time forward itself, so a run is deterministic
and as fast as the machine allows.
"""

from __future__ import annotations

import importlib
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

from milo.perception.types import CameraFrame, DpadPress, HandleReading, LidarScan, Odometry

Stream = Literal["lidar", "odometry", "camera", "handle"]
STREAMS: tuple[Stream, ...] = ("lidar", "odometry", "camera", "handle")
"""Latest-value sensor streams, in the order the runtime checks them."""

DPAD_QUEUE_LEN = 256
"""D-pad presses kept between two reads at most; older ones are dropped (and counted)."""


class BackendError(RuntimeError):
    """A backend that cannot be built, connected or used; the message says what to do."""


class Clock(Protocol):
    """Seconds on the backend's time line; every stamp of the backend is on it."""

    def now(self) -> float: ...


class RealClock:
    """Monotonic wall time in seconds since the clock was made."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def restart(self) -> None:
        """Put zero at this instant (a simulated world that starts now)."""
        self._t0 = time.monotonic()

    def sleep_until(self, t_s: float, stop: threading.Event | None = None) -> None:
        """Sleep until ``t_s`` (or until ``stop`` is set)."""
        dt = t_s - self.now()
        if dt > 0:
            if stop is None:
                time.sleep(dt)
            else:
                stop.wait(dt)


class SimClock:
    """Simulated seconds, moved forward only by ``advance``: deterministic runs and tests."""

    def __init__(self, t_s: float = 0.0) -> None:
        self._t = float(t_s)

    def now(self) -> float:
        return self._t

    def advance(self, t_s: float) -> None:
        if t_s < self._t:
            raise ValueError(f"simulated time cannot go back from {self._t} s to {t_s} s")
        self._t = float(t_s)


@dataclass(frozen=True, kw_only=True)
class BackendHealth:
    """Whether the backend is usable now, and what failed last."""

    connected: bool
    """Streams flow and commands reach the robot."""
    last_error: str | None = None
    """The newest failure, for the runtime's fault record; None when there was none."""
    finished: bool = False
    """The backend has nothing more to give (a replay's end, a simulated episode's end)."""


class LatestValues:
    """Thread-safe newest message per stream plus a bounded queue of D-pad presses.

    Producers (a backend's receive thread) ``put``; the runtime's loops read ``latest`` or block in
    ``wait_newer`` until a message newer than the one they have arrives.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: dict[str, Any] = {}
        self._dpad: deque[DpadPress] = deque(maxlen=DPAD_QUEUE_LEN)
        self.dpad_dropped = 0
        """Presses lost because more than ``DPAD_QUEUE_LEN`` came between two reads."""

    def put(self, stream: Stream, message: Any) -> None:
        with self._cond:
            self._latest[stream] = message
            self._cond.notify_all()

    def latest(self, stream: Stream) -> Any:
        return self._latest.get(stream)

    def wait_newer(self, stream: Stream, stamp_s: float, timeout_s: float) -> bool:
        """Block until ``stream`` holds a message stamped after ``stamp_s``; False on timeout."""
        def newer() -> bool:
            m = self._latest.get(stream)
            return m is not None and m.stamp_s > stamp_s

        with self._cond:
            return self._cond.wait_for(newer, timeout=timeout_s)

    def press(self, press: DpadPress) -> None:
        with self._cond:
            if len(self._dpad) == self._dpad.maxlen:
                self.dpad_dropped += 1
            self._dpad.append(press)
            self._cond.notify_all()

    def drain_dpad(self) -> list[DpadPress]:
        with self._cond:
            out = list(self._dpad)
            self._dpad.clear()
            return out

    def clear(self) -> None:
        with self._cond:
            self._latest.clear()
            self._dpad.clear()


class HandleSource(Protocol):
    """The handle's encoders and D-pad: the backend itself in ``sim`` and ``replay``, a device of its
    own on the real robot (read beside the Go2 backend, the same way)."""

    def handle(self) -> HandleReading | None:
        """Newest encoder reading."""

    def drain_dpad(self) -> list[DpadPress]:
        """D-pad presses since the last call, oldest first."""


class RobotBackend(ABC):
    """What the onboard runtime drives; see the module docstring.

    Subclasses fill ``self.values`` from their streams and implement the commands. ``start`` and
    ``close`` bracket a run (``with backend:`` does both); ``close`` stops the robot.
    """

    name: str = "backend"
    starts_paused: bool = True
    """A real robot waits for the handler's centre press before it walks; a simulated one need not."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.values = LatestValues()

    # -- streams -------------------------------------------------------------------------

    def lidar(self) -> LidarScan | None:
        """Newest LiDAR point cloud (odom frame)."""
        return self.values.latest("lidar")

    def odometry(self) -> Odometry | None:
        """Newest pose and twist."""
        return self.values.latest("odometry")

    def camera(self) -> CameraFrame | None:
        """Newest rectified camera frame."""
        return self.values.latest("camera")

    def handle(self) -> HandleReading | None:
        """Newest handle encoder reading (None where a separate handle device supplies it)."""
        return self.values.latest("handle")

    def drain_dpad(self) -> list[DpadPress]:
        """D-pad presses since the last call, oldest first."""
        return self.values.drain_dpad()

    def wait_newer(self, stream: Stream, stamp_s: float, timeout_s: float) -> bool:
        """Block until ``stream`` has a message stamped after ``stamp_s`` (real-time loops)."""
        return self.values.wait_newer(stream, stamp_s, timeout_s)

    # -- commands and lifecycle ------------------------------------------------------------

    @abstractmethod
    def send_velocity(self, vx_mps: float, vy_mps: float, wz_radps: float) -> None:
        """Command a body-frame twist; the robot holds it until the next command (or its own timeout)."""

    @abstractmethod
    def stop(self) -> None:
        """Stop the robot now (an explicit stop, not only a zero twist)."""

    @abstractmethod
    def health(self) -> BackendHealth:
        """Connection state and the last failure."""

    @abstractmethod
    def start(self) -> None:
        """Connect and start the streams; raises ``BackendError`` with what to do when it cannot."""

    def close(self) -> None:
        """Stop the robot and release the connection; safe to call twice."""
        self.stop()

    def describe(self) -> dict[str, Any]:
        """JSON-ready identity of this backend for the recording (name, world, seed, ...)."""
        return {"backend": self.name}

    def __enter__(self) -> RobotBackend:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@runtime_checkable
class Steppable(Protocol):
    """A backend whose time the runtime moves: ``advance_to`` produces everything due until ``t_s``."""

    clock: SimClock

    def advance_to(self, t_s: float) -> None: ...

    def next_event_s(self) -> float:
        """When the backend next produces a message (inf: never again)."""


BACKENDS: dict[str, str] = {
    "sim": "milo.robot.sim:SimBackend",
    "replay": "milo.robot.replay:ReplayBackend",
    "go2": "milo.robot.go2:Go2Backend",
}
"""Backend name -> ``module:class``, imported only when that backend is used (the real robot's
library is an optional extra)."""


def backend_class(name: str) -> Callable[..., RobotBackend]:
    """The backend class registered as ``name``; ``BackendError`` names the known ones."""
    if name not in BACKENDS:
        raise BackendError(f"unknown robot backend {name!r}: expected one of {sorted(BACKENDS)}")
    module, cls = BACKENDS[name].split(":")
    return getattr(importlib.import_module(module), cls)
