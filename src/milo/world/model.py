"""The world model: what a scenario file and the procedural generator both produce.

A ``World`` is pure geometry in the ``odom`` frame (metres, radians). The simulator
rasterises it, the synthetic sensors ray-cast it, evaluation measures clearances against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from milo.geometry import bezier  # the curve's home; still importable from here
from milo.spec import DpadButton  # the D-pad's home; still importable from here
from milo.world.tracks import track_positions

PathKind = Literal["bezier", "polyline"]
WallSides = Literal["none", "left", "right", "both"]
HandlerSide = Literal["left", "right"]

PATH_SAMPLE_STEP_M = 0.1
"""Spacing of the sampled centre line of a path."""


def resample_polyline(points: np.ndarray, step_m: float) -> np.ndarray:
    """Points along a polyline at (about) ``step_m`` spacing, keeping both ends."""
    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / step_m)) + 1)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])], axis=1)


def polyline_normals(p: np.ndarray) -> np.ndarray:
    """Unit left normals (CCW of the tangent) at each point of a polyline."""
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


@dataclass(frozen=True, kw_only=True)
class Path:
    """Walkable ground: a centre line with a width; ``walls`` are sides relative to its direction."""

    kind: PathKind
    points: np.ndarray
    """Control points (bezier) or vertices (polyline), (K, 2) metres."""
    width_m: float
    walls: WallSides = "none"

    def centerline(self, step_m: float = PATH_SAMPLE_STEP_M) -> np.ndarray:
        """The centre line sampled every ``step_m`` (M, 2)."""
        if self.kind == "bezier":
            approx = bezier(self.points, 200)
            return resample_polyline(approx, step_m)
        return resample_polyline(self.points, step_m)

    def length_m(self) -> float:
        c = self.centerline()
        return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum())


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """A static obstacle: an oriented box (``size_m`` = length, width) or a cylinder."""

    shape: Literal["box", "cylinder"]
    center: tuple[float, float]
    size_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    radius_m: float = 0.0
    height_m: float = 1.0
    """Height for the synthetic LiDAR and camera."""

    @property
    def bounding_radius_m(self) -> float:
        if self.shape == "cylinder":
            return self.radius_m
        return 0.5 * math.hypot(*self.size_m)


@dataclass(frozen=True, kw_only=True)
class PedestrianTrack:
    """A pedestrian as a piecewise-linear trajectory; present only within [times_s[0], times_s[-1]]."""

    times_s: np.ndarray
    """(K,) increasing sample times."""
    xy: np.ndarray
    """(K, 2) positions."""
    radius_m: float = 0.25
    height_m: float = 1.7
    gives_way: bool = False
    """Steps aside for the robot and its handler (``milo.sim.env.PedestrianAvoidance``) instead of
    walking the track blind; generated pedestrians do, scenario files choose per pedestrian."""

    def position(self, t_s: float, lateral_m: float = 0.0) -> np.ndarray | None:
        """Position at ``t_s`` (shifted ``lateral_m`` to the left of the walking direction), or
        ``None`` when the pedestrian is not present; the simulator's own ``track_positions``."""
        out = np.zeros((1, 1, 3))
        track_positions(np.array([float(t_s)]), self.times_s[None, None].astype(np.float64),
                        self.xy[None, None].astype(np.float64), np.array([[len(self.times_s)]]),
                        np.ones((1, 1)), np.array([[float(lateral_m)]]), out, np.zeros((1, 1, 2)))
        return None if out[0, 0, 2] == 0.0 else out[0, 0, :2].copy()


@dataclass(frozen=True, kw_only=True)
class Goal:
    center: tuple[float, float]
    radius_m: float = 1.0


@dataclass(frozen=True, kw_only=True)
class HandlerSpec:
    """Where the handler walks: side of the robot and handle set-up.

    ``None`` angles are sampled per episode by whoever runs the world (sim, eval).
    """

    side: HandlerSide = "right"
    handle_length_m: float = 1.0
    azimuth_offset_rad: float | None = None
    """Angle of the handle away from straight back, toward ``side``."""
    elevation_rad: float | None = None


@dataclass(frozen=True, kw_only=True)
class DpadEvent:
    t_s: float
    button: DpadButton


@dataclass(frozen=True, kw_only=True)
class World:
    """One situation: ground, obstacles, pedestrians, start, goal and the handler."""

    name: str
    paths: tuple[Path, ...]
    obstacles: tuple[Obstacle, ...] = ()
    pedestrians: tuple[PedestrianTrack, ...] = ()
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: Goal | None = None
    handler: HandlerSpec = field(default_factory=HandlerSpec)
    speed_mps: float = 0.9
    time_limit_s: float = 60.0
    dpad: tuple[DpadEvent, ...] = ()
    bounds: tuple[float, float, float, float] | None = None
    """(xmin, ymin, xmax, ymax) of the map; ``None`` = fit the paths with a margin."""

    def extent(self, margin_m: float = 4.0) -> tuple[float, float, float, float]:
        """Map bounds: ``bounds`` if set, else the paths' bounding box grown by ``margin_m``."""
        if self.bounds is not None:
            return self.bounds
        pts = np.concatenate([p.centerline() for p in self.paths])
        pad = margin_m + max(p.width_m for p in self.paths)
        lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
