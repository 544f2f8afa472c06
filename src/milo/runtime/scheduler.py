"""Running the runtime's loops: threads in real time, or one deterministic thread on a simulated clock.

Both run the same ``Runtime.tick(loop, now_s)``. Sensor loops (``lidar``, ``camera``) run when their
stream has a newer message (at most once per message); the others at their rates.

- ``SimScheduler``: time jumps from event to event (the backend's next message, the next loop due);
  at equal times the backend produces first, then the loops in ``LOOPS`` order, so a run is
  deterministic under the seed and as fast as the machine allows. Compute takes no simulated time.
- ``ThreadScheduler``: one thread per loop on the real clock; a periodic loop whose tick ends after
  its next due time misses that deadline (and skips to the next one); a sensor loop misses one when
  its tick takes longer than the stream's period.

Thread pools are set before the loops start (``configure_threads``), one thread each, in both modes:
torch's intra-op pool (a policy call took 112 ms with 2 threads beside a busy core, 0.85 ms with 1),
numba's per loop thread (its parallel kernels were slower on 2 threads than on 1 here: one simulator
step of one env 5.1 against 0.1 ms, a synthetic LiDAR sweep 16.8 against 5.5 ms, a camera frame 41
against 33 ms) and OpenCV's.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.robot.base import Steppable
from milo.runtime.onboard import Runtime


def configure_threads(torch_threads: int = 1, numba_threads: int | None = 1, opencv_threads: int = 1) -> None:
    """Set the thread pools of torch (process-wide), numba (the calling thread) and OpenCV."""
    import cv2

    cv2.setNumThreads(opencv_threads)
    if numba_threads is not None:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
    with contextlib.suppress(ImportError):
        import torch

        if torch.get_num_threads() != torch_threads:
            torch.set_num_threads(torch_threads)


@dataclass(kw_only=True)
class LoopStats:
    """What one loop did during a run."""

    name: str
    period_s: float
    ticks: int = 0
    misses: int = 0
    """Deadlines missed (real time only)."""
    wall_s: list[float] = field(default_factory=list)
    """Wall time of each tick."""
    cpu_s: float = 0.0
    """Thread CPU time of all ticks."""

    def to_json(self, duration_s: float, cpu_total_s: float | None = None) -> dict[str, Any]:
        ms = np.asarray(self.wall_s) * 1e3
        return {
            "period_s": self.period_s, "ticks": self.ticks,
            "rate_hz": self.ticks / duration_s if duration_s > 0 else None,
            "deadline_misses": self.misses,
            "miss_share": self.misses / self.ticks if self.ticks else None,
            "tick_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                        "max": float(ms.max())} if len(ms) else None,
            "cpu_s": self.cpu_s,
            "cpu_share_of_one_core": self.cpu_s / duration_s if duration_s > 0 else None,
        }


def _timed(runtime: Runtime, stats: LoopStats, now_s: float) -> float:
    w0, c0 = time.perf_counter(), time.thread_time()
    runtime.tick(stats.name, now_s)
    wall = time.perf_counter() - w0
    stats.cpu_s += time.thread_time() - c0
    stats.wall_s.append(wall)
    stats.ticks += 1
    return wall


class SimScheduler:
    """Deterministic run of a ``Runtime`` on a ``Steppable`` backend's simulated clock."""

    def __init__(self, runtime: Runtime) -> None:
        backend = runtime.backend
        if not isinstance(backend, Steppable):
            raise TypeError(f"backend {backend.name!r} cannot run on a simulated clock (use real time)")
        self.runtime = runtime
        self.backend = backend
        self.stats = {name: LoopStats(name=name, period_s=p) for name, p, _ in runtime.loops()}

    def run(self, until_s: float = math.inf, done: Callable[[], bool] | None = None,
            on_step: Callable[[float], None] | None = None) -> float:
        """Run until ``until_s``, until ``done()`` or until the backend has nothing more; returns the end time."""
        rt, backend = self.runtime, self.backend
        clock = backend.clock
        t = clock.now()
        loops = rt.loops()
        slot = {name: 0 for name, _, trigger in loops if trigger is None}
        due = dict.fromkeys(slot, t)
        seen = {name: -math.inf for name, _, trigger in loops if trigger is not None}
        eps = 1e-9
        while not (done is not None and done()):
            t_next = min(min(due.values()), backend.next_event_s())
            if t_next > until_s or not math.isfinite(t_next):
                break
            clock.advance(max(t_next, clock.now()))
            backend.advance_to(clock.now())
            now = clock.now()
            for name, period, trigger in loops:
                if trigger is not None:
                    msg = getattr(backend, trigger)()
                    if msg is None or msg.stamp_s <= seen[name]:
                        continue
                    seen[name] = msg.stamp_s
                elif due[name] > now + eps:
                    continue
                else:  # slots count from the start, so due times do not drift by float round-off
                    slot[name] = max(slot[name] + 1, math.floor((now - t) / period + eps) + 1)
                    due[name] = round(t + slot[name] * period, 9)
                _timed(rt, self.stats[name], now)
            if on_step is not None:
                on_step(now)
        return clock.now()


class ThreadScheduler:
    """Real-time run of a ``Runtime``: one thread per loop on the backend's real clock."""

    def __init__(self, runtime: Runtime, *, torch_threads: int = 1, numba_threads: int = 1) -> None:
        self.runtime = runtime
        self.stats = {name: LoopStats(name=name, period_s=p) for name, p, _ in runtime.loops()}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._numba_threads = numba_threads
        configure_threads(torch_threads=torch_threads, numba_threads=numba_threads)

    def _worker(self, name: str, period: float, trigger: str | None) -> None:
        configure_threads(numba_threads=self._numba_threads)
        rt, stats = self.runtime, self.stats[name]
        clock = rt.clock
        backend = rt.backend
        seen = -math.inf
        next_t = clock.now()
        while not self._stop.is_set():
            if trigger is not None:
                if not backend.wait_newer(trigger, seen, timeout_s=period):
                    continue
                msg = getattr(backend, trigger)()
                seen = msg.stamp_s
                wall = _timed(rt, stats, clock.now())
                if wall > period:
                    stats.misses += 1
                continue
            clock.sleep_until(next_t, self._stop)
            if self._stop.is_set():
                break
            _timed(rt, stats, clock.now())
            next_t += period
            if clock.now() > next_t:
                stats.misses += 1
                next_t += period * math.ceil((clock.now() - next_t) / period)

    def run(self, until_s: float = math.inf, done: Callable[[], bool] | None = None,
            on_step: Callable[[float], None] | None = None, poll_s: float = 0.05) -> float:
        """Start the loop threads and wait until ``until_s`` or ``done()``; Ctrl-C stops the robot first."""
        rt = self.runtime
        for name, _, _ in rt.loops():  # first ticks load compiled kernels and the policy: not in the loops' time
            _timed(rt, self.stats[name], rt.clock.now())
        for name, period, trigger in rt.loops():
            th = threading.Thread(target=self._worker, args=(name, period, trigger), name=f"milo-{name}", daemon=True)
            self._threads.append(th)
            th.start()
        try:
            while rt.clock.now() < until_s and not (done is not None and done()):
                time.sleep(poll_s)
                if on_step is not None:
                    on_step(rt.clock.now())
        except KeyboardInterrupt:
            rt.fault("interrupted", "Ctrl-C", rt.clock.now())
            raise
        finally:
            self._stop.set()
            for th in self._threads:
                th.join(timeout=5.0)
        return rt.clock.now()
