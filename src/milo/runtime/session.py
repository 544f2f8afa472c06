"""One onboard run: a backend, the perception pipeline, a controller, the runtime and its scheduler,
with the recording, fault injections and the run's own record (commands, stops, loops, latency).

``run_session`` is what ``milo guide`` and ``milo replay`` call once per episode; it never raises for
what happens inside the run (faults are part of the record), only for set-up errors before the robot
can move.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.nav.controller import NavController
from milo.perception.pipeline import PerceptionPipeline
from milo.robot.base import RealClock, RobotBackend, Steppable
from milo.runtime.dpad import Mode
from milo.runtime.faults import FAULT_KEYS, FaultInjector, Injection
from milo.runtime.onboard import Runtime, RuntimeConfig
from milo.runtime.scheduler import SimScheduler, ThreadScheduler, configure_threads


@dataclass(frozen=True, kw_only=True)
class SessionConfig:
    """How one run goes."""

    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    speed_mps: float = 0.9
    """Walking speed at the start (the D-pad changes it)."""
    injections: tuple[Injection, ...] = ()
    max_duration_s: float = math.inf
    """End the run this long after its start even if the backend has more (real robot: Ctrl-C instead)."""
    auto_resume_s: float | None = 2.0
    """Simulated handler: press centre this long after the runtime has become healthy again and waits
    for it (None: never; a real handler presses it themselves)."""


@dataclass(kw_only=True)
class SessionResult:
    """What one run did, JSON-ready through ``to_json``."""

    runtime: Runtime
    stats: dict[str, Any]
    injections: list[dict[str, Any]]
    duration_s: float
    wall_s: float
    error: str | None = None
    """Set when the runtime itself failed (not a fault it handled)."""

    def to_json(self) -> dict[str, Any]:
        rt = self.runtime
        return {
            "duration_s": self.duration_s,
            "wall_s": self.wall_s,
            "realtime_factor": self.duration_s / self.wall_s if self.wall_s > 0 else None,
            "commands": [[round(v, 4) for v in c] for c in rt.commands],
            "events": [{"t_s": round(tr.t_s, 4), "kind": tr.kind, "text": tr.text} for tr in rt.transitions],
            "stops": [{"t_s": round(s.t_s, 4), "why": s.why} for s in rt.stops],
            "faults": self.injections,
            "loop_errors": rt.errors[:50],
            "loops": self.stats,
            "lidar_to_command_latency_s": _percentiles(rt.latencies_s),
            "command_to_send_delay_s": _percentiles(rt.command_delays_s),
            "final_mode": rt.mode.value,
            "error": self.error,
        }


def _percentiles(values: list[float]) -> dict[str, float] | None:
    """p50 / p95 / p99 of a sample (None when empty)."""
    return {f"p{q}": float(np.percentile(values, q)) for q in (50, 95, 99)} if values else None


def _injection_results(injector: FaultInjector, runtime: Runtime) -> list[dict[str, Any]]:
    """Per injection: when it became detectable and how long until the robot was stopped for it."""
    out = []
    for r in injector.records:
        row = r.to_json()
        if r.injection.fault == "obstacle":
            row["expected"] = "forward command <= 0"
            first = next((t for t, vx, _, _ in runtime.commands
                          if r.detectable_s is not None and t >= r.detectable_s - 1e-9 and vx <= 0.0), None)
            row["stop_latency_s"] = None if first is None else first - r.detectable_s
        else:
            key = FAULT_KEYS[r.injection.fault]
            row["expected"] = key
            stop = next((s for s in runtime.stops if s.why == key and r.detectable_s is not None
                         and s.t_s >= r.detectable_s - 1e-9), None)
            row["stop_latency_s"] = None if stop is None else stop.t_s - r.detectable_s
        out.append(row)
    return out


def run_session(backend: RobotBackend, controller: NavController, pipeline: PerceptionPipeline,
                config: SessionConfig | None = None, sinks: tuple[Any, ...] = (),
                on_step: Callable[[Runtime, float], None] | None = None) -> SessionResult:
    """Run ``controller`` on ``backend`` until the backend finishes, ``max_duration_s`` or Ctrl-C."""
    import time

    cfg = config or SessionConfig()
    backend.start()
    injector = FaultInjector(list(cfg.injections), backend.clock.now(), cfg.runtime.stale) \
        if cfg.injections else None
    runtime = Runtime(backend, controller, pipeline=pipeline, config=cfg.runtime, sinks=sinks,
                      injector=injector, speed_mps=cfg.speed_mps)
    healthy_since: list[float | None] = [None]

    def step(now_s: float) -> None:
        if cfg.auto_resume_s is not None and hasattr(backend, "press"):
            if runtime.mode == Mode.WAIT_RESUME:
                healthy_since[0] = now_s if healthy_since[0] is None else healthy_since[0]
                if now_s - healthy_since[0] >= cfg.auto_resume_s:
                    backend.press("center")
                    healthy_since[0] = None
            else:
                healthy_since[0] = None
        if on_step is not None:
            on_step(runtime, now_s)

    def done() -> bool:
        return backend.health().finished

    realtime = isinstance(backend.clock, RealClock)
    if realtime:
        scheduler: SimScheduler | ThreadScheduler = ThreadScheduler(runtime)
    else:
        if not isinstance(backend, Steppable):
            raise TypeError(f"backend {backend.name!r} needs real time")
        configure_threads(torch_threads=1, numba_threads=1)
        scheduler = SimScheduler(runtime)
    t0, w0 = backend.clock.now(), time.perf_counter()
    error = None
    try:
        end = scheduler.run(until_s=t0 + cfg.max_duration_s, done=done, on_step=step)
    except KeyboardInterrupt:
        runtime.shutdown("interrupted (Ctrl-C)")
        backend.close()
        raise
    except Exception as e:  # the runtime itself failed: stop the robot, report, do not hide it
        error = f"{type(e).__name__}: {e}"
        end = backend.clock.now()
    runtime.shutdown("end of run" if error is None else f"runtime error: {error}")
    backend.close()
    wall = time.perf_counter() - w0
    duration = end - t0
    stats = {name: s.to_json(duration) for name, s in scheduler.stats.items()}
    return SessionResult(runtime=runtime, stats=stats,
                         injections=_injection_results(injector, runtime) if injector is not None else [],
                         duration_s=duration, wall_s=wall, error=error)
