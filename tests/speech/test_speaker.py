"""The runtime sink: the loops' calls only store, the messages come from its own threads, reach the recorder
and survive a failing engine; a missing engine falls back to text with one line."""

from __future__ import annotations

import io
import sys
import threading
import time

import numpy as np

from milo.runtime.dpad import Transition
from milo.speech.audio import AudioOut, write_wav
from milo.speech.engines import TextEngine
from milo.speech.speaker import Speaker, load_voice

from .conftest import bin_at, corridor, fused, lidar


class FakeRecorder:
    def __init__(self):
        self.messages = []

    def json(self, topic, t_s, data):
        self.messages.append((topic, t_s, data))


class BrokenEngine:
    name = "broken"
    sample_rate_hz = 16000

    def synthesize(self, text):
        raise RuntimeError("the voice choked")

    def describe(self):
        return {"engine": self.name}


class SlowEngine(BrokenEngine):
    """Yields audio slowly, so a test can interrupt it."""

    name = "slow"

    def synthesize(self, text):
        for _ in range(50):
            time.sleep(0.02)
            yield np.zeros(320, dtype=np.int16)


def test_loop_calls_return_at_once_and_messages_reach_the_record():
    recorder, out = FakeRecorder(), io.StringIO()
    speaker = Speaker(TextEngine(), recorder=recorder, out=out).start()
    frame, objects = fused(corridor()), lidar([bin_at(4.0, -1.5)])
    t0 = time.perf_counter()
    for k in range(40):
        speaker.scene(k * 0.25, np.array([0.9 * k * 0.25, 0.0, 0.0]), frame, objects)
        speaker.command(k * 0.25, [0.9, 0, 0], [0.9, 0, 0], [])
    speaker.transition(Transition(t_s=5.0, kind="speed", text="speed 1.0 m/s"))
    assert time.perf_counter() - t0 < 0.05, "the loops' side only stores"
    assert threading.current_thread().name not in ("milo-speech", "milo-voice")
    speaker.close()
    texts = [u["text"] for u in speaker.speech_json()]
    assert texts[0].startswith("bin at 1 o'clock") and "speed 1.0" in texts
    assert [m[0] for m in recorder.messages].count("/speech") == len(texts)
    assert {m[2]["priority"] for m in recorder.messages if m[0] == "/speech"} == {"scene", "ack"}
    assert "speech    5.00 s [state] speed 1.0" in out.getvalue()
    assert all(o == "printed" for o in speaker.outcomes) and len(speaker.latencies_s) == len(texts)


def test_a_failing_engine_costs_its_messages_only(tmp_path):
    speaker = Speaker(BrokenEngine(), wav_dir=tmp_path, out=io.StringIO()).start()
    speaker.transition(Transition(t_s=1.0, kind="mode", text="paused: paused by the handler"))
    speaker.close()
    assert [u.text for u in speaker.utterances] == ["paused"]
    assert speaker.outcomes == ["failed: RuntimeError: the voice choked"] and speaker.errors


def test_a_fault_cuts_the_message_being_spoken(tmp_path):
    # a stand-in sound device: a player that takes the samples in slowly, as a real one plays them
    player = [sys.executable, "-c", "import sys, time\nwhile sys.stdin.buffer.read(640): time.sleep(0.02)"]
    speaker = Speaker(SlowEngine(), audio=AudioOut(player, "test"), wav_dir=tmp_path, out=io.StringIO()).start()
    speaker.scene(0.0, np.zeros(3), fused(corridor()), lidar([bin_at(3.0, 0.0)]))
    speaker.scene(0.25, np.array([0.2, 0.0, 0.0]), fused(corridor()), lidar([bin_at(3.0, 0.0)]))
    time.sleep(0.1)
    speaker.transition(Transition(t_s=0.5, kind="fault", text="lidar_stale: x"))
    speaker.close()
    assert [u.kind for u in speaker.utterances] == ["obstacle", "fault"]
    assert speaker.outcomes[0] == "interrupted" and len(list(tmp_path.glob("*.wav"))) == 2


def test_a_missing_engine_is_one_line_and_text(monkeypatch):
    from milo.speech import engines

    monkeypatch.setattr(engines.shutil, "which", lambda name: None)
    out = io.StringIO()
    engine, audio = load_voice("espeak", out)
    assert engine.name == "text" and not audio.available
    (line,) = out.getvalue().splitlines()
    assert "espeak-ng" in line and "apt-get install espeak-ng" in line and "text instead" in line


def test_wav_files_are_mono_16_bit(tmp_path):
    import wave

    path = write_wav(tmp_path / "a" / "x.wav", [np.arange(100, dtype=np.int16)] * 3, 22050)
    with wave.open(str(path)) as w:
        assert (w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()) == (1, 2, 22050, 300)
