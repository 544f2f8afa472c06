"""Stop latency of every injectable fault: how long from the moment a fault became detectable (a stale
stream: when its newest message passed the stream's bound; the others: the injection) until the
command sent was zero and the robot's stop was called, over seeded trials per fault; and, for an
obstacle injected into the LiDAR stream inside the safety filter's critical distance, until the
filtered forward command was <= 0.

Each episode drives the ``sim`` backend (small sensors, costmap controller, LiDAR-only detection: the
faults are the subject, not perception) along a straight path and injects the same fault several
times, at seeded times, each followed by the simulated handler's centre press once healthy again.
The reference measured in the same run is the control period (0.1 s), the loop that would otherwise
notice a fault; the target is 0.3 s.

    milo bench faults [--trials 20] [--realtime] [--faults lidar_stale crash:policy ...]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from _common import emit, provenance

from milo.nav.controller import CostmapNav
from milo.perception.pipeline import PerceptionPipeline
from milo.rates import RATES
from milo.robot.base import RealClock, SimClock
from milo.robot.sim import SimBackend, small_sensors
from milo.runtime.faults import FAULTS, Injection
from milo.runtime.session import SessionConfig, run_session
from milo.world.scenario import world_from_dict

TRIALS_PER_EPISODE = 5
SPACING_S = 5.0
"""Seconds between two injections: the fault (1 s), recovery, the centre press (0.5 s) and walking again."""


def _world(length_m: float):
    return world_from_dict({"name": "fault_track", "paths": [{"kind": "polyline", "points": [[0, 0], [length_m, 0]],
                                                              "width_m": 2.4}],
                            "start": [1.0, 0.0, 0.0], "time_limit_s": 300,
                            "handler": {"side": "right", "azimuth_offset_rad": 0.6, "elevation_rad": 0.5}})


def trials(fault: str, n: int, realtime: bool, seed: int) -> list[float | None]:
    """Stop latencies (s) of ``n`` injections of ``fault`` (None: the robot was not stopped)."""
    rng = np.random.default_rng([seed, FAULTS.index(fault)])
    out: list[float | None] = []
    episode = 0
    while len(out) < n:
        k = min(TRIALS_PER_EPISODE, n - len(out))
        times = [3.0 + SPACING_S * j + float(rng.uniform(0.0, 1.0)) for j in range(k)]
        duration = times[-1] + SPACING_S
        backend = SimBackend(_world(2.0 * duration + 10.0), seed=seed, episode=episode, config=small_sensors(),
                             clock=RealClock() if realtime else SimClock())
        pipeline = PerceptionPipeline()
        result = run_session(backend, CostmapNav(), pipeline, SessionConfig(
            max_duration_s=duration, auto_resume_s=0.5,
            injections=tuple(Injection(fault=fault, t_s=t, duration_s=1.0) for t in times)))
        out += [r["stop_latency_s"] for r in result.injections]
        episode += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20, help="injections per fault")
    ap.add_argument("--realtime", action="store_true", help="threads on the real clock (default: simulated clock)")
    ap.add_argument("--faults", nargs="+", default=list(FAULTS), choices=FAULTS)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    table = {}
    w0 = time.perf_counter()
    for fault in args.faults:
        lat = trials(fault, args.trials, args.realtime, args.seed)
        ok = [v for v in lat if v is not None]
        table[fault] = {"trials": len(lat), "stopped": len(ok),
                        "within_0_3_s": sum(v <= 0.3 for v in ok) if fault != "obstacle" else None,
                        "within_0_2_s": sum(v <= 0.2 for v in ok) if fault == "obstacle" else None,
                        "latency_s": {"median": float(np.median(ok)), "max": float(max(ok))} if ok else None}
        print(f"  {fault}: {len(ok)}/{len(lat)} stopped, max {max(ok) if ok else float('nan'):.3f} s",
              file=sys.stderr)
    emit({"benchmark": "faults", **provenance(),
          "config": {"trials": args.trials, "realtime": args.realtime, "seed": args.seed,
                     "backend": "sim (small sensors)", "controller": "costmap", "detector": "lidar"},
          "reference_control_period_s": 1.0 / RATES.control_hz, "target_s": 0.3, "faults": table,
          "wall_s": time.perf_counter() - w0})


if __name__ == "__main__":
    main()
