"""Speech measured: what the dog said on simulated scenarios scored on the simulator's truth at the moment
of speaking (``milo.eval.speech``), each engine's latency from decision to the first audio sample, and the
control loop's timing in real time with and without speech.

- scenarios: ``milo guide``'s stack (sim backend, weight-free perception, the shipped policy, ``--speech text``)
  per scenario and episode, with scripted D-pad presses (up, down, left, centre twice) and injected faults in
  a run of its own, so that every press and fault has to be acknowledged;
- engines: each installed engine says Milo's messages; the reference in the same run is the text engine
  through the same call (what the pipeline itself costs);
- real time: one scenario on the real clock twice, the speaker (the best installed engine) on and off.

    milo bench speech [--scenarios eth_crowd zara_sidewalk ...] [--episodes 2] [--sensors small full]
                      [--realtime-s 20]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import emit, provenance, summary

from milo.eval.speech import score_speech
from milo.nav.controller import PolicyNav
from milo.nav.policy import find_default_policy
from milo.perception.models import build_pipeline
from milo.robot.base import RealClock, SimClock
from milo.robot.sim import SENSOR_SETS, SimBackend
from milo.runtime.faults import parse_injection
from milo.runtime.session import SessionConfig, run_session
from milo.speech.engines import EngineUnavailableError, load_engine
from milo.speech.speaker import Speaker, SpeakerConfig
from milo.world.scenario import load_scenario

MESSAGES = ("bin at 1 o'clock, 3 metres", "person coming towards us, 12 o'clock", "junction ahead: left and straight",
            "turning left at the junction", "paused", "speed 1.1", "stopping: LiDAR lost",
            "careful: person 12 o'clock, 1.5 metres")
PRESSES = ((3.0, "up"), (6.0, "down"), (9.0, "left"), (12.0, "center"), (13.5, "center"))
"""(t_s, button) the simulated handler presses in the acknowledgement run."""
FAULTS = ("lidar_stale@4", "camera_stale@16", "crash:policy@20+0.5")


def episode(name: str, e: int, sensors: str, policy: Path, presses: bool = False,
            injections: tuple[str, ...] = ()) -> dict[str, Any]:
    """One ``milo guide`` episode with a text speaker, scored."""
    world = load_scenario(name)
    backend = SimBackend(world, seed=0, episode=e, clock=SimClock(), config=SENSOR_SETS[sensors]())
    speaker = Speaker(clock=backend.clock.now, out=io.StringIO(), config=SpeakerConfig(print_text=False)).start()
    todo = list(PRESSES) if presses else []

    def press(runtime: Any, now_s: float) -> None:
        while todo and todo[0][0] <= now_s:
            backend.press(todo.pop(0)[1])

    cfg = SessionConfig(speed_mps=world.speed_mps, injections=tuple(parse_injection(i) for i in injections))
    result = run_session(backend, PolicyNav(policy), build_pipeline(detector="lidar"), cfg, sinks=(speaker,),
                         on_step=press)
    speaker.close()
    score = score_speech(speaker.utterances, backend.truth, backend.world, result.runtime.transitions,
                         result.duration_s)
    return {"scenario": name, "episode": e, "sensors": sensors, "duration_s": result.duration_s,
            "end": backend.end, "speech": speaker.speech_json(), "score": score,
            "decide_to_print_ms": summary(np.array(speaker.latencies_s) * 1e3) if speaker.latencies_s else None}


def totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's numbers over ``runs``."""
    obj = [r["score"]["objects"] for r in runs]
    ack = [r["score"]["acknowledgements"] for r in runs]
    jun = [r["score"]["junctions"] for r in runs]
    msgs, right = sum(o["messages"] for o in obj), sum(o["right"] for o in obj)
    out: dict[str, Any] = {"object_messages": msgs, "object_messages_right": right,
                           "object_share_right": right / msgs if msgs else None}
    for what in ("presses", "faults"):
        n = sum(a[what]["count"] for a in ack)
        ok = sum(a[what]["within_s"] for a in ack)
        out[f"{what}"] = n
        out[f"{what}_acknowledged_within_0.5_s"] = ok
        out[f"{what}_max_delay_s"] = max((a[what]["max_delay_s"] or 0.0 for a in ack), default=None)
    reached, said = sum(j["reached"] for j in jun), sum(j["announced"] for j in jun)
    out.update({"junctions_reached": reached, "junctions_announced_before": said,
                "junction_share_announced": said / reached if reached else None})
    minutes = sum(r["duration_s"] for r in runs) / 60
    out["scene_messages_per_min"] = sum(r["score"]["rate"]["scene_messages"] for r in runs) / minutes
    out["messages_per_min"] = sum(r["score"]["rate"]["messages"] for r in runs) / minutes
    gaps = [r["score"]["rate"]["min_scene_gap_s"] for r in runs if r["score"]["rate"]["min_scene_gap_s"]]
    out["min_scene_gap_s"] = min(gaps) if gaps else None
    return out


def engine_latency(names: list[str], repeats: int) -> dict[str, Any]:
    """Per engine: load time, decision -> first audio sample, whole synthesis, audio length."""
    out: dict[str, Any] = {}
    for name in names:
        t0 = time.perf_counter()
        try:
            engine = load_engine(name)
        except EngineUnavailableError as e:
            out[name] = {"unavailable": str(e)}
            continue
        load_s = time.perf_counter() - t0
        first, whole, audio = [], [], []
        sink = open(os.devnull, "w")  # noqa: SIM115 - the text engine's output, closed below
        for _ in range(repeats):
            for text in MESSAGES:
                t0 = time.perf_counter()
                chunks = iter(engine.synthesize(text))
                head = next(chunks, None)
                if head is None:
                    print(text, file=sink, flush=True)
                first.append(time.perf_counter() - t0)
                n = 0 if head is None else len(head) + sum(len(c) for c in chunks)
                whole.append(time.perf_counter() - t0)
                audio.append(n / engine.sample_rate_hz if engine.sample_rate_hz else 0.0)
        sink.close()
        chars = sum(len(m) for m in MESSAGES) * repeats
        out[name] = {"load_s": load_s, "first_sample_ms": summary(np.array(first) * 1e3),
                     "synthesis_ms": summary(np.array(whole) * 1e3),
                     "audio_s_per_message": float(np.mean(audio)),
                     "chars_per_s_spoken": chars / sum(audio) if sum(audio) else None,
                     "describe": engine.describe()}
    return out


def realtime(name: str, seconds: float, policy: Path, engine_name: str) -> dict[str, Any]:
    """The control loop on the real clock, speech off and on (same scenario, same seed)."""
    out: dict[str, Any] = {}
    engine = load_engine(engine_name)
    for on in (False, True):
        world = load_scenario(name)
        backend = SimBackend(world, seed=0, clock=RealClock(), config=SENSOR_SETS["full"]())
        speaker = Speaker(engine, clock=backend.clock.now, out=io.StringIO(),
                          config=SpeakerConfig(print_text=False)).start() if on else None
        result = run_session(backend, PolicyNav(policy), build_pipeline(detector="lidar"),
                             SessionConfig(speed_mps=world.speed_mps, max_duration_s=seconds),
                             sinks=(speaker,) if speaker else ())
        if speaker is not None:
            speaker.close()
        control = result.stats["control"]
        out["speech_on" if on else "speech_off"] = {
            "control": {k: control[k] for k in ("rate_hz", "deadline_misses", "miss_share", "tick_ms")},
            "policy_tick_ms": result.stats["policy"]["tick_ms"],
            "messages": len(speaker.utterances) if speaker else 0,
            "decide_to_first_sample_ms": summary(np.array(speaker.latencies_s) * 1e3)
            if speaker and speaker.latencies_s else None}
    out["engine"] = engine_name
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["eth_crowd", "zara_sidewalk", "corridor_oncoming",
                                                       "corridor_overtaking", "tee_pass", "tee_end",
                                                       "cross_intersection", "bin_planter", "narrow_path",
                                                       "narrow_doorway", "indoor_turns", "demo_crossing", "s_bridge"])
    ap.add_argument("--crowd", nargs="+", default=["eth_crowd", "zara_sidewalk"], help="the busy-pavement scenarios")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--sensors", nargs="+", default=["small"], choices=sorted(SENSOR_SETS))
    ap.add_argument("--ack-scenario", default="corridor_oncoming")
    ap.add_argument("--engines", nargs="+", default=["text", "espeak", "piper"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--realtime-s", type=float, default=20.0, help="0: skip the real-time comparison")
    args = ap.parse_args()
    policy = find_default_policy()
    if policy is None:
        raise SystemExit("milo bench speech: no policy in policies/")
    load0 = os.getloadavg()
    engines = engine_latency(args.engines, args.repeats)
    by_sensors = {}
    for sensors in args.sensors:
        runs = []
        for name in args.scenarios:
            for e in range(args.episodes):
                runs.append(episode(name, e, sensors, policy))
                print(f"  {sensors} {name} #{e}: {len(runs[-1]['speech'])} messages", file=sys.stderr)
        acks = [episode(args.ack_scenario, e, sensors, policy, presses=True, injections=FAULTS)
                for e in range(args.episodes)]
        crowd = [r for r in runs if r["scenario"] in args.crowd]
        by_sensors[sensors] = {"all": totals(runs), "crowd": totals(crowd) if crowd else None,
                               "acknowledgement_runs": totals(acks),
                               "wrong_object_messages": [w | {"scenario": r["scenario"], "episode": r["episode"]}
                                                         for r in runs + acks for w in r["score"]["objects"]["wrong"]],
                               "episodes": [{k: r[k] for k in ("scenario", "episode", "duration_s", "end", "speech")}
                                            for r in runs + acks]}
    best = next((n for n in ("piper", "espeak") if "unavailable" not in engines.get(n, {"unavailable": 1})), "text")
    rt = realtime(args.ack_scenario, args.realtime_s, policy, best) if args.realtime_s > 0 else None
    emit({"benchmark": "speech", **provenance(), "load_average_at_start": load0,
          "config": {"scenarios": args.scenarios, "episodes": args.episodes, "sensors": args.sensors,
                     "ack_run": {"scenario": args.ack_scenario, "presses": PRESSES, "injections": FAULTS},
                     "perception": "weight-free (colour segmentation, LiDAR clusters)", "controller": policy.name},
          "engines": engines, "reference": "engines.text: the same call with no synthesis",
          "scenarios": by_sensors, "realtime": rt})


if __name__ == "__main__":
    main()
