"""``milo guide`` (the onboard stack driving a robot backend) and ``milo replay`` (a recording through it):
commands on top of ``milo.runtime`` and ``milo.eval`` (a run is scored as ``milo eval`` scores episodes).

Exit codes: 0 when every episode ran to its end (whatever its outcome and whatever was injected),
2 for bad input (found before the robot moves), 1 when the runtime itself failed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "milo.guide/1"
DEFAULT_SCENARIO = "corridor_oncoming"
"""What ``milo guide`` runs when no scenario is given: the paper's pedestrian test, a walled corridor with
two people walking toward the pair."""


class UsageError(ValueError):
    """Bad input on the command line: reported in one line, exit code 2."""


def _controller(name: str, policy: str | None) -> Any:
    from milo.nav.controller import NAV_CONTROLLERS
    from milo.nav.policy import PolicyFileError, find_default_policy

    if name not in NAV_CONTROLLERS:
        raise UsageError(f"unknown controller {name!r}: expected one of {sorted(NAV_CONTROLLERS)}")
    if name != "policy":
        return NAV_CONTROLLERS[name]()
    path = Path(policy) if policy else find_default_policy()
    if path is None:
        raise UsageError("no policy file: pass --policy FILE, set MILO_POLICY or put one in policies/")
    try:
        return NAV_CONTROLLERS[name](path)
    except PolicyFileError as e:
        raise UsageError(str(e)) from e
    except ModuleNotFoundError as e:
        raise UsageError(f"the policy needs {e.name}: pip install -e '.[learn]'") from e


def _worlds(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """(name, World or None for generated) per episode group."""
    from milo.world.scenario import ScenarioError, load_scenario

    if args.generated:
        return [("generated", None)]
    out = []
    for item in args.scenario or [DEFAULT_SCENARIO]:
        paths = sorted(Path(item).glob("*.yaml")) if Path(item).is_dir() else [item]
        for p in paths:
            try:
                w = load_scenario(p)
            except ScenarioError as e:
                raise UsageError(str(e)) from e
            out.append((w.name, w))
    return out


def _pipeline(args: argparse.Namespace, synthetic: bool) -> Any:
    """The perception pipeline the options name; ``synthetic``: the images come from the sim backend."""
    from milo.perception.errors import BackendUnavailableError, MissingWeightsError
    from milo.perception.models import build_pipeline

    detector = args.detector or ("lidar" if synthetic else "hog")
    try:
        return build_pipeline(segmenter=args.segmenter, detector=detector, depth=args.depth,
                              allow_download=args.allow_download)
    except (MissingWeightsError, BackendUnavailableError, ValueError) as e:
        raise UsageError(str(e)) from e


def _fresh_pipeline(template: Any) -> Any:
    """A new pipeline (empty maps) sharing ``template``'s models."""
    from milo.perception.pipeline import PerceptionPipeline

    return PerceptionPipeline(segmenter=template.segmenter, detector=template.detector, depth=template.depth,
                              config=template.config)


class _Status:
    """The live status line: one tqdm bar per episode over its simulated seconds."""

    def __init__(self, label: str, total_s: float, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=round(total_s, 1), desc=label, unit="s", disable=not enabled, leave=True,
                        bar_format="{desc} {n:.1f}/{total:.0f} s |{bar:20}| {postfix}", file=sys.stderr)
        self.t0: float | None = None

    def __call__(self, runtime: Any, now_s: float) -> None:
        if self.t0 is None:
            self.t0 = now_s
        n = round(now_s - self.t0, 1)
        if n - self.bar.n >= 0.5:
            m = runtime.machine
            health = "ok" if not m.faults else ",".join(sorted(m.faults))
            self.bar.set_postfix_str(f"{m.mode.value} {m.speed_mps:.1f} m/s turn={m.turn} health={health}",
                                     refresh=False)
            self.bar.update(n - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def _record_path(base: Path, name: str, episode: int, single: bool) -> Path:
    return base if single else base.with_name(f"{base.stem}_{name}_ep{episode}{base.suffix or '.mcap'}")


def _session_config(args: argparse.Namespace, speed_mps: float) -> Any:
    from milo.runtime.faults import InjectionError, parse_injection
    from milo.runtime.session import SessionConfig

    try:
        injections = tuple(parse_injection(t) for t in args.inject)
    except InjectionError as e:
        raise UsageError(str(e)) from e
    return SessionConfig(speed_mps=speed_mps, injections=injections,
                         max_duration_s=args.duration_s if args.duration_s is not None else math.inf)


def _check_speed(speed: float | None) -> None:
    if speed is not None and not (math.isfinite(speed) and 0.5 <= speed <= 1.5):
        raise UsageError(f"--speed must be a walking speed in [0.5, 1.5] m/s, got {speed}")


def _guide(args: argparse.Namespace) -> int:
    from milo.eval.metrics import summarize
    from milo.eval.sil import OraclePerception, poses, score_sim_run
    from milo.robot.base import BackendError, RealClock, SimClock, backend_class
    from milo.robot.sim import SENSOR_SETS
    from milo.runtime.movie import MovieSink
    from milo.runtime.record import Recorder
    from milo.runtime.session import run_session

    if args.robot == "replay":
        raise UsageError("--robot replay: use `milo replay FILE.mcap`")
    if args.perception == "oracle" and args.robot != "sim":
        raise UsageError("--perception oracle needs --robot sim (it reads the simulator's state)")
    _check_speed(args.speed)
    if args.episodes < 1:
        raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
    try:
        backend_cls = backend_class(args.robot)
    except BackendError as e:
        raise UsageError(str(e)) from e
    _session_config(args, 0.9)  # every --inject is checked before anything starts
    controller = _controller(args.controller, args.policy)
    worlds = _worlds(args)
    template = _pipeline(args, synthetic=args.robot == "sim")
    voice = None
    if args.speech != "none":
        from milo.speech.speaker import Speaker, load_voice

        voice = load_voice(args.speech)
    out = Path(args.out)
    episodes_per = args.generated or args.episodes
    single = len(worlds) * episodes_per == 1
    record_base = Path(args.record) if args.record else out / "guide.mcap"
    realtime = args.realtime
    episodes: list[dict[str, Any]] = []
    failed = False
    for name, world in worlds:
        for e in range(episodes_per):
            backend = backend_cls(world, seed=args.seed, episode=e, clock=RealClock() if realtime else SimClock(),
                                  config=SENSOR_SETS[args.sensors]())
            speed = args.speed or backend.world.speed_mps
            cfg = _session_config(args, speed)
            sinks: list[Any] = []
            movie = MovieSink() if not args.no_movie and not episodes else None
            if movie is not None:
                sinks.append(movie)
            recorder = None
            rec_path = _record_path(record_base, name, e, single)
            view = None
            if args.view:
                from milo.runtime.view import LiveView, ViewUnavailableError

                try:
                    view = LiveView(port=args.view_port).start()
                except (ViewUnavailableError, OSError, RuntimeError) as e:
                    raise UsageError(f"--view: {e}") from e
                print(f"live view: open Foxglove and connect to {view.url}", file=sys.stderr)
                sinks.append(view)
            if not args.no_record:
                recorder = Recorder(rec_path).start()
                recorder.config({"command": "milo guide", "argv": sys.argv[1:], "starts_paused": backend.starts_paused,
                                 "backend": backend.describe(), "controller": controller.describe(),
                                 "pipeline": {"segmenter": template.segmenter.name,
                                              "detector": template.detector.name if template.detector else "lidar"},
                                 "speed_mps": speed, "injections": list(args.inject)})
                sinks.append(recorder)
            speaker = None
            if voice is not None:
                wav_dir = None if args.speech_wav is None else \
                    Path(args.speech_wav) / ("" if single else f"{name}_ep{e}")
                speaker = Speaker(voice[0], clock=backend.clock.now, recorder=recorder, audio=voice[1],
                                  wav_dir=wav_dir).start()
                sinks.append(speaker)
            status = _Status(f"{name} #{e}", backend.world.time_limit_s if world is not None else
                             backend.env.max_steps * backend.config.physics_dt_s, not args.quiet)
            try:
                pipeline = OraclePerception(backend) if args.perception == "oracle" else _fresh_pipeline(template)
                result = run_session(backend, controller, pipeline, cfg, sinks=tuple(sinks), on_step=status)
            finally:
                status.close()
                for sink in (speaker, recorder, view):
                    if sink is not None:
                        sink.close()
            record = {"scenario": name, "episode": e, "seed": args.seed, "status": "ok" if result.error is None
                      else "error", **score_sim_run(backend, result.runtime.interventions),
                      "poses": poses(backend), **result.to_json(),
                      "recording": str(rec_path) if recorder is not None else None,
                      "speech": speaker.speech_json() if speaker is not None else []}
            if result.error is not None:
                failed = True
            episodes.append(record)
            if movie is not None:
                record["movie"] = [str(p) for p in movie.save(out / "guide.gif")]
            verdict = "goal reached" if record.get("success") else record["end"]
            hits = {a: {k: v for k, v in c.items() if v and k != "off"} for a, c in record["collisions"].items()}
            hits = {a: c for a, c in hits.items() if c}
            print(f"{name} #{e}: {verdict}" + (f", contacts {hits}" if hits else ", no contact") +
                  f", {record['duration_s']:.1f} s in {record['wall_s']:.1f} s wall "
                  f"({record['realtime_factor']:.1f}x real time), {len(record['stops'])} stops", file=sys.stderr)
    summary = summarize(episodes)
    report = {"schema": SCHEMA, "robot": args.robot, "controller": controller.describe(),
              "realtime": realtime, "seed": args.seed, "episodes": episodes, "summary": summary}
    json_path = Path(args.json) if args.json else out / "guide.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=1, default=float) + "\n")
    print(f"success {summary['success_rate']:.2f} over {summary['episodes']} episodes -> {json_path}", file=sys.stderr)
    return 1 if failed else 0


def compare_commands(recorded: list[Any], new: list[tuple[float, float, float, float]]) -> dict[str, Any] | None:
    """How a replay's commands (after the filter) differ from the recorded ones at the same instants."""
    if not recorded or not new:
        return None
    t_rec = np.array([c.t_s for c in recorded])
    sent_rec = np.array([c.sent for c in recorded], dtype=np.float64)
    new_arr = np.asarray(new, dtype=np.float64)
    k = np.clip(np.searchsorted(t_rec, new_arr[:, 0]), 0, len(t_rec) - 1)
    k0 = np.clip(k - 1, 0, len(t_rec) - 1)
    k = np.where(np.abs(t_rec[k0] - new_arr[:, 0]) < np.abs(t_rec[k] - new_arr[:, 0]), k0, k)
    diff = np.abs(new_arr[:, 1:] - sent_rec[k])
    names = ("forward_mps", "lateral_mps", "yaw_radps")
    return {"steps": len(new_arr),
            "mean_abs_diff": {n: float(diff[:, i].mean()) for i, n in enumerate(names)},
            "max_abs_diff": {n: float(diff[:, i].max()) for i, n in enumerate(names)},
            "share_forward_differs_by_0.05": float((diff[:, 0] > 0.05).mean())}


def _replay(args: argparse.Namespace) -> int:
    from milo.robot.base import RealClock
    from milo.robot.replay import ReplayBackend
    from milo.runtime.record import Recorder
    from milo.runtime.recording import RecordingError, read_recording
    from milo.runtime.session import SessionConfig, run_session

    if args.repair:
        from milo.runtime.recording import recover

        if Path(args.repair).resolve() == Path(args.recording).resolve():
            raise UsageError("--repair needs a new file name: the recording itself is never overwritten")
        try:
            n = recover(args.recording, args.repair)
        except (RecordingError, OSError) as e:
            raise UsageError(str(e)) from e
        print(f"wrote {n} recovered messages to {args.repair} (a complete, indexed MCAP)", file=sys.stderr)
        return 0
    try:
        recording = read_recording(args.recording)
    except (RecordingError, OSError) as e:
        raise UsageError(str(e)) from e
    for w in recording.warnings:
        print(f"milo replay: warning: {w}", file=sys.stderr)
    if not recording.odometry:
        raise UsageError(f"{args.recording}: the recording holds no odometry, nothing to replay")
    controller = _controller(args.controller, args.policy)
    recorded = recording.config.get("backend", {}).get("backend") if isinstance(recording.config.get("backend"),
                                                                                dict) else None
    template = _pipeline(args, synthetic=recorded == "sim")
    backend = ReplayBackend(recording, clock=RealClock() if args.realtime else None)
    speed = float(recording.config.get("speed_mps", 0.9))
    sinks: list[Any] = []
    recorder = None
    if args.record:
        recorder = Recorder(args.record).start()
        recorder.config({"command": "milo replay", "argv": sys.argv[1:], "source": str(args.recording),
                         "starts_paused": backend.starts_paused, "backend": backend.describe(),
                         "controller": controller.describe(), "speed_mps": speed})
        sinks.append(recorder)
    duration = recording.odometry[-1].stamp_s - backend.clock.now()
    status = _Status(Path(args.recording).name, duration, not args.quiet)
    try:
        result = run_session(backend, controller, _fresh_pipeline(template),
                             SessionConfig(speed_mps=speed, auto_resume_s=None), sinks=tuple(sinks), on_step=status)
    finally:
        status.close()
        if recorder is not None:
            recorder.close()
    report = {"schema": "milo.replay/1", "recording": str(args.recording), "warnings": recording.warnings,
              "truncated": recording.truncated, "recorded_controller": recording.config.get("controller"),
              "controller": controller.describe(), **result.to_json(),
              "compared_with_recorded": compare_commands(recording.commands, result.runtime.commands)}
    text = json.dumps(report, indent=1, default=float)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    cmp = report["compared_with_recorded"]
    print(f"replayed {result.duration_s:.1f} s in {result.wall_s:.1f} s; {len(result.runtime.stops)} stops"
          + (f"; forward differs from the recording by {cmp['mean_abs_diff']['forward_mps']:.3f} m/s on average"
             if cmp else "") + (f" -> {args.json}" if args.json else ""), file=sys.stderr)
    return 1 if result.error is not None else 0


def _run(func: Any, args: argparse.Namespace) -> int:
    try:
        return func(args)
    except UsageError as e:
        print(f"milo {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"milo {args.command}: interrupted; the robot was stopped", file=sys.stderr)
        return 1


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default="policy", help="policy (default) or costmap")
    p.add_argument("--policy", default=None, help="policy file (default: $MILO_POLICY or the newest policies/*.pt)")
    p.add_argument("--segmenter", default="ground", choices=["ground", "colour", "segformer", "sam"],
                   help="walkable segmentation (ground: the weight-free default, region growing stopped at edges; "
                        "colour: its colour-only predecessor)")
    p.add_argument("--detector", default=None, choices=["lidar", "hog", "yolo"],
                   help="camera detector beside the LiDAR clusters (lidar: none). Default: hog on real camera "
                        "images, lidar on the sim backend's synthetic ones (HOG finds none of its flat-shaded "
                        "people, so it would cost 30-50 ms a frame for nothing)")
    p.add_argument("--depth", default="none", choices=["none", "depth-anything"],
                   help="pedestrian distance for camera-only people (none: floor projection)")
    p.add_argument("--allow-download", action="store_true", help="let model weights come from the hub")
    p.add_argument("--json", default=None, help="write the run's JSON here (default: OUT/guide.json)")
    p.add_argument("--quiet", action="store_true", help="no live status line")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("guide", help="run the whole onboard stack on a robot backend (default: a simulated Go2)")
    p.add_argument("--robot", default="sim", help="robot backend: sim (default)")
    p.add_argument("--scenario", nargs="+", default=None,
                   help=f"scenario files, shipped names or folders of them (default: {DEFAULT_SCENARIO})")
    p.add_argument("--generated", type=int, default=0, help="N generated worlds instead of scenarios")
    p.add_argument("--episodes", type=int, default=1, help="seeded episodes per scenario")
    p.add_argument("--seed", type=int, default=0, help="seed (episode k meets milo eval's episode k)")
    p.add_argument("--speed", type=float, default=None, help="walking speed at the start, m/s (default: scenario's)")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--realtime", action="store_true", help="run on the real clock with threads")
    speed.add_argument("--fast", action="store_true", help="simulated clock, as fast as possible (default)")
    p.add_argument("--duration-s", type=float, default=None, help="end each episode after this many seconds")
    p.add_argument("--perception", default="pipeline", choices=["pipeline", "oracle"],
                   help="pipeline: the onboard perception on the sensors (default); oracle: the simulator's own BEV "
                        "(sim only, a diagnostic that separates perception's errors from the runtime's)")
    p.add_argument("--sensors", default="full", choices=["full", "small"],
                   help="sim backend's synthetic sensors: full (Go2-like) or small (coarse, a few times cheaper)")
    p.add_argument("--inject", action="append", default=[], metavar="FAULT@T_S[+D_S]",
                   help="inject a fault at T_S seconds (repeatable), e.g. lidar_stale@5, crash:policy@3+0.5")
    p.add_argument("--record", default=None, help="MCAP recording path (default: OUT/guide.mcap)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--no-movie", action="store_true", help="do not write OUT/guide.gif")
    p.add_argument("--view", action="store_true",
                   help="live view on a Foxglove WebSocket server (the [view] extra); connect Foxglove to it")
    p.add_argument("--view-port", type=int, default=8765, help="port of the live view's server (on 127.0.0.1)")
    p.add_argument("--speech", default="text", choices=["none", "text", "espeak", "piper"],
                   help="what the dog says: text (default: printed and recorded), espeak (the system's espeak-ng), "
                        "piper (the [speech] extra: piper-tts, GPL-3.0, with a CC0 voice) or none")
    p.add_argument("--speech-wav", default=None, metavar="DIR", help="also write one WAV file per message here")
    p.add_argument("--out", default="out/guide", help="output folder")
    _common(p)
    p.set_defaults(func=lambda a: _run(_guide, a))

    r = sub.add_parser("replay", help="play a recording through the onboard stack (re-perceive, re-decide, compare)")
    r.add_argument("recording", help="an MCAP file written by milo guide (a file cut short by a crash is recovered)")
    r.add_argument("--realtime", action="store_true", help="original timing on the real clock (default: as fast "
                   "as possible on the recording's own time line)")
    r.add_argument("--fast", action="store_true", help="as fast as possible (the default)")
    r.add_argument("--record", default=None, help="record the replay's own run to this MCAP file")
    r.add_argument("--repair", default=None, metavar="OUT.mcap",
                   help="only rewrite the readable part of a recording cut short (a crash) as a complete MCAP "
                        "that Foxglove opens, then exit")
    _common(r)
    r.set_defaults(func=lambda a: _run(_replay, a))
