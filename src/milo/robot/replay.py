"""The ``replay`` backend: a recorded run (``milo.runtime.record``) played through the same runtime.

The recorded sensor messages (LiDAR, odometry, camera, handle, D-pad) come out in stamp order, either
on a simulated clock, as fast as the runtime steps it, or in real time with their original spacing.
Commands move nothing: they are kept, on the recording's time line, so a replay's new decisions can be
compared with the recorded ones (``Recording.commands``).

- ``SimClock`` (the default, started at the first stamp): the backend is ``Steppable``;
  ``advance_to(t_s)`` publishes every message stamped <= ``t_s``. The clock gives the recorded stamps,
  so staleness checks see the ages the original run saw.
- ``RealClock``: ``start`` starts a thread that publishes each message at its original time after
  the start, re-stamped onto the clock (recorded stamp + the clock's time at start - first stamp).

A replay starts walking only if the recording's config says the original run did
(``starts_paused: false``); otherwise the recorded D-pad presses resume it as they did.
"""

from __future__ import annotations

import os
import threading
from dataclasses import replace
from typing import Any

from milo.perception.types import DpadPress
from milo.robot.base import BackendError, BackendHealth, RealClock, RobotBackend, SimClock
from milo.robot.recording import Lazy, Recording, read_recording

_STREAMS = ("odometry", "handle", "lidar", "camera", "dpad")
"""Replayed streams; messages with equal stamps come out in this order."""
PREFETCH_SLACK_S = 0.02
"""A camera frame is decoded ahead during a wait at least this long (decoding 900 x 400 takes ~3 ms)."""


class ReplayBackend(RobotBackend):
    """A recording played back; see the module docstring.

    Args:
        recording: an MCAP recording's path, or a ``Recording`` already read.
        clock: ``SimClock`` (default: one at the first stamp) or ``RealClock``.
    """

    name = "replay"

    def __init__(self, recording: str | os.PathLike[str] | Recording, *, clock: SimClock | RealClock | None = None
                 ) -> None:
        self.recording = recording if isinstance(recording, Recording) else read_recording(recording)
        rec = self.recording
        stamps = {s: [m.stamp_s for m in self._stream(s)] for s in _STREAMS if s != "camera"}
        stamps["camera"] = rec.camera.stamps_s if isinstance(rec.camera, Lazy) else [f.stamp_s for f in rec.camera]
        merged = [(t, k, stream, i) for k, stream in enumerate(_STREAMS) for i, t in enumerate(stamps[stream])]
        merged.sort(key=lambda e: (e[0], e[1]))
        self._schedule: list[tuple[float, str, int]] = [(t, stream, i) for t, _, stream, i in merged]
        """(recorded stamp, stream, index in the recording's list) of every message, in publishing order."""
        self.first_stamp_s = self._schedule[0][0] if self._schedule else 0.0
        """Stamp of the first recorded sensor message."""
        if clock is None:
            clock = SimClock(self.first_stamp_s)
        elif isinstance(clock, SimClock) and clock.now() > self.first_stamp_s:
            raise BackendError(f"replay {rec.path}: the simulated clock is at {clock.now()} s, after the first "
                               f"recorded stamp {self.first_stamp_s} s; start it at or before that stamp")
        super().__init__(clock)
        self.starts_paused = rec.config.get("starts_paused", True) is not False
        self.commands: list[tuple[float, float, float, float] | tuple[float, str]] = []
        """What the runtime sent, on the recording's time line: (t_s, vx_mps, vy_mps, wz_radps) or (t_s, "stop")."""
        self._next = 0
        self._offset_s = 0.0
        """Clock time minus recorded time (0 on a simulated clock)."""
        self._started = False
        self._closed = False
        self._thread: threading.Thread | None = None
        self._stop_thread = threading.Event()

    def _stream(self, stream: str) -> Any:
        return getattr(self.recording, stream)

    # -- time ----------------------------------------------------------------------------

    def next_event_s(self) -> float:
        """Stamp of the next recorded message (inf after the last)."""
        return self._schedule[self._next][0] if self._next < len(self._schedule) else float("inf")

    def advance_to(self, t_s: float) -> None:
        """Publish every recorded message stamped <= ``t_s``, in stamp order (simulated clock only)."""
        if not isinstance(self.clock, SimClock):
            raise BackendError("replay: advance_to needs a SimClock; on a RealClock start() plays the recording")
        while self._next < len(self._schedule) and self._schedule[self._next][0] <= t_s:
            _, stream, i = self._schedule[self._next]
            self._publish(stream, self._stream(stream)[i])
            self._next += 1

    def _publish(self, stream: str, message: Any) -> None:
        if self._offset_s:
            message = replace(message, stamp_s=message.stamp_s + self._offset_s)
        if isinstance(message, DpadPress):
            self.values.press(message)
        else:
            self.values.put(stream, message)

    def _play(self, decoded: dict[int, Any]) -> None:
        """Publish each message at its time; camera frames are decoded ahead (JPEG takes milliseconds),
        during a wait long enough, so they come out on time even when they share a stamp."""
        clock = self.clock
        assert isinstance(clock, RealClock)
        self._offset_s = clock.now() - self.first_stamp_s  # again: the thread may start a few ms after start()
        next_camera = 0
        while self._next < len(self._schedule):
            t_s, stream, i = self._schedule[self._next]
            due_s = t_s + self._offset_s
            if (next_camera < len(self.recording.camera) and next_camera not in decoded
                    and due_s - clock.now() > PREFETCH_SLACK_S):
                decoded[next_camera] = self.recording.camera[next_camera]
            if stream == "camera":
                message = decoded.pop(i) if i in decoded else self.recording.camera[i]
                next_camera = i + 1
            else:
                message = self._stream(stream)[i]
            clock.sleep_until(due_s, self._stop_thread)
            if self._stop_thread.is_set():
                return
            self._publish(stream, message)
            self._next += 1

    # -- lifecycle -----------------------------------------------------------------------

    def start(self) -> None:
        """Start playing: on a RealClock, a thread publishes the messages with their original timing."""
        if self._started:
            return
        self._started = True
        if isinstance(self.clock, RealClock):
            decoded = {0: self.recording.camera[0]} if self.recording.camera else {}
            self._offset_s = self.clock.now() - self.first_stamp_s
            self._thread = threading.Thread(target=self._play, args=(decoded,), name="replay", daemon=True)
            self._thread.start()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.stop()
        self._stop_thread.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def health(self) -> BackendHealth:
        return BackendHealth(connected=self._started and not self._closed,
                             finished=self._next >= len(self._schedule))

    def describe(self) -> dict[str, Any]:
        rec = self.recording
        last = self._schedule[-1][0] if self._schedule else 0.0
        return {"backend": self.name, "path": str(rec.path), "recorded_backend": rec.config.get("backend"),
                "messages": len(self._schedule), "span_s": [self.first_stamp_s, last], "truncated": rec.truncated}

    # -- commands (kept, never sent) ------------------------------------------------------

    def _recorded_now(self) -> float:
        return self.clock.now() - self._offset_s

    def send_velocity(self, vx_mps: float, vy_mps: float, wz_radps: float) -> None:
        self.commands.append((self._recorded_now(), float(vx_mps), float(vy_mps), float(wz_radps)))

    def stop(self) -> None:
        self.commands.append((self._recorded_now(), "stop"))
