"""The runtime sink that speaks: ``Runtime(sinks=[Speaker(...)])``.

The loops' calls (``scene``, ``transition``, ``state``, ``command``) only put a reference on a queue and
return. One thread (``milo-speech``) hands the inputs in order to the ``SpeechPlanner``, which decides what to
say; each decision is recorded (the recorder's ``/speech`` topic) and kept for ``milo guide --json``. A second
thread (``milo-voice``) prints it, synthesizes it with the engine, writes its WAV when asked and plays it on
the sound device; a message that interrupts cuts the one playing short. Latency, from the decision to the
first audio sample, is measured per message on the wall clock (``/speech/audio``).

Decisions use the runtime's clock as the inputs carry it, so on the simulated clock a run says the same things
at the same times however far the voice lags; ``close`` drains both queues.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from milo.speech.audio import AudioOut, write_wav
from milo.speech.engines import SpeechEngine, TextEngine
from milo.speech.phrasing import speakable
from milo.speech.planner import PlannerConfig, SpeechPlanner
from milo.speech.utterance import Priority, Utterance


@dataclass(frozen=True, kw_only=True)
class SpeakerConfig:
    """Queues, limits and outputs of the speaker."""

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    max_inputs: int = 256
    """Inputs waiting for the planner beyond this drop the oldest scene (transitions are never dropped)."""
    max_chars: int = 160
    """Longer messages are cut at a word boundary before the engine sees them."""
    stale_s: float = 2.0
    """A message whose turn to play comes this long after its decision (wall clock) is not played."""
    print_text: bool = True
    """Print every message (the text engine's only output)."""


class Speaker:
    """Runtime sink: decides in its own thread what to say, and says it; see the module docstring."""

    def __init__(self, engine: SpeechEngine | None = None, *, clock: Callable[[], float] | None = None,
                 recorder: Any = None, audio: AudioOut | None = None, wav_dir: Path | None = None,
                 config: SpeakerConfig | None = None, out: TextIO | None = None) -> None:
        self.config = config or SpeakerConfig()
        self.clock = clock
        """The runtime's clock: a transition is handled when it reaches the speaker, not when its press was
        stamped (the control loop reads presses at 10 Hz); None: at its own stamp."""
        self.engine = engine or TextEngine()
        self.recorder = recorder
        self.audio = audio or AudioOut(None, "no playback")
        self.wav_dir = Path(wav_dir) if wav_dir is not None else None
        self.out = out or sys.stderr
        self.planner = SpeechPlanner(self.config.planner)
        self.utterances: list[Utterance] = []
        """Every message decided, in order (``milo guide --json``'s ``speech``)."""
        self.latencies_s: list[float] = []
        """Per message that reached the engine: decision -> first audio sample (text: -> printed), wall clock."""
        self.outcomes: list[str] = []
        """Per message: played, interrupted, no device, stale, printed, failed: ..."""
        self.errors: list[str] = []
        self.dropped = 0
        """Scene inputs dropped because the planner fell behind."""
        self._inputs: deque[tuple[str, tuple[Any, ...]]] = deque()
        self._voice: deque[tuple[Utterance, float]] = deque()
        self._cond = threading.Condition()
        self._cut = threading.Event()
        self._playing: Utterance | None = None
        self._closed = False
        self._threads: list[threading.Thread] = []

    # -- runtime sink (the loops' side: store and return) -------------------------------

    def scene(self, t_s: float, pose: np.ndarray, fused: Any, lidar_objects: Any) -> None:
        """Each policy step: odom pose, ``FusedBev``, ``LidarObjects`` (or None)."""
        self._put("scene", (t_s, np.array(pose, dtype=np.float64), fused, lidar_objects))

    def transition(self, tr: Any) -> None:
        """Each ``milo.runtime.dpad.Transition``."""
        now = tr.t_s if self.clock is None else max(tr.t_s, self.clock())
        self._put("transition", (now, tr.kind, tr.text))

    def state(self, t_s: float, data: dict[str, Any]) -> None:
        self._put("state", (t_s, {"mode": data.get("mode")}))

    def command(self, t_s: float, requested: Any, sent: Any, interventions: Any = ()) -> None:
        self._put("command", (t_s, float(requested[0]), float(sent[0])))

    def _put(self, kind: str, args: tuple[Any, ...]) -> None:
        with self._cond:
            if self._closed:
                return
            if len(self._inputs) >= self.config.max_inputs:
                k = next((i for i, (what, _) in enumerate(self._inputs) if what in ("scene", "command")), None)
                if k is not None:
                    del self._inputs[k]
                    self.dropped += 1
            self._inputs.append((kind, args))
            self._cond.notify_all()

    # -- lifecycle ------------------------------------------------------------------------

    def start(self) -> Speaker:
        """Start the deciding and the speaking threads."""
        if self._threads:
            raise RuntimeError("speaker already started")
        self._threads = [threading.Thread(target=self._decide_loop, name="milo-speech", daemon=True),
                         threading.Thread(target=self._voice_loop, name="milo-voice", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def close(self, timeout_s: float = 30.0) -> None:
        """Decide on every input given, say (or skip, when stale) what is left, stop the threads."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        for t in self._threads:
            t.join(timeout=timeout_s)

    def __enter__(self) -> Speaker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def speech_json(self) -> list[dict[str, Any]]:
        """``milo guide``'s ``speech`` list: {t_s, text, kind, clock, distance_m} per message."""
        return [u.to_json() for u in self.utterances]

    # -- deciding -------------------------------------------------------------------------

    def _decide_loop(self) -> None:
        while True:
            with self._cond:
                while not self._inputs and not self._closed:
                    self._cond.wait()
                if not self._inputs:
                    break
                kind, args = self._inputs.popleft()
            try:
                decided = self._decide(kind, args)
            except Exception as e:  # a bad input costs that input's messages, never the robot or the thread
                self.errors.append(f"{kind} at t={args[0]:.3f} s: {type(e).__name__}: {e}")
                continue
            for u in decided:
                self._emit(u)
        with self._cond:
            self._voice.append((None, 0.0))
            self._cond.notify_all()

    def _decide(self, kind: str, args: tuple[Any, ...]) -> list[Utterance]:
        p = self.planner
        if kind == "scene":
            return p.on_scene(*args)
        if kind == "transition":
            return p.on_transition(*args)
        if kind == "state":
            return p.on_state(*args)
        return p.on_command(*args)

    def _emit(self, u: Utterance) -> None:
        self.utterances.append(u)
        if self.recorder is not None:
            self.recorder.json("/speech", u.t_s, {**u.to_json(), "priority": u.priority.name.lower(),
                                                  "engine": self.engine.name})
        with self._cond:
            if u.interrupts:
                self._voice = deque(item for item in self._voice if item[0] is None or item[0].priority <= u.priority)
                playing = self._playing
                if playing is not None and (u.priority < playing.priority or u.priority == Priority.ACK):
                    self._cut.set()
            self._voice.append((u, time.perf_counter()))
            self._cond.notify_all()

    # -- speaking -------------------------------------------------------------------------

    def _voice_loop(self) -> None:
        while True:
            with self._cond:
                while not self._voice:
                    self._cond.wait()
                u, decided = self._voice.popleft()
                if u is None:
                    return
                self._playing = u
                self._cut.clear()
            try:
                outcome, latency = self._say(u, decided)
            except Exception as e:  # an engine that chokes on a message costs that message only
                outcome, latency = f"failed: {type(e).__name__}: {e}", None
                self.errors.append(f"engine {self.engine.name} on {u.text!r}: {outcome}")
            with self._cond:
                self._playing = None
            self.outcomes.append(outcome)
            if latency is not None:
                self.latencies_s.append(latency)
            if self.recorder is not None:
                self.recorder.json("/speech/audio", u.t_s, {"text": u.text, "outcome": outcome,
                                                            "latency_ms": None if latency is None else latency * 1e3})

    def _say(self, u: Utterance, decided: float) -> tuple[str, float | None]:
        text = speakable(u.text, self.config.max_chars) or ""
        if self.config.print_text:
            print(f"speech {u.t_s:7.2f} s [{u.kind}] {text}", file=self.out, flush=True)
        if self.engine.sample_rate_hz == 0:
            return "printed", time.perf_counter() - decided
        stale = time.perf_counter() - decided > self.config.stale_s
        if stale and self.wav_dir is None:
            return "stale", None
        chunks = iter(self.engine.synthesize(text))
        first = next(chunks, None)
        latency = time.perf_counter() - decided
        if first is None:
            return "no audio", latency
        kept: list[np.ndarray] = [first]
        if stale or self._cut.is_set():
            kept.extend(chunks)
            outcome = "stale" if stale else "interrupted"
        else:
            outcome = self.audio.play(first, chunks, self.engine.sample_rate_hz, self._cut, kept)
        if self.wav_dir is not None:
            write_wav(self.wav_dir / f"{len(self.outcomes):04d}_{u.t_s:08.2f}s_{u.kind}.wav", kept,
                      self.engine.sample_rate_hz)
        return outcome, latency


def load_voice(name: str, out: TextIO | None = None) -> tuple[SpeechEngine, AudioOut]:
    """The engine ``name`` and the sound device for a run. An engine that cannot be loaded (program, package
    or voice missing) is replaced by text with one line on ``out`` naming what to install; no sound device is
    one line too (speech goes on printed, recorded and, when asked, written to WAVs)."""
    from milo.speech.engines import EngineUnavailableError, load_engine

    out = out or sys.stderr
    try:
        engine = load_engine(name)
    except EngineUnavailableError as e:
        print(f"speech: {e}; speaking text instead", file=out)
        engine = TextEngine()
    audio = AudioOut.detect() if engine.sample_rate_hz else AudioOut(None, "text only")
    if engine.sample_rate_hz and not audio.available:
        print(f"speech: {audio.why}: {engine.name} is not played (--speech-wav DIR writes it)", file=out)
    return engine, audio
