"""Closed-loop check of the perception stack on a scenario: synthetic sensors in, fused BEV out,
scored against the simulator's own BEV of the same instant (``milo.sim.render_world``).

The robot drives along the scenario's first path (centre line, at the scenario speed) from the
point nearest its start; LiDAR sweeps come at 5 Hz, camera frames and BEVs at 4 Hz, handle
readings with every BEV.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.geometry import body_to_world
from milo.perception.pipeline import FusedBev, PerceptionPipeline
from milo.rates import RATES
from milo.robot.sim_sensors import SimSensors
from milo.spec import Label
from milo.world.model import World

LAYERS: dict[str, tuple[Label, ...]] = {
    "walls_obstacles": (Label.WALL, Label.OBJECT),
    "wall": (Label.WALL,),
    "object": (Label.OBJECT,),
    "walkable": (Label.WALKABLE,),
    "pedestrian": (Label.PEDESTRIAN,),
}
"""Scored layers: name -> the labels that make it up (in both images)."""


@dataclass(frozen=True, kw_only=True)
class PerceptionEvalConfig:
    """What ``milo perceive`` drives and how it scores the BEV (``milo eval``'s episodes are
    ``milo.eval.runner.EvalConfig``)."""

    duration_s: float = 8.0
    """Simulated time driven."""
    warmup_s: float = 2.0
    """BEVs before this time are reported but left out of the summary (the floor behind the robot
    has not been seen yet)."""
    pedestrian_range_m: float = 4.0
    """Pedestrians within this distance of the robot are scored."""
    pedestrian_match_m: float = 1.0
    """A true pedestrian with no estimate this close counts as missed."""
    start_offset_m: float = 0.0
    """Distance along the path from its point nearest the scenario start."""
    seed: int = 0
    """Sensor noise seed."""


EvalConfig = PerceptionEvalConfig
"""The old name, kept while callers move (two ``EvalConfig`` classes meant two things)."""


def iou(pred: np.ndarray, truth: np.ndarray, labels: tuple[Label, ...]) -> float | None:
    """Intersection over union of the pixels carrying any of ``labels``; ``None`` when neither has any."""
    p, t = np.isin(pred, labels), np.isin(truth, labels)
    union = int((p | t).sum())
    return None if union == 0 else float((p & t).sum()) / union


@dataclass(kw_only=True)
class PathFollower:
    """Poses along a path's centre line at constant speed."""

    line: np.ndarray
    """(M, 2) centre line."""
    speed_mps: float
    """Speed along it."""
    s0_m: float = 0.0
    """Arc length at t = 0."""
    _s: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.line, axis=0), axis=1))])

    def _at(self, s_m: float) -> np.ndarray:
        return np.array([np.interp(s_m, self._s, self.line[:, 0]), np.interp(s_m, self._s, self.line[:, 1])])

    def pose(self, t_s: float) -> np.ndarray:
        """(x, y, yaw) at time ``t_s`` (held at the end of the line)."""
        s = min(self.s0_m + self.speed_mps * t_s, self._s[-1])
        x, y = np.interp(s, self._s, self.line[:, 0]), np.interp(s, self._s, self.line[:, 1])
        ds = 0.15
        a = min(max(s - ds, 0.0), self._s[-1] - 2 * ds)
        p0 = self._at(a)
        p1 = self._at(a + 2 * ds)
        return np.array([x, y, math.atan2(p1[1] - p0[1], p1[0] - p0[0])])

    def twist(self, t_s: float, dt_s: float = 0.05) -> np.ndarray:
        """Body twist (vx, vy, wz) at ``t_s`` by finite differences."""
        a, b = self.pose(t_s - dt_s), self.pose(t_s + dt_s)
        wz = math.remainder(b[2] - a[2], 2 * math.pi) / (2 * dt_s)
        return np.array([self.speed_mps if t_s * self.speed_mps + self.s0_m < self._s[-1] else 0.0, 0.0, wz])


def follower_for(world: World, config: PerceptionEvalConfig) -> PathFollower:
    """The robot's drive for a scenario: its first path from the point nearest the start."""
    line = world.paths[0].centerline()
    k = int(np.argmin(np.linalg.norm(line - np.asarray(world.start[:2]), axis=1)))
    f = PathFollower(line=line, speed_mps=world.speed_mps)
    f.s0_m = float(f._s[k]) + config.start_offset_m
    return f


def score(fused: FusedBev, truth: np.ndarray, pose: np.ndarray, peds_true: list[np.ndarray],
          handler_true_xy: np.ndarray, config: PerceptionEvalConfig) -> dict[str, Any]:
    """Per-layer IoU, pedestrian and handler errors of one BEV against the simulator's."""
    out: dict[str, Any] = {name: iou(fused.labels, truth, labels) for name, labels in LAYERS.items()}
    errors = []
    missed = 0
    for p in peds_true:
        if np.linalg.norm(p - pose[:2]) > config.pedestrian_range_m:
            continue
        d = [math.dist(p, q.xy_m) for q in fused.pedestrians]
        if d and min(d) <= config.pedestrian_match_m:
            errors.append(min(d))
        else:
            missed += 1
    out["pedestrian_errors_m"] = errors
    out["pedestrians_missed"] = missed
    if fused.handler is not None:
        est = body_to_world(pose, np.array(fused.handler.xy_body_m))
        out["handler_error_m"] = float(np.linalg.norm(est - handler_true_xy))
    else:
        out["handler_error_m"] = None
    out["degraded"] = list(fused.degraded)
    return out


def run_scenario(world: World, pipeline: PerceptionPipeline | None = None, config: PerceptionEvalConfig | None = None,
                 on_frame: Any = None) -> dict[str, Any]:
    """Drive ``world`` and score every BEV; ``on_frame(t, pose, sensors, pipeline, fused, truth)`` sees each.

    Returns a JSON-ready dict: per-step scores, a summary after warm-up, per-stage timings.
    """
    from milo.sim import render_world

    cfg = config or PerceptionEvalConfig()
    pipe = pipeline or PerceptionPipeline()
    sensors = SimSensors(world=world, seed=cfg.seed)
    follow = follower_for(world, cfg)
    lidar_dt, cam_dt = 1.0 / RATES.lidar_hz, 1.0 / RATES.camera_hz
    events = sorted({round(k * lidar_dt, 6) for k in range(1, int(cfg.duration_s / lidar_dt) + 1)}
                    | {round(k * cam_dt, 6) for k in range(1, int(cfg.duration_s / cam_dt) + 1)})
    sim_time: dict[str, list[float]] = {"sim_lidar": [], "sim_camera": [], "sim_truth": []}
    steps = []
    for t in events:
        pose, twist = follow.pose(t), follow.twist(t)
        if abs(t / lidar_dt - round(t / lidar_dt)) < 1e-6:
            t0 = time.perf_counter()
            scan = sensors.lidar(pose, t, twist)
            sim_time["sim_lidar"].append(time.perf_counter() - t0)
            pipe.on_lidar(scan, pose, twist)
        if abs(t / cam_dt - round(t / cam_dt)) < 1e-6:
            t0 = time.perf_counter()
            frame = sensors.camera_frame(pose, t)
            sim_time["sim_camera"].append(time.perf_counter() - t0)
            pipe.on_camera(frame, pose)
            pipe.on_handle(sensors.handle(t))
            fused = pipe.bev(pose, t)
            handler_xy = sensors.handler_xy_world(pose)
            t0 = time.perf_counter()
            truth = render_world(world, pose, handler_xy, t, pipe.config.viewport_m)
            sim_time["sim_truth"].append(time.perf_counter() - t0)
            peds = [p for p in (tr.position(t) for tr in world.pedestrians) if p is not None]
            row = {"t_s": t, "pose": [float(v) for v in pose], **score(fused, truth, pose, peds, handler_xy, cfg)}
            steps.append(row)
            if on_frame is not None:
                on_frame(t, pose, sensors, pipe, fused, truth)
    return {"scenario": world.name, "config": {"duration_s": cfg.duration_s, "warmup_s": cfg.warmup_s,
                                               "seed": cfg.seed, "pedestrian_range_m": cfg.pedestrian_range_m},
            "summary": summarise(steps, cfg.warmup_s), "timings_ms": timings_ms({**pipe.timings_s, **sim_time}),
            "steps": steps}


def summarise(steps: list[dict[str, Any]], warmup_s: float) -> dict[str, Any]:
    """Means over the steps after warm-up (layers absent from both images are skipped)."""
    rows = [s for s in steps if s["t_s"] >= warmup_s] or steps
    out: dict[str, Any] = {"steps": len(rows)}
    for name in LAYERS:
        vals = [s[name] for s in rows if s[name] is not None]
        out[f"iou_{name}_mean"] = statistics.fmean(vals) if vals else None
        out[f"iou_{name}_min"] = min(vals) if vals else None
        out[f"iou_{name}_frames"] = len(vals)
    errs = [e for s in rows for e in s["pedestrian_errors_m"]]
    out["pedestrian_error_m_mean"] = statistics.fmean(errs) if errs else None
    out["pedestrian_error_m_max"] = max(errs) if errs else None
    out["pedestrians_scored"] = len(errs)
    out["pedestrians_missed"] = sum(s["pedestrians_missed"] for s in rows)
    herr = [s["handler_error_m"] for s in rows if s["handler_error_m"] is not None]
    out["handler_error_m_max"] = max(herr) if herr else None
    return out


def timings_ms(timings_s: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """Median and spread (p10, p90) of each stage's wall time, in milliseconds."""
    out = {}
    for name, vals in timings_s.items():
        if vals:
            ms = np.asarray(vals) * 1e3
            out[name] = {"median": float(np.median(ms)), "p10": float(np.percentile(ms, 10)),
                         "p90": float(np.percentile(ms, 90)), "n": len(vals)}
    return out
