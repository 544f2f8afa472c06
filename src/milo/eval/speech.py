"""Speech scored on the simulator's truth: what the dog said against where things really were when it said it.

- Objects: an obstacle or pedestrian message is right when a true obstacle (or person) of its kind was within
  1 clock hour of the stated hour and 0.5 m of the stated (unrounded) distance at the message's time, the
  hour taken relative to the true direction of travel (``milo.speech.phrasing.travel_heading`` on the
  simulator's poses, the definition the dog speaks by).
- Acknowledgements: every D-pad press and every fault has a message of its kind (state or turn; fault)
  starting within 0.5 s, the engine's latency to the first audio sample added.
- Junctions: every junction of the world's paths (three or more ways meeting) that the robot reached, more
  than ``startup_s`` into the run, was announced ("junction ahead: ...") before the robot centre came within
  half the widest meeting path's width of it.
- Rate: scene messages (the lowest priority) per minute and the shortest gap between two.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from milo.speech.phrasing import hour_error, travel_heading
from milo.speech.utterance import Priority, Utterance
from milo.world.model import World

PRESS_KINDS = ("speed", "ignored")
"""Transition kinds that are always a D-pad press's result (with ``mode`` and ``turn`` ones from the handler)."""


@dataclass(frozen=True, kw_only=True)
class SpeechScoreConfig:
    """Tolerances of the speech measurements (the issue's numbers)."""

    clock_tolerance_h: float = 1.0
    distance_tolerance_m: float = 0.5
    ack_within_s: float = 0.5
    startup_s: float = 3.0
    """Junctions reached this early are left out (nothing of them was in view before the run began)."""
    junction_lead_max_s: float = 20.0
    """An announcement counts for a junction when made at most this long before reaching it..."""
    junction_near_m: float = 6.0
    """...with the robot at most this far from it."""


def is_press(kind: str, text: str) -> bool:
    """Whether a ``milo.runtime.dpad.Transition`` is the state machine's answer to a D-pad press."""
    if kind in PRESS_KINDS:
        return True
    if kind == "mode":
        return text.endswith("by the handler")
    return kind == "turn" and (text.endswith("requested") or text.endswith("cancelled") or "(replaces" in text)


def world_junctions(world: World) -> list[tuple[np.ndarray, float]]:
    """(point, reach radius) of every place where three or more ways of the world's paths meet."""
    lines = [(p.centerline(), p.width_m) for p in world.paths]
    out: list[tuple[np.ndarray, float]] = []
    for i in range(len(lines)):
        for j in range(i + 1, len(lines)):
            (a, wa), (b, wb) = lines[i], lines[j]
            d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
            ia, ib = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[ia, ib] > 0.5 * max(wa, wb):
                continue
            point = 0.5 * (a[ia] + b[ib])
            ways = sum(_ways(line, point) for line in (a, b))
            if ways >= 3 and all(np.hypot(*(q - point)) > 1.0 for q, _ in out):
                out.append((point, 0.5 * max(wa, wb)))
    return out


def _ways(line: np.ndarray, point: np.ndarray, reach_m: float = 1.0) -> int:
    """How many ways a centre line leaves ``point`` (2 through it, 1 from its end)."""
    k = int(np.argmin(np.linalg.norm(line - point, axis=1)))
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    before, after = seg[:k].sum(), seg[k:].sum()
    return int(before >= reach_m) + int(after >= reach_m)


def _truth_at(truth: Sequence[Any], t: np.ndarray, at_s: float) -> Any:
    return truth[min(int(np.searchsorted(t, at_s - 1e-9)), len(truth) - 1)]


def object_accuracy(utterances: Sequence[Utterance], truth: Sequence[Any], world: World,
                    config: SpeechScoreConfig | None = None) -> dict[str, Any]:
    """Share of obstacle / pedestrian messages (those stating a clock hour) that were right; per message the
    errors to the best-fitting true object of its kind."""
    cfg = config or SpeechScoreConfig()
    t = np.array([s.t_s for s in truth])
    poses = np.array([s.pose for s in truth])
    obstacles = np.array([o.center for o in world.obstacles], dtype=np.float64).reshape(-1, 2)
    rows = []
    for u in utterances:
        if u.kind not in ("obstacle", "pedestrian") or u.clock is None or u.distance_m is None:
            continue
        s = _truth_at(truth, t, u.t_s)
        heading = travel_heading(t, poses, u.t_s)
        peds = np.asarray(s.peds)
        things = obstacles if u.kind == "obstacle" else peds[peds[:, 2] > 0, :2]
        best = None
        for xy in things:
            d = xy - s.pose[:2]
            dist = float(math.hypot(*d))
            hours = hour_error(u.clock, math.remainder(math.atan2(d[1], d[0]) - heading, 2 * math.pi))
            err = (hours / cfg.clock_tolerance_h) ** 2 + ((dist - u.distance_m) / cfg.distance_tolerance_m) ** 2
            if best is None or err < best[0]:
                best = (err, hours, dist - u.distance_m)
        ok = best is not None and best[1] <= cfg.clock_tolerance_h and abs(best[2]) <= cfg.distance_tolerance_m
        rows.append({"t_s": u.t_s, "kind": u.kind, "text": u.text, "right": ok,
                     "hour_error": None if best is None else round(best[1], 3),
                     "distance_error_m": None if best is None else round(best[2], 3)})
    right = sum(r["right"] for r in rows)
    return {"messages": len(rows), "right": right, "share_right": right / len(rows) if rows else None,
            "wrong": [r for r in rows if not r["right"]]}


def acknowledgements(utterances: Sequence[Utterance], transitions: Sequence[Any], engine_latency_s: float = 0.0,
                     config: SpeechScoreConfig | None = None) -> dict[str, Any]:
    """Delay from each D-pad press and each fault to the first message of its kind at or after it, plus the
    engine's latency to the first audio sample."""
    cfg = config or SpeechScoreConfig()
    out: dict[str, Any] = {}
    for what, kinds, pick in (("presses", ("state", "turn"), lambda tr: is_press(tr.kind, tr.text)),
                              ("faults", ("fault",), lambda tr: tr.kind == "fault")):
        delays = []
        for tr in transitions:
            if not pick(tr):
                continue
            first = next((u.t_s for u in utterances if u.kind in kinds and u.t_s >= tr.t_s - 1e-9), None)
            delays.append(None if first is None else first - tr.t_s + engine_latency_s)
        within = sum(d is not None and d <= cfg.ack_within_s + 1e-9 for d in delays)
        out[what] = {"count": len(delays), "within_s": within,
                     "max_delay_s": max((d for d in delays if d is not None), default=None),
                     "missing": sum(d is None for d in delays)}
    return out


def junction_announcements(utterances: Sequence[Utterance], truth: Sequence[Any], world: World,
                           config: SpeechScoreConfig | None = None) -> dict[str, Any]:
    """Junctions the robot reached and whether (and how far ahead) each was announced before."""
    cfg = config or SpeechScoreConfig()
    t = np.array([s.t_s for s in truth])
    xy = np.array([s.pose[:2] for s in truth])
    rows = []
    for point, radius in world_junctions(world):
        dist = np.hypot(*(xy - point).T)
        inside = np.flatnonzero(dist <= radius)
        if not len(inside) or t[inside[0]] - t[0] < cfg.startup_s:
            continue
        reach_s = float(t[inside[0]])
        said = [u for u in utterances if u.kind == "junction" and u.text.startswith("junction")
                and reach_s - cfg.junction_lead_max_s <= u.t_s <= reach_s
                and dist[min(int(np.searchsorted(t, u.t_s)), len(t) - 1)] <= cfg.junction_near_m]
        first = said[0] if said else None
        rows.append({"junction_xy_m": [round(float(v), 2) for v in point], "reached_s": round(reach_s, 3),
                     "announced": first is not None, "text": None if first is None else first.text,
                     "lead_s": None if first is None else round(reach_s - first.t_s, 3),
                     "lead_m": None if first is None else
                     round(float(dist[min(int(np.searchsorted(t, first.t_s)), len(t) - 1)]) - radius, 3)})
    announced = sum(r["announced"] for r in rows)
    return {"reached": len(rows), "announced": announced, "share_announced": announced / len(rows) if rows else None,
            "junctions": rows}


def message_rate(utterances: Sequence[Utterance], duration_s: float) -> dict[str, Any]:
    """Messages per minute (all, and scene messages), and the shortest gap between two scene messages."""
    scene = [u.t_s for u in utterances if u.priority == Priority.SCENE]
    minutes = max(duration_s, 1e-9) / 60
    by_kind: dict[str, int] = {}
    for u in utterances:
        by_kind[u.kind] = by_kind.get(u.kind, 0) + 1
    return {"messages": len(utterances), "scene_messages": len(scene), "per_min": len(utterances) / minutes,
            "scene_per_min": len(scene) / minutes, "by_kind": by_kind,
            "min_scene_gap_s": float(np.diff(scene).min()) if len(scene) > 1 else None}


def score_speech(utterances: Sequence[Utterance], truth: Sequence[Any], world: World, transitions: Sequence[Any],
                 duration_s: float, engine_latency_s: float = 0.0,
                 config: SpeechScoreConfig | None = None) -> dict[str, Any]:
    """Every measurement of one episode: ``truth`` the simulator's samples (``milo.robot.sim.TruthSample``:
    t_s, pose, peds), ``transitions`` the runtime's state-machine transitions."""
    return {"objects": object_accuracy(utterances, truth, world, config),
            "acknowledgements": acknowledgements(utterances, transitions, engine_latency_s, config),
            "junctions": junction_announcements(utterances, truth, world, config),
            "rate": message_rate(utterances, duration_s)}
