"""Injected faults (``milo guide --inject FAULT@T_S[+D_S]``): what the runtime must survive, on demand.

An injection acts on what the runtime reads, never on the backend itself, so the same faults can be
injected into a simulated, replayed or real run. From ``T_S`` (seconds from the episode's start)
for ``D_S`` seconds (default 1 s):
- ``lidar_stale``, ``odometry_stale``, ``camera_stale``, ``handle_stale``: the stream freezes at its
  last message (detectable once that message is older than the stream's bound);
- ``lidar_nan``, ``pose_nan``: new LiDAR sweeps / odometry messages carry NaN values;
- ``policy_nan``: the controller's commands are NaN;
- ``crash:LOOP``: every tick of that loop (lidar, odometry, camera, policy, control) raises;
- ``disconnect``: the backend reports a lost connection and every stream freezes;
- ``obstacle``: sweeps carry a wall of points 0.15 m ahead of the footprint's front, fixed in odom
  where the robot was when it appeared (inside the safety filter's critical distance).

Each injection records when it became detectable, from which the runtime's stop latency is measured.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.geometry import GO2, body_to_world
from milo.perception.types import LidarScan, Odometry
from milo.rates import STALE, StaleBounds
from milo.robot.base import BackendHealth

LOOPS: tuple[str, ...] = ("odometry", "lidar", "camera", "policy", "control")
"""The runtime's loops, in scheduling order (at equal times the pose comes first, the command last)."""

STALE_FAULTS: dict[str, str] = {"lidar_stale": "lidar", "odometry_stale": "odometry", "camera_stale": "camera",
                                "handle_stale": "handle"}
FAULTS: tuple[str, ...] = (*STALE_FAULTS, "lidar_nan", "pose_nan", "policy_nan", *(f"crash:{n}" for n in LOOPS),
                           "disconnect", "obstacle")
"""Every injectable fault."""

FAULT_KEYS: dict[str, str] = {
    **{f: f for f in STALE_FAULTS},
    "lidar_nan": "lidar_invalid",
    "pose_nan": "odometry_invalid",
    "policy_nan": "policy_invalid",
    **{f"crash:{n}": f"crash:{n}" for n in LOOPS},
    "disconnect": "disconnected",
}
"""Injected fault -> the runtime fault key that must stop the robot (``obstacle`` is the safety
filter's, not a fault)."""

DEFAULT_DURATION_S = 1.0
OBSTACLE_AHEAD_M = 0.15
"""Gap between the footprint's front and the injected obstacle (the filter's critical distance is 0.2 m)."""


class InjectionError(ValueError):
    """A malformed ``--inject`` value."""


class InjectedCrash(RuntimeError):
    """Raised inside a loop by ``crash:LOOP``."""


@dataclass(frozen=True, kw_only=True)
class Injection:
    """One fault to inject."""

    fault: str
    """One of ``FAULTS``."""
    t_s: float
    """Start, seconds from the episode's start."""
    duration_s: float = DEFAULT_DURATION_S


def parse_injection(text: str) -> Injection:
    """``FAULT@T_S`` or ``FAULT@T_S+D_S`` -> ``Injection``; ``InjectionError`` says what is wrong."""
    m = re.fullmatch(r"\s*([a-z_:]+)@([^+]+?)(?:\+(.+))?\s*", text)
    if not m:
        raise InjectionError(f"--inject {text!r}: expected FAULT@T_S or FAULT@T_S+D_S, e.g. lidar_stale@5 or "
                             "crash:policy@3+0.5")
    fault, t_txt, d_txt = m.groups()
    if fault not in FAULTS:
        raise InjectionError(f"--inject {text!r}: unknown fault {fault!r}; expected one of {', '.join(FAULTS)}")
    try:
        t = float(t_txt)
        d = DEFAULT_DURATION_S if d_txt is None else float(d_txt)
    except ValueError:
        raise InjectionError(f"--inject {text!r}: the time and duration must be numbers of seconds") from None
    if not (math.isfinite(t) and t >= 0):
        raise InjectionError(f"--inject {text!r}: the time must be >= 0 s, got {t_txt}")
    if not (math.isfinite(d) and d > 0):
        raise InjectionError(f"--inject {text!r}: the duration must be > 0 s, got {d_txt}")
    return Injection(fault=fault, t_s=t, duration_s=d)


@dataclass(kw_only=True)
class InjectionRecord:
    """What happened to one injection."""

    injection: Injection
    start_s: float
    """Absolute start on the backend's clock."""
    detectable_s: float | None = None
    """When the runtime could first have seen it (stale: the frozen message passed its bound)."""
    applied: bool = False
    obstacle_odom_m: np.ndarray | None = field(default=None, repr=False)
    """(K, 3) points of an injected obstacle."""

    @property
    def end_s(self) -> float:
        return self.start_s + self.injection.duration_s

    def to_json(self) -> dict[str, Any]:
        return {"fault": self.injection.fault, "injected_t_s": self.injection.t_s,
                "duration_s": self.injection.duration_s, "applied": self.applied,
                "detectable_t_s": None if self.detectable_s is None else self.detectable_s - (
                    self.start_s - self.injection.t_s)}


class FaultInjector:
    """Applies injections to what the runtime reads; times are from ``episode_start_s``."""

    def __init__(self, injections: list[Injection], episode_start_s: float = 0.0, stale: StaleBounds = STALE) -> None:
        self.stale = stale
        self.records = [InjectionRecord(injection=i, start_s=episode_start_s + i.t_s) for i in injections]
        self._last: dict[str, Any] = {}
        self._frozen: dict[tuple[int, str], Any] = {}
        self._pose: Odometry | None = None

    def _active(self, now_s: float, *faults: str) -> list[InjectionRecord]:
        return [r for r in self.records if r.injection.fault in faults and r.start_s <= now_s < r.end_s]

    def _detect(self, r: InjectionRecord, at_s: float) -> None:
        if not r.applied:
            r.applied = True
            r.detectable_s = at_s

    def stream(self, stream: str, message: Any, now_s: float) -> Any:
        """The message of ``stream`` as the runtime should see it now."""
        freezing = [r for r in self._active(now_s, "disconnect", *STALE_FAULTS)
                    if r.injection.fault == "disconnect" or STALE_FAULTS[r.injection.fault] == stream]
        if freezing:
            r = freezing[0]
            frozen = self._frozen.setdefault((id(r), stream), self._last.get(stream))
            if r.injection.fault == "disconnect":
                self._detect(r, r.start_s)
            else:
                at = r.start_s if frozen is None else max(r.start_s, frozen.stamp_s + self.stale.for_stream(stream))
                if at < r.end_s:  # a freeze shorter than the stream's bound is never a fault
                    self._detect(r, at)
            return frozen
        self._last[stream] = message
        if message is None:
            return None
        if stream == "odometry":
            self._pose = message
            for r in self._active(now_s, "pose_nan"):
                if message.stamp_s >= r.start_s:
                    self._detect(r, r.start_s)
                    return dataclasses.replace(message, pose=(math.nan, *message.pose[1:]))
        if stream == "lidar":
            for r in self._active(now_s, "lidar_nan"):
                if message.stamp_s >= r.start_s:
                    self._detect(r, r.start_s)
                    pts = np.array(message.points_odom_m, copy=True)
                    pts[: max(1, len(pts) // 20)] = np.nan
                    return dataclasses.replace(message, points_odom_m=pts)
            for r in self._active(now_s, "obstacle"):
                if message.stamp_s >= r.start_s and self._pose is not None:
                    return self._with_obstacle(r, message)
        return message

    def _with_obstacle(self, r: InjectionRecord, scan: LidarScan) -> LidarScan:
        if r.obstacle_odom_m is None:
            lat = np.arange(-0.3, 0.301, 0.05)
            z = np.arange(0.1, 0.51, 0.05)
            yy, zz = np.meshgrid(lat, z)
            xy = body_to_world(np.asarray(self._pose.pose), np.column_stack(
                [np.full(yy.size, GO2.half_length_m + OBSTACLE_AHEAD_M), yy.ravel()]))
            r.obstacle_odom_m = np.column_stack([xy, zz.ravel()]).astype(np.float32)
            self._detect(r, scan.stamp_s)
        pts = np.concatenate([scan.points_odom_m, r.obstacle_odom_m])
        dt = np.concatenate([scan.point_dt_s, np.zeros(len(r.obstacle_odom_m), np.float32)])
        return dataclasses.replace(scan, points_odom_m=pts, point_dt_s=dt)

    def health(self, health: BackendHealth, now_s: float) -> BackendHealth:
        for r in self._active(now_s, "disconnect"):
            self._detect(r, r.start_s)
            return BackendHealth(connected=False, last_error="injected disconnect", finished=health.finished)
        return health

    def policy(self, twist: np.ndarray, now_s: float) -> np.ndarray:
        for r in self._active(now_s, "policy_nan"):
            self._detect(r, r.start_s)
            return np.full(3, np.nan)
        return twist

    def before_tick(self, loop: str, now_s: float) -> None:
        """Raise ``InjectedCrash`` in ``loop`` while a ``crash:loop`` injection is active."""
        for r in self._active(now_s, f"crash:{loop}"):
            self._detect(r, r.start_s)
            raise InjectedCrash(f"injected crash in the {loop} loop")
