"""Episode metrics from a recorded trace, and their summary over episodes.

Everything is computed from the trace alone (poses, handler positions, clearances, collision
flags, commands), so a hand-built trace tests every number. Samples are the state at reset and
after each step; a sample stands for the ``dt_s`` that led to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from milo.eval.scene import CLEARANCE_KINDS
from milo.geometry import body_to_world
from milo.nav.safety import Intervention
from milo.sim.rewards import COLLISION_TERMS

AGENTS: tuple[str, ...] = ("robot", "handler")
COLLISION_KINDS: tuple[str, ...] = ("off", "wall", "obst", "ped")
"""Collision kinds per agent, in the order of ``COLLISION_TERMS`` (robot first, then handler)."""
FAILING_KINDS: tuple[str, ...] = ("wall", "obst", "ped")
"""Collisions that make an episode fail; leaving the walkable area is measured, not failed."""
COMFORT_LINES_M: tuple[float, ...] = (0.25, 0.5)
"""The paper's comfort lines, drawn around obstacles: under 0.25 m is dangerously close."""
COMFORT_KINDS: tuple[str, ...] = ("obstacle", "pedestrian")
"""What the comfort lines surround. Walls are left out: walking 0.4 m from a corridor wall is
normal; wall clearance and wall contacts are reported on their own."""
PEDESTRIAN_NEAR_M = 1.0
"""Lateral motion while a pedestrian is this close to the robot is the paper's side-stepping
(it lasted until an overtaking pedestrian was at least a metre past)."""


@dataclass(kw_only=True)
class EpisodeTrace:
    """What one episode recorded; T steps give T + 1 samples."""

    dt_s: float
    robot_pose: list[np.ndarray] = field(default_factory=list)
    """(x, y, yaw) per sample."""
    handler_xy: list[np.ndarray] = field(default_factory=list)
    clearance_m: list[np.ndarray] = field(default_factory=list)
    """(2, 3) per sample: (robot, handler) x ``CLEARANCE_KINDS``."""
    collisions: list[np.ndarray] = field(default_factory=list)
    """(8,) bool per sample in ``COLLISION_TERMS`` order."""
    on_walkable: list[np.ndarray] = field(default_factory=list)
    """(2,) bool per sample: robot centre, handler centre on the true walkable ground."""
    command: list[np.ndarray] = field(default_factory=list)
    """(3,) executed (filtered) body twist per step."""
    interventions: list[frozenset[Intervention]] = field(default_factory=list)
    """Safety filter interventions per step."""
    goal_reached: list[bool] = field(default_factory=list)
    """Per sample."""
    pedestrians: list[np.ndarray] = field(default_factory=list)
    """(P, 3) x, y, radius (0: absent) per sample, where the simulator had them, when recorded."""

    def add_sample(self, pose: np.ndarray, handler_xy: np.ndarray, clearance_m: np.ndarray,
                   collisions: np.ndarray, on_walkable: np.ndarray, goal_reached: bool,
                   pedestrians: np.ndarray | None = None) -> None:
        """Record the state after a reset or a step (``pedestrians``: the simulator's (P, 3) rows)."""
        if pedestrians is not None:
            self.pedestrians.append(np.asarray(pedestrians, dtype=np.float64).reshape(-1, 3).copy())
        self.robot_pose.append(np.asarray(pose, dtype=np.float64).copy())
        self.handler_xy.append(np.asarray(handler_xy, dtype=np.float64).copy())
        self.clearance_m.append(np.asarray(clearance_m, dtype=np.float64).copy())
        self.collisions.append(np.asarray(collisions, dtype=bool).copy())
        self.on_walkable.append(np.asarray(on_walkable, dtype=bool).copy())
        self.goal_reached.append(bool(goal_reached))


def _finite(x: float) -> float | None:
    """JSON-safe number: None for inf / NaN."""
    return float(x) if math.isfinite(x) else None


def collision_events(flags: np.ndarray) -> np.ndarray:
    """(8,) number of collision events per term: rising edges of (T+1, 8) flags, a first-sample
    flag counting as one; a long scrape is one event."""
    f = np.asarray(flags, dtype=bool).reshape(-1, len(COLLISION_TERMS))
    prev = np.vstack([np.zeros((1, f.shape[1]), bool), f[:-1]])
    return (f & ~prev).sum(axis=0)


def jerk_rms(command: np.ndarray, yaw: np.ndarray, dt_s: float) -> float:
    """RMS of the translational jerk (m/s^3) of the executed command in the world frame."""
    if len(command) < 3:
        return 0.0
    v = body_to_world(np.column_stack([np.zeros((len(yaw), 2)), yaw]), command[:, :2])
    j = np.diff(v, n=2, axis=0) / dt_s**2
    return float(np.sqrt((j**2).sum(axis=1).mean()))


def episode_metrics(trace: EpisodeTrace) -> dict:
    """The per-episode numbers (JSON-ready; distances m, times s, speeds m/s)."""
    dt = trace.dt_s
    pose = np.array(trace.robot_pose).reshape(-1, 3)
    hxy = np.array(trace.handler_xy).reshape(-1, 2)
    clear = np.array(trace.clearance_m).reshape(-1, 2, 3)
    flags = np.array(trace.collisions).reshape(-1, len(COLLISION_TERMS))
    walk = np.array(trace.on_walkable).reshape(-1, 2)
    cmd = np.array(trace.command).reshape(-1, 3)
    steps = len(pose) - 1
    seg_r = np.linalg.norm(np.diff(pose[:, :2], axis=0), axis=1)
    seg_h = np.linalg.norm(np.diff(hxy, axis=0), axis=1)
    dist = float(seg_r.sum())
    events = collision_events(flags)
    per_km = dist / 1000.0
    collisions = {a: {k: int(events[i * 4 + j]) for j, k in enumerate(COLLISION_KINDS)} for i, a in enumerate(AGENTS)}
    collisions_per_km = {a: {k: (_finite(v / per_km) if per_km > 0 else None) for k, v in d.items()}
                         for a, d in collisions.items()}
    after = clear[1:]  # one sample per step interval
    nearest = after[:, :, [CLEARANCE_KINDS.index(k) for k in COMFORT_KINDS]].min(axis=2) if steps \
        else np.zeros((0, 2))
    under = {f"{line:g}": {a: float((nearest[:, i] < line).sum() * dt) for i, a in enumerate(AGENTS)}
             for line in COMFORT_LINES_M}
    min_clear = {a: {k: _finite(float(clear[:, i, j].min())) for j, k in enumerate(CLEARANCE_KINDS)}
                 for i, a in enumerate(AGENTS)}
    for i, a in enumerate(AGENTS):
        min_clear[a]["any"] = _finite(float(clear[:, i].min()))
    near_ped = after[:, 0, CLEARANCE_KINDS.index("pedestrian")] < PEDESTRIAN_NEAR_M
    reached = np.flatnonzero(trace.goal_reached)
    goal = bool(len(reached))
    failing = any(collisions[a][k] for a in AGENTS for k in FAILING_KINDS)
    counts = {w.value: sum(w in s for s in trace.interventions) for w in Intervention}
    return {
        "steps": steps,
        "duration_s": steps * dt,
        "goal_reached": goal,
        "success": goal and not failing,
        "completion_time_s": float(reached[0] * dt) if goal else None,
        "distance_m": {"robot": dist, "handler": float(seg_h.sum())},
        "mean_speed_mps": dist / (steps * dt) if steps else 0.0,
        "collisions": collisions,
        "collisions_per_km": collisions_per_km,
        "min_clearance_m": min_clear,
        "time_under_m_s": under,
        "off_walkable_m": {"robot": float(seg_r[~walk[1:, 0]].sum()), "handler": float(seg_h[~walk[1:, 1]].sum())},
        "jerk_rms_mps3": jerk_rms(cmd, pose[:-1, 2], dt),
        "lateral_rms_mps": float(np.sqrt((cmd[:, 1] ** 2).mean())) if len(cmd) else 0.0,
        "lateral_near_pedestrian_rms_mps": float(np.sqrt((cmd[near_ped, 1] ** 2).mean())) if near_ped.any()
        else None,
        "interventions": {"steps": sum(bool(s) for s in trace.interventions), **counts},
    }


def _mean(values: list[float]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _std(values: list[float]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.std(vals)) if vals else None


def _min(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(min(vals)) if vals else None


def summarize(episodes: list[dict]) -> dict:
    """Summary of episode records (``episode_metrics`` plus ``status``); errors count as failures."""
    ok = [e for e in episodes if e.get("status") == "ok"]
    n = len(episodes)
    km = sum(e["distance_m"]["robot"] for e in ok) / 1000.0
    coll = {a: {k: int(sum(e["collisions"][a][k] for e in ok)) for k in COLLISION_KINDS} for a in AGENTS}
    return {
        "episodes": n,
        "errors": n - len(ok),
        "success_rate": sum(bool(e.get("success")) for e in ok) / n if n else None,
        "goal_rate": sum(bool(e.get("goal_reached")) for e in ok) / n if n else None,
        "completion_time_s": {"mean": _mean([e["completion_time_s"] for e in ok]),
                              "std": _std([e["completion_time_s"] for e in ok])},
        "distance_km": km,
        "collisions": coll,
        "collisions_per_km": {a: {k: (v / km if km > 0 else None) for k, v in d.items()} for a, d in coll.items()},
        "episodes_with_collision": {a: {k: int(sum(e["collisions"][a][k] > 0 for e in ok)) for k in COLLISION_KINDS}
                                    for a in AGENTS},
        "min_clearance_m": {a: {k: _min([e["min_clearance_m"][a][k] for e in ok]) for k in (*CLEARANCE_KINDS, "any")}
                            for a in AGENTS},
        "mean_min_clearance_m": {a: _mean([e["min_clearance_m"][a]["any"] for e in ok]) for a in AGENTS},
        "time_under_m_s": {line: {a: _mean([e["time_under_m_s"][line][a] for e in ok]) for a in AGENTS}
                           for line in (f"{c:g}" for c in COMFORT_LINES_M)},
        "off_walkable_m": {a: _mean([e["off_walkable_m"][a] for e in ok]) for a in AGENTS},
        "mean_speed_mps": _mean([e["mean_speed_mps"] for e in ok]),
        "jerk_rms_mps3": _mean([e["jerk_rms_mps3"] for e in ok]),
        "lateral_rms_mps": _mean([e["lateral_rms_mps"] for e in ok]),
        "lateral_near_pedestrian_rms_mps": _mean([e["lateral_near_pedestrian_rms_mps"] for e in ok]),
        "interventions_per_episode": _mean([e["interventions"]["steps"] for e in ok]),
    }
