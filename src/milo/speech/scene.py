"""What is around the pair, as candidates for a message: obstacles from the LiDAR objects, pedestrians from the
fused BEV's tracked people (tracked again here, so a person keeps one identity and is not announced twice),
each placed in the travel frame (x along the direction of travel, y to the left).

Only what the pipeline reports reaches here; the filters drop what would be spoken wrongly: a single LiDAR
cell fitted as a zero-length box (a wall's end, a trail), a "person" until seen in a few consecutive steps,
the handler (who is on the handle, not coming towards us).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from milo.geometry import body_to_world, world_to_body
from milo.perception.handle import HandlerEstimate
from milo.perception.objects import ObjectEstimate, PedestrianEstimate

PedestrianMotion = Literal["coming", "passing", "ahead", "close"]


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """Ranges and thresholds of the objects worth a message."""

    obstacle_range_m: float = 4.0
    """Obstacles farther than this (robot centre -> object centre) are not announced yet."""
    obstacle_max_bearing_rad: float = math.radians(65)
    """Obstacles this far off the direction of travel or more (beside, behind) are not announced."""
    obstacle_max_lateral_m: float = 1.6
    """...nor those this far to the side of the line the pair walks."""
    obstacle_min_length_m: float = 0.04
    """A box fitted to less than this of surface is a single LiDAR cell (a wall's end), not an obstacle."""
    same_object_m: float = 0.8
    """An obstacle this close to one seen (or announced) before is the same one."""
    confirm_steps: int = 2
    """Steps (policy steps, 4 Hz) an obstacle must be seen in before it is announced; people: ``track_confirm``."""
    pedestrian_range_m: float = 5.0
    """People farther than this are not announced (the coarse LiDAR's people beyond are mostly walls)."""
    track_gate_m: float = 0.8
    """A person within this of where a track was predicted continues it."""
    track_confirm: int = 3
    """Consecutive steps a person must be seen before a message about them."""
    track_lost_s: float = 1.0
    """A track not seen for this long is dropped."""
    track_history_s: float = 1.5
    """Positions kept per track; its velocity is its displacement over them."""
    handler_clearance_m: float = 0.35
    """A "person" within the handler's radius plus this of the handler is the handler."""
    crowd_spacing_m: float = 0.33
    """Two "people" closer than this are one object cut in pieces (people are 0.5 m wide), not people."""
    coming_min_track_s: float = 1.0
    """A person is said to come towards us only after being tracked this long (a wall piece hops about)."""
    wall_clearance_m: float = 0.2
    """A "person" this close to the line of LiDAR wall cells within ``wall_reach_m`` is a piece of that wall
    (a coarse LiDAR cuts distant walls into person-sized pieces; a real person's centre is a radius away from
    a wall's surface, and off its line but for the moment of stepping through a gap)."""
    wall_reach_m: float = 5.0
    coming_speed_mps: float = 0.6
    """A person coming towards us walks at least this fast towards the robot."""
    passing_margin_mps: float = 0.3
    """A person overtaking walks this much faster than the pair, along the direction of travel."""
    ahead_range_m: float = 3.0
    """A person standing or slower than us in the path is announced within this..."""
    ahead_lateral_m: float = 0.8
    """...and this far to either side of the line the pair walks."""
    close_range_m: float = 1.6
    """Safety: a person this close, ahead in the path and closing..."""
    close_lateral_m: float = 0.6
    close_speed_mps: float = 0.5
    """...at least this fast gets a warning that interrupts a scene message."""


@dataclass(frozen=True, kw_only=True)
class Seen:
    """One obstacle or person placed relative to the pair now."""

    xy_m: tuple[float, float]
    """Centre (odom)."""
    distance_m: float
    """Robot centre -> centre."""
    bearing_rad: float
    """Relative to the direction of travel, positive to the left."""
    x_m: float
    """Along the direction of travel."""
    y_m: float
    """To the left of it."""
    name: str
    """What it is, as said ("obstacle", "bin", "person")."""
    track: int | None = None
    """The person's track (None for obstacles)."""
    motion: PedestrianMotion | None = None
    """What the person does relative to us (None: nothing worth saying)."""


def place(xy_m: np.ndarray, robot_xy_m: np.ndarray, heading_rad: float) -> tuple[float, float, float, float]:
    """(distance, bearing, x, y) of ``xy_m`` from the robot in the travel frame."""
    x, y = (float(v) for v in world_to_body(np.array([*robot_xy_m[:2], heading_rad]), np.asarray(xy_m)))
    return math.hypot(x, y), math.atan2(y, x), x, y


def object_name(label: str) -> str:
    """A detector's class as said: LiDAR-only objects are "obstacle"s, ``potted_plant`` a "potted plant"."""
    return "obstacle" if label in ("object", "") else label.replace("_", " ")


@dataclass
class ObstacleFilter:
    """Obstacles worth announcing: real (seen in ``confirm_steps`` steps), ahead, near the path."""

    config: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        self._streak: list[tuple[np.ndarray, int]] = []

    def update(self, objects: list[ObjectEstimate], robot_xy_m: np.ndarray, heading_rad: float) -> list[Seen]:
        c = self.config
        out: list[Seen] = []
        streak: list[tuple[np.ndarray, int]] = []
        for o in objects:
            if o.label == "person" or (o.shape == "box" and 2 * o.half_size_m[0] < c.obstacle_min_length_m):
                continue
            xy = np.asarray(o.center_xy_m, dtype=np.float64)
            seen = 1 + max((n for p, n in self._streak if np.hypot(*(p - xy)) <= c.same_object_m), default=0)
            streak.append((xy, seen))
            d, b, x, y = place(xy, robot_xy_m, heading_rad)
            if (seen >= c.confirm_steps and d <= c.obstacle_range_m and abs(b) <= c.obstacle_max_bearing_rad
                    and abs(y) <= c.obstacle_max_lateral_m):
                out.append(Seen(xy_m=(float(xy[0]), float(xy[1])), distance_m=d, bearing_rad=b, x_m=x, y_m=y,
                                name=object_name(o.label)))
        self._streak = streak
        return sorted(out, key=lambda s: s.distance_m)


@dataclass
class _Track:
    id: int
    history: deque[tuple[float, np.ndarray]]
    hits: int
    last_s: float
    velocity_mps: np.ndarray


@dataclass
class PedestrianTracker:
    """People from the fused BEV kept as tracks, with what each does relative to the pair."""

    config: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        self._tracks: list[_Track] = []
        self._next_id = 0

    def _associate(self, t_s: float, people: list[np.ndarray], velocities: list[np.ndarray]) -> list[_Track]:
        c = self.config
        self._tracks = [tr for tr in self._tracks if t_s - tr.last_s <= c.track_lost_s]
        free = list(self._tracks)
        seen: list[_Track] = []
        for xy, v in sorted(zip(people, velocities, strict=True), key=lambda pv: float(pv[0][0])):
            best = None
            if free:
                pred = [tr.history[-1][1] + tr.velocity_mps * (t_s - tr.last_s) for tr in free]
                d = [float(np.hypot(*(p - xy))) for p in pred]
                k = int(np.argmin(d))
                if d[k] <= c.track_gate_m:
                    best = free.pop(k)
            if best is None:
                best = _Track(id=self._next_id, history=deque(), hits=0, last_s=t_s, velocity_mps=v)
                self._next_id += 1
                self._tracks.append(best)
            best.hits = best.hits + 1 if t_s - best.last_s <= c.track_lost_s else 1
            best.last_s = t_s
            best.history.append((t_s, xy))
            while best.history and t_s - best.history[0][0] > c.track_history_s:
                best.history.popleft()
            t0, p0 = best.history[0]
            best.velocity_mps = (xy - p0) / (t_s - t0) if t_s - t0 >= 0.5 else v
            seen.append(best)
        return seen

    def _on_wall(self, xy: np.ndarray, walls: np.ndarray) -> bool:
        """Whether ``xy`` lies on the line of wall cells around it (see ``SceneConfig.wall_clearance_m``)."""
        c = self.config
        d = walls[:, :2] - xy
        near = np.hypot(d[:, 0], d[:, 1]) <= c.wall_reach_m
        if not near.any():
            return False
        d, yaw = d[near], walls[near, 2]
        across = np.abs(-d[:, 0] * np.sin(yaw) + d[:, 1] * np.cos(yaw))
        on = across <= c.wall_clearance_m
        return bool(on.any())

    def update(self, t_s: float, pedestrians: tuple[PedestrianEstimate, ...], handler: HandlerEstimate | None,
               pose: np.ndarray, heading_rad: float, velocity_mps: np.ndarray,
               walls_xy_m: np.ndarray | None = None) -> list[Seen]:
        """Confirmed people near the pair; ``velocity_mps`` the robot's own ground velocity (odom),
        ``walls_xy_m`` the LiDAR's wall cells (``LidarObjects.wall_bands``: x, y, tangent yaw, ...) or None."""
        c = self.config
        pose = np.asarray(pose, dtype=np.float64)
        handler_xy = None if handler is None else body_to_world(pose, np.asarray(handler.xy_body_m))
        walls = np.zeros((0, 5)) if walls_xy_m is None else np.asarray(walls_xy_m, dtype=np.float64)
        raw = np.array([p.xy_m for p in pedestrians], dtype=np.float64).reshape(-1, 2)
        gaps = np.hypot(*(raw[:, None, :] - raw[None, :, :]).transpose(2, 0, 1)) + np.eye(len(raw)) * 1e9
        people, velocities = [], []
        for p, gap in zip(pedestrians, gaps.min(axis=1, initial=np.inf), strict=True):
            xy = np.asarray(p.xy_m, dtype=np.float64)
            if gap < c.crowd_spacing_m:
                continue
            if handler_xy is not None and np.hypot(*(xy - handler_xy)) <= handler.radius_m + c.handler_clearance_m:
                continue
            if self._on_wall(xy, walls):
                continue
            people.append(xy)
            velocities.append(np.asarray(p.velocity_mps, dtype=np.float64))
        out = []
        heading = np.array([math.cos(heading_rad), math.sin(heading_rad)])
        for tr in self._associate(t_s, people, velocities):
            xy = tr.history[-1][1]
            d, b, x, y = place(xy, pose[:2], heading_rad)
            if tr.hits < c.track_confirm or d > c.pedestrian_range_m:
                continue
            toward = float(tr.velocity_mps @ (pose[:2] - xy)) / max(d, 1e-6)
            closing = toward + float(velocity_mps @ (xy - pose[:2])) / max(d, 1e-6)
            faster = float(tr.velocity_mps @ heading) - float(velocity_mps @ heading)
            motion: PedestrianMotion | None = None
            if d <= c.close_range_m and x > 0 and abs(y) <= c.close_lateral_m and closing >= c.close_speed_mps:
                motion = "close"
            elif x > 0 and toward >= c.coming_speed_mps and t_s - tr.history[0][0] >= c.coming_min_track_s - 1e-9:
                motion = "coming"
            elif x < 1.0 and abs(b) > math.radians(50) and faster >= c.passing_margin_mps:
                motion = "passing"
            elif 0 < x <= c.ahead_range_m and abs(y) <= c.ahead_lateral_m:
                motion = "ahead"
            out.append(Seen(xy_m=(float(xy[0]), float(xy[1])), distance_m=d, bearing_rad=b, x_m=x, y_m=y,
                            name="person", track=tr.id, motion=motion))
        return sorted(out, key=lambda s: s.distance_m)
