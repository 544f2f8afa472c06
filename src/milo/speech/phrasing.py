"""Words for what the dog says: clock-face directions, distances rounded for speech, faults and the D-pad's
acknowledgements, and the clean-up that keeps any text sayable. Pure functions, so the same inputs always
give the same text."""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from milo.speech.utterance import Kind, Priority

HOUR_RAD = math.pi / 6
"""One hour on the clock face."""


def clock_hour(bearing_rad: float) -> int:
    """Hour 1-12 of a direction relative to the direction of travel (radians, positive to the left):
    12 ahead, 3 right, 9 left."""
    return int(round(-bearing_rad / HOUR_RAD)) % 12 or 12


def hour_error(hour: int, bearing_rad: float) -> float:
    """How many hours (circular, >= 0) a stated ``hour`` is off the true direction ``bearing_rad``."""
    true = (-bearing_rad / HOUR_RAD) % 12
    d = abs(true - hour % 12) % 12
    return min(d, 12 - d)


def travel_heading(t_s: Sequence[float], poses: np.ndarray, at_s: float, *, min_move_m: float = 0.5,
                   max_window_s: float = 5.0) -> float:
    """The robot's direction of travel at ``at_s`` (odom radians) from its poses (x, y, yaw) at times ``t_s``
    (increasing): the direction of its last ``min_move_m`` of motion within ``max_window_s``, or the body's
    yaw when it has not moved that far (standing, starting). Clock hours are relative to this, not to the
    body's yaw: the policy walks a few tens of degrees crabwise, and the handler walks where the pair goes."""
    t = np.asarray(t_s, dtype=np.float64)
    p = np.asarray(poses, dtype=np.float64)
    k = int(np.searchsorted(t, at_s + 1e-9)) - 1
    if k < 0:
        return float(p[0, 2])
    j0 = int(np.searchsorted(t, t[k] - max_window_s - 1e-9))
    d = np.hypot(*(p[j0:k + 1, :2] - p[k, :2]).T)
    far = np.flatnonzero(d >= min_move_m)
    if not len(far):
        return float(p[k, 2])
    v = p[k, :2] - p[j0 + far[-1], :2]
    return math.atan2(v[1], v[0])


def say_distance(distance_m: float) -> str:
    """A distance as said: half metres below 3 m, whole metres beyond, "less than a metre" up close."""
    if distance_m < 0.75:
        return "less than a metre"
    value = round(distance_m * 2) / 2 if distance_m < 3 else float(round(distance_m))
    return f"{value:g} metre" + ("" if value == 1 else "s")


def say_options(options: Sequence[str]) -> str:
    """``["left", "straight"]`` -> "left and straight"."""
    return options[0] if len(options) == 1 else ", ".join(options[:-1]) + " and " + options[-1]


FAULT_WORDS: dict[str, str] = {
    "lidar_stale": "LiDAR lost", "lidar_invalid": "LiDAR data bad",
    "odometry_stale": "odometry lost", "odometry_invalid": "odometry data bad",
    "camera_stale": "camera lost", "camera_invalid": "camera image bad",
    "handle_stale": "handle sensor lost", "handle_invalid": "handle reading bad",
    "policy_invalid": "navigation error", "command_stale": "navigation stalled",
    "disconnected": "robot connection lost", "interrupted": "interrupted",
}
"""Fault keys (``milo.runtime.faults``) in words; ``crash:LOOP`` is "LOOP software failed"."""
LOOP_WORDS = {"lidar": "LiDAR", "odometry": "odometry", "camera": "camera", "policy": "navigation",
              "control": "control"}


def say_fault(key: str) -> str:
    """A fault key in words (an unknown key is read out with spaces)."""
    if key.startswith("crash:"):
        loop = key.split(":", 1)[1]
        return f"{LOOP_WORDS.get(loop, loop)} software failed"
    return FAULT_WORDS.get(key, key.replace("_", " "))


@dataclass(frozen=True, kw_only=True)
class Message:
    """Something to say, before the voice model gives it a time."""

    text: str
    kind: Kind
    priority: Priority
    topic: str
    """A newer message on the same topic replaces one still waiting (ten speed presses: one "speed 1.4")."""
    clock: int | None = None
    """Objects: the clock hour stated."""
    distance_m: float | None = None
    """Objects: the unrounded distance robot centre -> object centre."""
    again: bool = False
    """A message cut short, to be said again: it waits for silence, cutting nothing."""


_SPEED = re.compile(r"speed (?:stays )?(\d+(?:\.\d+)?)")
_TURN = re.compile(r"turn (left|right) (requested|cancelled)(: .*)?")


def acknowledge(kind: str, text: str, faults: Sequence[str] = (), at_junction: bool = False) -> Message | None:
    """The message for one ``milo.runtime.dpad.Transition`` (``kind``, ``text``), or None for those another
    message already covers (a fault's mode change, a single fault clearing). ``faults``: the fault keys active,
    for "cannot walk yet"; ``at_junction``: a junction is in view, for "turning left at the junction"."""
    if kind == "fault":
        return Message(text=f"stopping: {say_fault(text.split(': ', 1)[0])}", kind="fault", priority=Priority.SAFETY,
                   topic="fault:" + text.split(": ", 1)[0])
    if kind == "fault_cleared":
        return None
    if kind == "speed" or (kind == "ignored" and text.startswith("speed")):
        m = _SPEED.search(text)
        value = m.group(1) if m else ""
        said = f"speed {value}" if kind == "speed" else f"speed stays {value}"
        return Message(text=said.strip(), kind="state", priority=Priority.ACK, topic="speed")
    if kind == "ignored" and text.startswith("cannot resume"):
        why = ", ".join(say_fault(k) for k in faults) or "not ready"
        return Message(text=f"cannot walk yet: {why}", kind="state", priority=Priority.ACK, topic="mode")
    if kind == "mode":
        mode = text.split(":", 1)[0]
        if mode == "paused":
            return Message(text="paused", kind="state", priority=Priority.ACK, topic="mode")
        if mode == "walking":
            return Message(text="walking", kind="state", priority=Priority.ACK, topic="mode")
        if mode == "wait_resume":
            return Message(text="all clear: press centre to walk", kind="fault", priority=Priority.ACK, topic="mode")
        return None
    if kind == "turn":
        if text.startswith("turning "):
            side = text.split()[1]
            return Message(text=f"turning {side}" + (" at the junction" if at_junction else ""), kind="turn",
                       priority=Priority.ACK, topic="turn")
        m = _TURN.match(text)
        if m is not None:
            side, what, why = m.groups()
            said = (f"turn {side} at the next junction" if what == "requested" else
                    f"turn {side} cancelled" + (": not available" if why else ""))
            return Message(text=said, kind="turn", priority=Priority.ACK, topic="turn")
    said = speakable(text)
    return None if said is None else Message(text=said, kind="state", priority=Priority.ACK, topic=kind)


_UNSAYABLE = re.compile(r"[^A-Za-z0-9 .,:;'?!%+-]+")


def speakable(text: str, max_chars: int = 160) -> str | None:
    """``text`` as any engine can say it: accents folded to ASCII, other characters dropped, whitespace
    collapsed, cut at a word boundary to ``max_chars``; None when nothing sayable is left."""
    folded = unicodedata.normalize("NFKD", str(text)).encode("ascii", "ignore").decode("ascii")
    clean = " ".join(_UNSAYABLE.sub(" ", folded).split())
    if len(clean) > max_chars:
        cut = clean[:max_chars + 1].rsplit(" ", 1)[0] if " " in clean[:max_chars + 1] else clean[:max_chars]
        clean = cut[:max_chars].rstrip(" ,;:-")
    return clean or None
