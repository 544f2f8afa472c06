"""Procedural worlds (paper, "Simulator Implementation"): roads, walls, obstacles, pedestrians, spawn.

Every random choice draws from the generator it is handed, so one seed gives one world.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from milo.world.model import Goal, HandlerSpec, Obstacle, Path, PedestrianTrack, World, polyline_normals
from milo.world.pedestrians import route_track


@dataclass(frozen=True, kw_only=True)
class WorldGenConfig:
    """Distributions of the generated worlds."""

    size_m: float = 32.0
    """Side of the square world; the robot spawns near an edge and walks inward."""
    width_range_m: tuple[float, float] = (1.1, 3.0)
    """Road widths: 1.1 m, the narrowest public corridor the National Building Code of Canada
    allows, up to 3.0 m, a wide downtown sidewalk (Montreal's usual sidewalks are 1.5-2.5 m)."""
    layout_probs: tuple[float, float, float, float] = (0.2, 0.35, 0.25, 0.2)
    """Probabilities of straight, Bezier, tee and cross layouts."""
    wall_probs: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)
    """Probabilities of walls on none / left / right / both sides of each road."""
    obstacle_count_range: tuple[int, int] = (0, 6)
    obstacle_size_range_m: tuple[float, float] = (0.25, 0.9)
    cylinder_prob: float = 0.25
    """Share of obstacles that are cylinders (bins, posts) rather than the paper's boxes."""
    obstacle_clear_start_m: float = 3.0
    """No obstacle closer than this to the spawn point."""
    pedestrian_count_range: tuple[int, int] = (0, 3)
    pedestrian_speed_range_mps: tuple[float, float] = (0.6, 1.6)
    pedestrian_radius_m: float = 0.25
    give_way_prob: float = 1.0
    """Probability that a generated pedestrian steps aside for robot and handler
    (``PedestrianTrack.gives_way``); 1.0 everyone, 0.0 everyone walks blind. Drawn per pedestrian
    only strictly between 0 and 1, so both ends generate the same worlds."""
    overtaking_prob: float = 0.35
    """Share of pedestrians on the robot's road that come from behind (faster than the robot)."""
    spawn_edge_range_m: tuple[float, float] = (1.5, 4.0)
    """Distance along the road from the world's edge to the spawn point."""
    spawn_lateral_frac: float = 0.15
    """Spawn lateral offset, as a fraction of the road's half width."""
    spawn_yaw_jitter_rad: float = 0.3
    goal_distance_m: float = 20.0
    """Goal placed this far along the robot's road (used by evaluation of generated episodes)."""
    min_passage_m: float | None = 0.8
    """Every cross-section of every road keeps a free stretch at least this wide between obstacles
    and the road's edges: the following handler's 0.5 m in tandem behind the robot with 0.15 m
    either side (``milo.sim.handler``). An obstacle that would leave less is drawn again, so
    generated worlds can be passed; ``passage_report`` says why one cannot (a road narrower than
    this). None: no check, the paper's worlds, drawn exactly as before this field (the rigid
    handler's benchmark)."""

    def __post_init__(self) -> None:
        _check_value("size_m", self.size_m, 8.0, 200.0)
        _check_range("width_range_m", self.width_range_m, 0.5, 20.0)
        _check_range("obstacle_size_range_m", self.obstacle_size_range_m, 0.02, 10.0)
        _check_range("pedestrian_speed_range_mps", self.pedestrian_speed_range_mps, 0.1, 3.0)
        _check_range("spawn_edge_range_m", self.spawn_edge_range_m, 0.0, 0.5 * self.size_m)
        _check_value("pedestrian_radius_m", self.pedestrian_radius_m, 0.1, 0.6)
        for name in ("obstacle_count_range", "pedestrian_count_range"):
            lo, hi = _pair(name, getattr(self, name))
            if lo != int(lo) or hi != int(hi) or not 0 <= lo <= hi <= 100:
                raise ValueError(f"WorldGenConfig.{name}: expected whole numbers 0 <= low <= high <= 100, "
                                 f"got {getattr(self, name)!r}")
        for name in ("layout_probs", "wall_probs"):
            probs = np.asarray(getattr(self, name), dtype=np.float64)
            if probs.shape != (4,) or not np.isfinite(probs).all() or (probs < 0).any() or abs(probs.sum() - 1) > 1e-6:
                raise ValueError(f"WorldGenConfig.{name}: expected 4 probabilities >= 0 summing to 1, "
                                 f"got {getattr(self, name)!r}")
        for name in ("give_way_prob", "cylinder_prob", "overtaking_prob", "spawn_lateral_frac"):
            _check_value(name, getattr(self, name), 0.0, 1.0)
        _check_value("spawn_yaw_jitter_rad", self.spawn_yaw_jitter_rad, 0.0, math.pi)
        _check_value("obstacle_clear_start_m", self.obstacle_clear_start_m, 0.0, self.size_m)
        _check_value("goal_distance_m", self.goal_distance_m, 0.1, 2.0 * self.size_m)
        if self.min_passage_m is not None:
            _check_value("min_passage_m", self.min_passage_m, 0.0, 20.0)


def _number(name: str, value: object) -> float:
    """``value`` as a finite float, or ``ValueError`` naming the ``WorldGenConfig`` field."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number):
        raise ValueError(f"WorldGenConfig.{name}: expected a finite number, got {value!r}")
    return number


def _check_value(name: str, value: object, lo: float, hi: float) -> None:
    if not lo <= _number(name, value) <= hi:
        raise ValueError(f"WorldGenConfig.{name}: expected a value within [{lo:g}, {hi:g}], got {value!r}")


def _pair(name: str, value: object) -> tuple[float, float]:
    """``value`` as a (low, high) pair of finite numbers, or ``ValueError`` naming the field."""
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise ValueError(f"WorldGenConfig.{name}: expected a (low, high) pair of numbers, got {value!r}")
    return _number(name, value[0]), _number(name, value[1])


def _check_range(name: str, value: object, lo: float, hi: float) -> None:
    a, b = _pair(name, value)
    if not lo <= a <= b <= hi:
        raise ValueError(f"WorldGenConfig.{name}: expected low <= high within [{lo:g}, {hi:g}], got {value!r}")


def _straight(rng: np.random.Generator, c: np.ndarray, theta: float, size: float) -> np.ndarray:
    d = np.array([math.cos(theta), math.sin(theta)])
    half = 0.5 * size + 2.0
    return np.stack([c - half * d, c + half * d])


def _curve(rng: np.random.Generator, c: np.ndarray, theta: float, size: float) -> np.ndarray:
    d = np.array([math.cos(theta), math.sin(theta)])
    n = np.array([-d[1], d[0]])
    half = 0.5 * size + 2.0
    p0 = c - half * d + rng.normal(0.0, 2.0) * n
    p3 = c + half * d + rng.normal(0.0, 2.0) * n
    p1 = p0 + (p3 - p0) / 3.0 + rng.normal(0.0, 5.0) * n
    p2 = p0 + 2.0 * (p3 - p0) / 3.0 + rng.normal(0.0, 5.0) * n
    return np.stack([p0, p1, p2, p3])


def _road(rng: np.random.Generator, cfg: WorldGenConfig, kind: str, points: np.ndarray) -> Path:
    walls = ("none", "left", "right", "both")[rng.choice(4, p=cfg.wall_probs)]
    return Path(kind=kind, points=points, width_m=float(rng.uniform(*cfg.width_range_m)), walls=walls)  # type: ignore[arg-type]


def _main_road(rng: np.random.Generator, cfg: WorldGenConfig, c: np.ndarray, theta: float) -> Path:
    if rng.random() < 0.5:
        return _road(rng, cfg, "polyline", _straight(rng, c, theta, cfg.size_m))
    return _road(rng, cfg, "bezier", _curve(rng, c, theta, cfg.size_m))


def generate_paths(rng: np.random.Generator, cfg: WorldGenConfig) -> tuple[Path, ...]:
    """Roads of one world; the first is the one the robot starts on."""
    size = cfg.size_m
    c = np.full(2, 0.5 * size) + rng.uniform(-3.0, 3.0, 2)
    theta = rng.uniform(-math.pi, math.pi)
    layout = rng.choice(4, p=cfg.layout_probs)
    if layout == 0:
        return (_road(rng, cfg, "polyline", _straight(rng, c, theta, size)),)
    if layout == 1:
        return (_road(rng, cfg, "bezier", _curve(rng, c, theta, size)),)
    main = _main_road(rng, cfg, c, theta)
    line = main.centerline()
    if layout == 2:
        # tee: a branch leaves the main road near its middle, roughly perpendicular, to one side
        k = int(rng.uniform(0.35, 0.65) * (len(line) - 1))
        normal = polyline_normals(line)[k] * rng.choice([-1.0, 1.0])
        phi = math.atan2(normal[1], normal[0]) + rng.uniform(-0.4, 0.4)
        d = np.array([math.cos(phi), math.sin(phi)])
        branch = np.stack([line[k], line[k] + d * size / 3.0, line[k] + d * size])
        return (main, _road(rng, cfg, "polyline", branch))
    # cross: a second road through the middle of the first at 60-120 degrees
    mid = line[len(line) // 2]
    phi = theta + rng.choice([-1.0, 1.0]) * rng.uniform(math.pi / 3.0, 2.0 * math.pi / 3.0)
    return (main, _main_road(rng, cfg, mid, phi))


def _arc_lengths(line: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])


def _inside(p: np.ndarray, size: float, margin: float) -> bool:
    return bool((p >= margin).all() and (p <= size - margin).all())


def _spawn(
    rng: np.random.Generator, cfg: WorldGenConfig, road: Path
) -> tuple[np.ndarray, int, float, tuple[float, float, float]]:
    """(centre line oriented in walking direction, spawn index, spawn arc length, start pose)."""
    line = road.centerline()
    if rng.random() < 0.5:
        line = line[::-1]
    s = _arc_lengths(line)
    inside = np.flatnonzero(((line >= 0.0) & (line <= cfg.size_m)).all(axis=1))
    first = int(inside[0]) if len(inside) else 0
    s_spawn = min(s[first] + rng.uniform(*cfg.spawn_edge_range_m), s[-1] * 0.5)
    k = int(np.searchsorted(s, s_spawn))
    tangent = line[min(k + 1, len(line) - 1)] - line[max(k - 1, 0)]
    yaw = math.atan2(tangent[1], tangent[0]) + rng.uniform(-cfg.spawn_yaw_jitter_rad, cfg.spawn_yaw_jitter_rad)
    normal = polyline_normals(line)[k]
    lateral = rng.uniform(-1.0, 1.0) * cfg.spawn_lateral_frac * 0.5 * road.width_m
    xy = line[k] + lateral * normal
    return line, k, float(s[k]), (float(xy[0]), float(xy[1]), float(yaw))


PASSAGE_STEP_M = 0.05
"""Spacing of the points a road's cross-section is checked at (``min_passage_m``)."""


def _inside_obstacles(points: np.ndarray, obstacles: list[Obstacle]) -> np.ndarray:
    """(...,) bool: which points (..., 2) lie inside any of ``obstacles``."""
    inside = np.zeros(points.shape[:-1], dtype=bool)
    for o in obstacles:
        d = points - np.asarray(o.center)
        if o.shape == "cylinder":
            inside |= np.hypot(d[..., 0], d[..., 1]) <= o.radius_m
        else:
            c, s = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
            inside |= (np.abs(c * d[..., 0] + s * d[..., 1]) <= 0.5 * o.size_m[0]) & \
                (np.abs(-s * d[..., 0] + c * d[..., 1]) <= 0.5 * o.size_m[1])
    return inside


def narrowest_passage_m(paths: tuple[Path, ...], obstacles: list[Obstacle] | tuple[Obstacle, ...],
                        near: np.ndarray | None = None, within_m: float = math.inf) -> float:
    """The widest free stretch of the narrowest cross-section, over every road's centre-line samples
    (those within ``within_m`` of ``near`` only, when given): what the pair must fit through."""
    narrowest = math.inf
    for road in paths:
        line = road.centerline()
        keep = np.ones(len(line), dtype=bool) if near is None else np.hypot(*(line - near).T) <= within_m
        if not keep.any():
            continue
        u = np.arange(-0.5 * road.width_m, 0.5 * road.width_m + 1e-9, PASSAGE_STEP_M)
        points = line[keep, None, :] + u[None, :, None] * polyline_normals(line)[keep, None, :]
        free = ~_inside_obstacles(points, list(obstacles))
        # longest run of free points per cross-section
        best = np.zeros(len(points))
        run = np.zeros(len(points))
        for j in range(len(u)):
            run = np.where(free[:, j], run + 1, 0)
            best = np.maximum(best, run)
        narrowest = min(narrowest, float(np.maximum(best - 1, 0).min()) * PASSAGE_STEP_M)
    return narrowest


def passage_report(world: World, cfg: WorldGenConfig | None = None) -> str | None:
    """Why the pair cannot pass ``world`` (a generated one), or None when every road leaves the
    config's ``min_passage_m``."""
    need = (cfg or WorldGenConfig()).min_passage_m
    if need is None:
        return None
    narrow = [f"road {k} is {p.width_m:.2f} m wide" for k, p in enumerate(world.paths) if p.width_m < need]
    if narrow:
        return f"{', '.join(narrow)}: narrower than the pair's {need:g} m passage (min_passage_m)"
    gap = narrowest_passage_m(world.paths, world.obstacles)
    if gap < need:
        return f"obstacles leave a {gap:.2f} m passage, narrower than the pair's {need:g} m (min_passage_m)"
    return None


def _obstacles(
    rng: np.random.Generator, cfg: WorldGenConfig, paths: tuple[Path, ...], start_xy: np.ndarray
) -> tuple[Obstacle, ...]:
    out: list[Obstacle] = []
    n = int(rng.integers(cfg.obstacle_count_range[0], cfg.obstacle_count_range[1] + 1))
    lines = [p.centerline() for p in paths]
    need = cfg.min_passage_m
    # a road narrower than the passage cannot keep one anyway (``passage_report`` says so)
    check = need is not None and min(p.width_m for p in paths) >= need
    for _ in range(20 * n):
        if len(out) == n:
            break
        r = int(rng.integers(len(paths)))
        line, road = lines[r], paths[r]
        k = int(rng.integers(len(line)))
        lateral = rng.uniform(0.0, 0.5 * road.width_m) * rng.choice([-1.0, 1.0])
        center = line[k] + lateral * polyline_normals(line)[k]
        if np.linalg.norm(center - start_xy) < cfg.obstacle_clear_start_m or not _inside(center, cfg.size_m, 0.5):
            continue
        if rng.random() < cfg.cylinder_prob:
            radius = 0.5 * rng.uniform(*cfg.obstacle_size_range_m)
            new = Obstacle(shape="cylinder", center=(float(center[0]), float(center[1])), radius_m=radius,
                           height_m=float(rng.uniform(0.5, 1.2)))
        else:
            size = rng.uniform(*cfg.obstacle_size_range_m, 2)
            new = Obstacle(shape="box", center=(float(center[0]), float(center[1])),
                           size_m=(float(size[0]), float(size[1])), yaw_rad=float(rng.uniform(0, math.pi)),
                           height_m=float(rng.uniform(0.4, 1.2)))
        # only cross-sections near the new obstacle can have narrowed; 3.5 m covers the largest
        # obstacle's reach (0.64 m) plus the widest road's half width beside it
        if check and narrowest_passage_m(paths, [*out, new], center, 3.5) < need:  # type: ignore[operator]
            continue
        out.append(new)
    return tuple(out)


def _pedestrians(
    rng: np.random.Generator, cfg: WorldGenConfig, paths: tuple[Path, ...], robot_line: np.ndarray, s_robot: float
) -> tuple[PedestrianTrack, ...]:
    out: list[PedestrianTrack] = []
    n = int(rng.integers(cfg.pedestrian_count_range[0], cfg.pedestrian_count_range[1] + 1))
    for _ in range(n):
        on_robot_road = rng.random() < 0.7
        if on_robot_road:
            line, width = robot_line, paths[0].width_m
        else:
            r = int(rng.integers(len(paths)))
            line, width = paths[r].centerline(), paths[r].width_m
        s = _arc_lengths(line)
        lateral = rng.uniform(-1.0, 1.0) * max(0.0, 0.5 * width - cfg.pedestrian_radius_m)
        offset_line = line + lateral * polyline_normals(line)
        speed = float(rng.uniform(*cfg.pedestrian_speed_range_mps))
        if on_robot_road and rng.random() < cfg.overtaking_prob:
            # from behind, faster than the robot: walks the line forward, starting clear of the
            # handler so that no episode opens with an unavoidable collision
            s0 = max(0.0, s_robot - rng.uniform(2.5, 8.0))
            speed = max(speed, 1.3)
            route = offset_line[np.searchsorted(s, s0):]
        else:
            s0 = s_robot + rng.uniform(5.0, 25.0) if on_robot_road else rng.uniform(0.0, s[-1])
            route = offset_line[: max(2, int(np.searchsorted(s, min(s0, s[-1]))) + 1)][::-1]
        if len(route) >= 2:
            track = route_track(route, speed, 0.0, cfg.pedestrian_radius_m)
            p = cfg.give_way_prob
            gives_way = bool(rng.random() < p) if 0.0 < p < 1.0 else p >= 1.0
            out.append(dataclasses.replace(track, gives_way=gives_way))
    return tuple(out)


def generate_world(rng: np.random.Generator, cfg: WorldGenConfig | None = None) -> World:
    """One random world with start pose, goal, obstacles and pedestrians."""
    cfg = cfg or WorldGenConfig()
    paths = generate_paths(rng, cfg)
    line, _, s_robot, start = _spawn(rng, cfg, paths[0])
    s = _arc_lengths(line)
    goal_k = min(int(np.searchsorted(s, s_robot + cfg.goal_distance_m)), len(line) - 1)
    obstacles = _obstacles(rng, cfg, paths, np.array(start[:2]))
    pedestrians = _pedestrians(rng, cfg, paths, line, s_robot)
    side = "right" if rng.random() < 0.5 else "left"
    return World(
        name="generated",
        paths=paths,
        obstacles=obstacles,
        pedestrians=pedestrians,
        start=start,
        goal=Goal(center=(float(line[goal_k][0]), float(line[goal_k][1])), radius_m=1.5),
        handler=HandlerSpec(side=side, handle_length_m=1.0),  # type: ignore[arg-type]
        bounds=(0.0, 0.0, cfg.size_m, cfg.size_m),
    )
