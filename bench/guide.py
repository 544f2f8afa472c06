"""The onboard runtime in real time on this machine: achieved rate, deadline misses and CPU share of each
loop, latency from a LiDAR sweep's stamp to the first command computed from a BEV containing it, and
from a command to the control step that sends it; then the same stack on the simulated clock (how much
faster than real time) with and without the recording (what the recording costs).

The robot is the ``sim`` backend with its full-size synthetic sensors, perception what ``milo guide``
runs there (colour segmentation, LiDAR clusters; HOG finds no synthetic person), the controller the
shipped policy. Shipped
scenarios run back to back until ``--duration-s`` of real time. The reference measured in the same
run is one policy call alone on an idle loop (torch at 1 thread), against the policy loop's tick.

    milo bench guide [--duration-s 300 (0: fast runs only)] [--fast-scenario demo_crossing] [--fast-s 20]
                     [--fast-repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit, provenance, summary
from mcap.reader import make_reader

from milo.nav.controller import PolicyNav
from milo.nav.policy import find_default_policy
from milo.perception.models import build_pipeline
from milo.robot.base import RealClock, SimClock
from milo.robot.sim import SimBackend
from milo.runtime.record import Recorder
from milo.runtime.scheduler import LoopStats
from milo.runtime.session import SessionConfig, run_session
from milo.world.scenario import list_scenarios, load_scenario


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


def _merge(total: dict[str, LoopStats], stats: dict[str, dict]) -> None:
    for name, s in stats.items():
        t = total.setdefault(name, LoopStats(name=name, period_s=s["period_s"]))
        t.ticks += s["ticks"]
        t.misses += s["deadline_misses"]
        t.cpu_s += s["cpu_s"]


def _percentiles(values: list[float]) -> dict[str, float]:
    return {f"p{q}": float(np.percentile(values, q)) for q in (50, 95, 99)} if values else {}


def realtime(duration_s: float, policy: Path, record_dir: Path) -> dict:
    """Scenarios back to back on the real clock until ``duration_s``."""
    totals: dict[str, LoopStats] = {}
    latencies, delays, policy_ms = [], [], []
    elapsed, episodes = 0.0, []
    controller = PolicyNav(policy)
    scenarios = list_scenarios()
    k = 0
    cpu0 = _cpu_s()
    while elapsed < duration_s:
        world = load_scenario(scenarios[k % len(scenarios)])
        backend = SimBackend(world, seed=0, episode=k // len(scenarios), clock=RealClock())
        remaining = duration_s - elapsed
        with Recorder(record_dir / f"rt_{k}.mcap") as rec:
            result = run_session(backend, controller, build_pipeline(detector="lidar"),
                                 SessionConfig(speed_mps=world.speed_mps, max_duration_s=remaining), sinks=(rec,))
        rt = result.runtime
        _merge(totals, result.stats)
        latencies += rt.latencies_s
        delays += rt.command_delays_s
        elapsed += result.duration_s
        episodes.append({"scenario": world.name, "duration_s": result.duration_s, "end": backend.end,
                         "stops": [s.why for s in rt.stops], "loop_errors": rt.errors[:5]})
        print(f"  {world.name}: {result.duration_s:.1f} s ({elapsed:.0f}/{duration_s:.0f})", file=sys.stderr)
        policy_ms.append(result.stats["policy"]["tick_ms"]["median"])
        k += 1
    cpu = _cpu_s() - cpu0
    loops = {}
    for name, t in totals.items():
        loops[name] = {"rate_hz": t.ticks / elapsed, "nominal_hz": 1.0 / t.period_s, "ticks": t.ticks,
                       "deadline_misses": t.misses, "miss_share": t.misses / max(t.ticks, 1),
                       "cpu_share_of_one_core": t.cpu_s / elapsed}
    return {"duration_s": elapsed, "episodes": episodes, "loops": loops,
            "lidar_to_command_latency_s": _percentiles(latencies), "command_to_send_delay_s": _percentiles(delays),
            "policy_tick_ms_median_per_episode": policy_ms,
            "process_cpu_share_of_2_cores": cpu / elapsed / 2.0}


def _fast_run(scenario: str, seconds: float, policy: Path, record_path: Path | None) -> dict:
    world = load_scenario(scenario)
    backend = SimBackend(world, seed=0, clock=SimClock())
    cpu0, w0 = _cpu_s(), time.perf_counter()
    rec = Recorder(record_path).start() if record_path is not None else None
    result = run_session(backend, PolicyNav(policy), build_pipeline(detector="lidar"),
                         SessionConfig(speed_mps=world.speed_mps, max_duration_s=seconds),
                         sinks=(rec,) if rec is not None else ())
    if rec is not None:
        rec.close()
    return {"sim_s": result.duration_s, "wall_s": time.perf_counter() - w0, "cpu_s": _cpu_s() - cpu0,
            "loops_cpu_s": sum(s["cpu_s"] for s in result.stats.values()),
            "writer_cpu_s": _writer_cpu_s(record_path) if record_path is not None else None,
            "realtime_factor": result.duration_s / result.wall_s,
            "file_mb": record_path.stat().st_size / 1e6 if record_path is not None else None}


def _writer_cpu_s(path: Path) -> float:
    """The recorder thread's CPU time, from the ``/recorder/stats`` message it writes last."""
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/recorder/stats"]):
            if channel.topic == "/recorder/stats":
                return float(json.loads(message.data)["writer_cpu_s"])
    raise RuntimeError(f"{path}: no /recorder/stats message")


def fast(scenario: str, seconds: float, policy: Path, record_dir: Path, repeats: int) -> dict:
    """The same stack on the simulated clock: real-time factor, and the recording's CPU cost. A short
    warm-up run first (numba's first calls, file caches), then runs without and with the recording in
    turn, ``repeats`` of each; medians."""
    _fast_run(scenario, min(seconds, 3.0), policy, None)
    runs: dict[str, list[dict]] = {"without_recording": [], "with_recording": []}
    for i in range(repeats):
        runs["without_recording"].append(_fast_run(scenario, seconds, policy, None))
        runs["with_recording"].append(_fast_run(scenario, seconds, policy, record_dir / f"fast{i}.mcap"))
    out: dict = {key: {"runs": r, **{f"median_{k}": float(np.median([x[k] for x in r]))
                                     for k in ("wall_s", "cpu_s", "loops_cpu_s", "realtime_factor")}}
                 for key, r in runs.items()}
    a, b = out["without_recording"], out["with_recording"]
    writer = float(np.median([x["writer_cpu_s"] for x in runs["with_recording"]]))
    out["recording_cpu"] = {
        "process_overhead": (b["median_cpu_s"] - a["median_cpu_s"]) / a["median_cpu_s"],
        "in_loops_overhead": (b["median_loops_cpu_s"] - a["median_loops_cpu_s"]) / a["median_loops_cpu_s"],
        "writer_thread_over_loops": writer / a["median_loops_cpu_s"],
        "writer_thread_share_of_one_core_in_real_time": writer / seconds}
    out["with_recording"]["file_mb_per_sim_min"] = float(np.median(
        [x["file_mb"] / x["sim_s"] * 60.0 for x in runs["with_recording"]]))
    return out


def policy_alone(policy: Path, calls: int = 200) -> dict:
    """One policy call on an idle loop, torch at one thread: the reference for the policy loop."""
    import torch

    torch.set_num_threads(1)
    nav = PolicyNav(policy)
    obs = np.random.default_rng(0).integers(0, 255, (1, 9, 200, 200), dtype=np.uint8)
    nav.twists(obs, np.array([0.9]))
    ms = []
    for _ in range(calls):
        t0 = time.perf_counter()
        nav.twists(obs, np.array([0.9]))
        ms.append((time.perf_counter() - t0) * 1e3)
    return summary(np.array(ms))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration-s", type=float, default=300.0, help="real-time seconds of guiding")
    ap.add_argument("--fast-scenario", default="demo_crossing")
    ap.add_argument("--fast-s", type=float, default=20.0, help="simulated seconds of the fast runs")
    ap.add_argument("--fast-repeats", type=int, default=3, help="fast runs without and with the recording, each")
    args = ap.parse_args()
    policy = find_default_policy()
    if policy is None:
        raise SystemExit("milo bench guide: no policy in policies/")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        reference = policy_alone(policy)
        fast_runs = fast(args.fast_scenario, args.fast_s, policy, folder, args.fast_repeats)
        rt = realtime(args.duration_s, policy, folder) if args.duration_s > 0 else None
    emit({"benchmark": "guide", **provenance(),
          "config": {"duration_s": args.duration_s, "backend": "sim (full-size synthetic sensors)",
                     "perception": "weight-free (colour segmentation, LiDAR clusters)",
                     "controller": f"policy {policy.name}", "fast_scenario": args.fast_scenario},
          "realtime": rt, "fast": fast_runs,
          "reference_policy_call_alone_ms": reference,
          "policy_tick_over_call_alone": float(np.median(rt["policy_tick_ms_median_per_episode"]))
          / reference["median"] if rt else None})


if __name__ == "__main__":
    main()
