"""Sound out: the onboard computer's sound device through the system's player program, and WAV files.

Playback goes through ``aplay`` (ALSA: a sound card under ``/dev/snd``) or ``paplay`` (a PulseAudio or
PipeWire server), one process per message fed raw samples on stdin as the engine makes them, so a message
starts before it is fully synthesized and is cut short by ending its process. No device, no player or a
player that fails: playback is off with one message saying why, and speech goes on (printed, recorded, and
written to WAVs when asked).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import wave
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np


def find_player() -> tuple[list[str] | None, str]:
    """(the player's command line less its rate option, why) for this machine's sound device, or (None, why)."""
    if Path("/dev/snd").is_dir() and shutil.which("aplay"):
        return ["aplay", "-q", "-t", "raw", "-f", "S16_LE", "-c", "1"], "ALSA (aplay)"
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    pulse = os.environ.get("PULSE_SERVER") or (runtime and Path(runtime, "pulse", "native").exists())
    if pulse and shutil.which("paplay"):
        return ["paplay", "--raw", "--format=s16le", "--channels=1"], "PulseAudio (paplay)"
    if not Path("/dev/snd").is_dir() and not pulse:
        return None, "no sound device (no /dev/snd, no PulseAudio server)"
    return None, "no player program (Debian: apt-get install alsa-utils, or pulseaudio-utils)"


class AudioOut:
    """Plays int16 mono audio on the sound device; ``play`` blocks until the message ends or ``cut`` is set."""

    def __init__(self, player: list[str] | None = None, why: str = "") -> None:
        self.player = player
        self.why = why
        """Which device is used, or why none is."""

    @classmethod
    def detect(cls) -> AudioOut:
        return cls(*find_player())

    @property
    def available(self) -> bool:
        return self.player is not None

    def _command(self, rate_hz: int) -> list[str]:
        assert self.player is not None
        rate = f"--rate={rate_hz}" if self.player[0] == "paplay" else f"-r{rate_hz}"
        return [*self.player, rate, "-"]

    def play(self, first: np.ndarray, rest: Iterator[np.ndarray], rate_hz: int, cut: threading.Event,
             keep: list[np.ndarray]) -> str:
        """Play ``first`` then the rest as it comes (each chunk also appended to ``keep``); returns ``played``,
        ``interrupted`` or ``failed: why`` (playback is then off for good)."""
        if self.player is None:
            keep.extend(rest)
            return "no device"
        try:
            proc = subprocess.Popen(self._command(rate_hz), stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
        except OSError as e:
            self.player, self.why = None, f"{self.player[0]} failed to start: {e}"
            keep.extend(rest)
            return f"failed: {self.why}"
        try:
            for chunk in _chain(first, rest, keep):
                if cut.is_set():
                    proc.kill()
                    return "interrupted"
                proc.stdin.write(chunk.astype("<i2").tobytes())
            proc.stdin.close()
            while proc.poll() is None:
                if cut.wait(0.02):
                    proc.kill()
                    return "interrupted"
            if proc.returncode:
                self.player, self.why = None, f"the player exited with {proc.returncode}"
                return f"failed: {self.why}"
            return "played"
        except OSError as e:  # a player that died mid-message (device gone): off for good, speech goes on
            proc.kill()
            self.player, self.why = None, f"playback failed: {e}"
            return f"failed: {self.why}"
        finally:
            proc.wait()


def _chain(first: np.ndarray, rest: Iterable[np.ndarray], keep: list[np.ndarray]) -> Iterator[np.ndarray]:
    yield first
    for chunk in rest:
        keep.append(chunk)
        yield chunk


def write_wav(path: Path, chunks: Iterable[np.ndarray], rate_hz: int) -> Path:
    """A mono 16-bit WAV file of ``chunks``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate_hz)
        for chunk in chunks:
            w.writeframes(np.asarray(chunk, dtype="<i2").tobytes())
    return path
