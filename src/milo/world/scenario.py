"""Scenario files (YAML, docs/design.md) -> ``World``, with errors that name file, key and expectation.

Every value is checked against a physical range (``ScenarioLimits``, listed in docs/design.md), so a
typo such as ``speed_mps: 100`` or a 5 cm handle is refused with the file, the key and the range
instead of running a situation that cannot exist.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import cv2
import numpy as np
import yaml

from milo.errors import yaml_problem
from milo.geometry import GO2, handle_to_handler_body
from milo.spec import Label
from milo.world.model import DpadEvent, Goal, HandlerSpec, Obstacle, Path, PedestrianTrack, World
from milo.world.pedestrians import DATA_DIR, load_track, route_track, trajectory_ids
from milo.world.raster import MapRaster, rasterize

SCENARIO_DIR = FsPath(__file__).resolve().parent.parent / "scenarios"
"""Scenario library shipped with the package."""

_TOP_KEYS = {
    "name", "paths", "obstacles", "pedestrians", "start", "goal", "handler", "speed_mps",
    "time_limit_s", "dpad", "bounds", "description",
}

MAP_MARGIN_M = 4.0
"""Margin around the paths of a map without ``bounds`` (``World.extent``'s default)."""


@dataclass(frozen=True, kw_only=True)
class ScenarioLimits:
    """The ranges a scenario file's values must lie in; docs/design.md lists them for users."""

    coordinate_m: float = 10_000.0
    """Largest |x| or |y| of any point, metres."""
    map_area_m2: float = 20_000.0
    """Largest map (``bounds``, or the paths' bounding box plus width and margin): 12.5 M cells of
    4 cm, 12.5 MB per simulated env (evaluation runs 16 at once)."""
    map_side_m: float = 1_000.0
    """Longest side of the map."""
    walking_speed_mps: tuple[float, float] = (0.5, 1.5)
    """The handler's walking speed: the D-pad's range (``milo.runtime.dpad.SpeedSteps``)."""
    time_limit_s: tuple[float, float] = (1.0, 1_800.0)
    path_width_m: tuple[float, float] = (0.5, 20.0)
    """From a gap the 0.31 m robot barely passes to a plaza."""
    path_length_m: tuple[float, float] = (0.5, 5_000.0)
    """Length of a path's vertices (a Bezier curve's control polygon)."""
    polyline_vertices: int = 1_000
    bezier_control_points: int = 12
    """Higher degrees are numerically poor (the Bernstein basis), and nobody draws one."""
    obstacle_size_m: tuple[float, float] = (0.02, 50.0)
    """Box side, or cylinder radius."""
    obstacle_height_m: tuple[float, float] = (0.05, 10.0)
    pedestrian_radius_m: tuple[float, float] = (0.1, 0.6)
    pedestrian_speed_mps: tuple[float, float] = (0.1, 3.0)
    """From a shuffle to a run."""
    route_min_length_m: float = 0.1
    """A route must move (one repeated point would never be seen)."""
    goal_radius_m: tuple[float, float] = (0.1, 10.0)
    handle_length_m: tuple[float, float] = GO2.handle_length_range_m
    """The telescopic handle's range (``milo.geometry.RobotGeometry``)."""
    handle_elevation_rad: tuple[float, float] = (0.0, 0.8)
    """Handle angle above horizontal; the simulator samples 0.35-0.8 rad when the file leaves it open."""
    handle_azimuth_offset_rad: tuple[float, float] = (0.0, 0.5 * math.pi)
    """Handle angle away from straight back, toward the handler's side."""
    handler_clearance_m: float = 0.05
    """Gap a fully given handle set-up must leave between handler and robot (the simulator's
    ``SimConfig.handler_clearance_m`` default)."""
    list_items: int = 1_000
    """Most obstacles, pedestrians or D-pad presses in one file."""
    trajectory_id: int = 1_000_000
    """Largest pedestrian id in a trajectory file."""
    file_bytes: int = 5_000_000


LIMITS = ScenarioLimits()
"""The limits every scenario file is checked against."""


class ScenarioError(ValueError):
    """A scenario file is malformed or contradictory."""


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Reader:
    """Typed access to a YAML mapping that reports ``file: key: expected ..., got ...``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, expected: str, got: Any = None, *, described: bool = False) -> ScenarioError:
        """The error for ``key``; ``got`` is the value found (shown as its repr) or, ``described``,
        a description of it."""
        got_txt = "" if got is None else f", got {got if described else _short(got)}"
        printable = "".join(c if c.isprintable() else repr(c)[1:-1] for c in key)  # a key may hold a newline
        where = f"key '{printable}'" if key else "top level"
        return ScenarioError(f"{self.source}: {where}: expected {expected}{got_txt}")

    def mapping(self, value: Any, key: str, allowed: set[str] | None = None) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, "a mapping" if key else "a mapping of scenario keys (an empty file?)", value)
        if allowed is not None:
            unknown = sorted(set(value) - allowed, key=str)
            if unknown:
                raise self.fail(f"{key}.{unknown[0]}" if key else str(unknown[0]),
                                f"one of the known keys {sorted(allowed)}")
        return value

    def number(self, value: Any, key: str, *, positive: bool = False, nonneg: bool = False,
               within: tuple[float, float] | None = None, what: str = "a number", unit: str = "") -> float:
        """A finite number, optionally > 0, >= 0 or in the closed range ``within`` (``what`` and
        ``unit`` describe it in the message)."""
        number = None
        if not isinstance(value, bool) and isinstance(value, int | float):
            try:
                number = float(value)
            except OverflowError:
                number = None
        if number is None or not math.isfinite(number):
            hint = ""
            if isinstance(value, str):
                try:
                    float(value)
                    hint = " (YAML reads this as text: write the exponent with a sign, 1.0e+6, or no exponent)"
                except ValueError:
                    pass
            raise self.fail(key, f"a finite number{hint}", value)
        if positive and number <= 0:
            raise self.fail(key, "a positive number", value)
        if nonneg and number < 0:
            raise self.fail(key, "a number >= 0", value)
        if within is not None and not within[0] <= number <= within[1]:
            raise self.fail(key, f"{what} in [{within[0]:g}, {within[1]:g}]{' ' + unit if unit else ''}", value)
        return number

    def vector(self, value: Any, key: str, n: int, *, coordinates: int = 0) -> tuple[float, ...]:
        """``n`` finite numbers; the first ``coordinates`` of them within ``LIMITS.coordinate_m``."""
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.fail(key, f"a list of {n} numbers", value)
        lim = LIMITS.coordinate_m
        return tuple(self.number(v, f"{key}[{i}]", within=(-lim, lim) if i < coordinates else None,
                                 what="a coordinate", unit="m")
                     for i, v in enumerate(value))

    def points(self, value: Any, key: str, min_len: int = 2, max_len: int = LIMITS.polyline_vertices) -> np.ndarray:
        if not isinstance(value, list) or not min_len <= len(value) <= max_len:
            raise self.fail(key, f"a list of {min_len} to {max_len} [x, y] points", value)
        return np.array([self.vector(p, f"{key}[{i}]", 2, coordinates=2) for i, p in enumerate(value)])

    def choice(self, value: Any, key: str, options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            raise self.fail(key, f"one of {list(options)}", value)
        return value

    def list_of(self, value: Any, key: str) -> list:
        if value is None:
            return []
        if not isinstance(value, list) or len(value) > LIMITS.list_items:
            raise self.fail(key, f"a list of at most {LIMITS.list_items} items", value)
        return value

    def text(self, value: Any, key: str) -> str:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise self.fail(key, "a string", value)
        return str(value)


def _polyline_length_m(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _resolve_data(rel: str, folder: FsPath, r: _Reader, key: str) -> FsPath:
    for base in (folder, DATA_DIR):
        candidate = (base / rel).resolve()
        if candidate.is_file():
            return candidate
    raise r.fail(key, f"a file relative to {folder} or {DATA_DIR}", rel)


def _path(d: Any, key: str, r: _Reader) -> Path:
    d = r.mapping(d, key, {"kind", "points", "width_m", "walls"})
    kind = r.choice(d.get("kind", "polyline"), f"{key}.kind", ("bezier", "polyline"))
    most = LIMITS.bezier_control_points if kind == "bezier" else LIMITS.polyline_vertices
    points = r.points(d.get("points"), f"{key}.points", max_len=most)
    lo, hi = LIMITS.path_length_m
    length = _polyline_length_m(points)
    if not lo <= length <= hi:
        raise r.fail(f"{key}.points", f"points spanning {lo:g} to {hi:g} m along the path",
                     f"{length:.4g} m", described=True)
    return Path(
        kind=kind,  # type: ignore[arg-type]
        points=points,
        width_m=r.number(d.get("width_m"), f"{key}.width_m", within=LIMITS.path_width_m, what="a path width",
                         unit="m"),
        walls=r.choice(d.get("walls", "none"), f"{key}.walls", ("none", "left", "right", "both")),  # type: ignore[arg-type]
    )


def _obstacle(d: Any, key: str, r: _Reader) -> Obstacle:
    d = r.mapping(d, key, {"shape", "center", "size_m", "yaw_rad", "radius_m", "height_m"})
    shape = r.choice(d.get("shape"), f"{key}.shape", ("box", "cylinder"))
    center = r.vector(d.get("center"), f"{key}.center", 2, coordinates=2)
    height = r.number(d.get("height_m", 1.0), f"{key}.height_m", within=LIMITS.obstacle_height_m,
                      what="an obstacle height", unit="m")
    if shape == "box":
        size = r.vector(d.get("size_m"), f"{key}.size_m", 2)
        for i, v in enumerate(size):
            r.number(v, f"{key}.size_m[{i}]", within=LIMITS.obstacle_size_m, what="a box side", unit="m")
        yaw = r.number(d.get("yaw_rad", 0.0), f"{key}.yaw_rad")
        return Obstacle(shape="box", center=center, size_m=size, yaw_rad=yaw, height_m=height)  # type: ignore[arg-type]
    radius = r.number(d.get("radius_m"), f"{key}.radius_m", within=LIMITS.obstacle_size_m, what="a cylinder radius",
                      unit="m")
    return Obstacle(shape="cylinder", center=center, radius_m=radius, height_m=height)  # type: ignore[arg-type]


def _pedestrian(d: Any, key: str, r: _Reader, folder: FsPath, time_limit_s: float) -> PedestrianTrack:
    d = r.mapping(d, key, {"route", "speed_mps", "start_s", "trajectory", "id", "offset", "rotate_rad",
                           "radius_m", "gives_way"})
    gives_way = d.get("gives_way", False)
    if not isinstance(gives_way, bool):
        raise r.fail(f"{key}.gives_way", "true or false", gives_way)
    track = _track(d, key, r, folder)
    if track.times_s[-1] < 0.0 or track.times_s[0] > time_limit_s:
        raise r.fail(f"{key}.start_s", f"a pedestrian present between 0 and the time limit ({time_limit_s:g} s)",
                     f"one walking from {track.times_s[0]:.1f} to {track.times_s[-1]:.1f} s", described=True)
    return dataclasses.replace(track, gives_way=gives_way)


def _track(d: dict, key: str, r: _Reader, folder: FsPath) -> PedestrianTrack:
    radius = r.number(d.get("radius_m", 0.25), f"{key}.radius_m", within=LIMITS.pedestrian_radius_m,
                      what="a pedestrian radius", unit="m")
    start = r.number(d.get("start_s", 0.0), f"{key}.start_s", within=(-LIMITS.time_limit_s[1], LIMITS.time_limit_s[1]),
                     what="a start time", unit="s")
    if ("route" in d) == ("trajectory" in d):
        raise r.fail(key, "exactly one of 'route' or 'trajectory'", sorted(d, key=str))
    if "route" in d:
        route = r.points(d["route"], f"{key}.route")
        if _polyline_length_m(route) < LIMITS.route_min_length_m:
            raise r.fail(f"{key}.route", f"a route that moves: points at least {LIMITS.route_min_length_m:g} m apart "
                         "in all (a pedestrian standing on one point is never shown)", route.tolist())
        speed = r.number(d.get("speed_mps"), f"{key}.speed_mps", within=LIMITS.pedestrian_speed_mps,
                         what="a pedestrian speed", unit="m/s")
        return route_track(route, speed, start, radius)
    if not isinstance(d["trajectory"], str):
        raise r.fail(f"{key}.trajectory", "a file name", d["trajectory"])
    file = _resolve_data(d["trajectory"], folder, r, f"{key}.trajectory")
    try:
        ids = trajectory_ids(file)
    except ValueError as e:
        raise r.fail(f"{key}.trajectory", "an ETH/UCY table of 'frame id label x_m y_m' rows", str(e),
                     described=True) from e
    ped_id = d.get("id")
    if isinstance(ped_id, bool) or not isinstance(ped_id, int) or not 0 <= ped_id <= LIMITS.trajectory_id:
        raise r.fail(f"{key}.id", f"an integer pedestrian id in [0, {LIMITS.trajectory_id}]", ped_id)
    if ped_id not in ids:
        raise r.fail(f"{key}.id", "an id present in the trajectory file", ped_id)
    offset = r.vector(d.get("offset", [0.0, 0.0]), f"{key}.offset", 2, coordinates=2)
    rotate = r.number(d.get("rotate_rad", 0.0), f"{key}.rotate_rad")
    try:
        return load_track(file, ped_id, offset, rotate, start, radius)  # type: ignore[arg-type]
    except ValueError as e:
        raise r.fail(f"{key}.id", "an id with at least 2 samples in the trajectory file", f"{ped_id} ({e})") from e


def _handler(d: Any, r: _Reader) -> HandlerSpec:
    h = r.mapping(d, "handler", {"side", "handle_length_m", "azimuth_offset_rad", "elevation_rad"})
    offset, elevation = h.get("azimuth_offset_rad"), h.get("elevation_rad")
    spec = HandlerSpec(
        side=r.choice(h.get("side", "right"), "handler.side", ("left", "right")),  # type: ignore[arg-type]
        handle_length_m=r.number(h.get("handle_length_m", 1.0), "handler.handle_length_m",
                                 within=LIMITS.handle_length_m, what="a length of the telescopic handle", unit="m"),
        azimuth_offset_rad=None if offset is None else r.number(
            offset, "handler.azimuth_offset_rad", within=LIMITS.handle_azimuth_offset_rad,
            what="an angle from straight back", unit="rad"),
        elevation_rad=None if elevation is None else r.number(
            elevation, "handler.elevation_rad", within=LIMITS.handle_elevation_rad, what="a handle elevation",
            unit="rad"),
    )
    if spec.azimuth_offset_rad is not None and spec.elevation_rad is not None:
        sign = -1.0 if spec.side == "right" else 1.0
        x, y = handle_to_handler_body(sign * (math.pi - spec.azimuth_offset_rad), spec.elevation_rad,
                                      spec.handle_length_m)
        gap = math.hypot(max(abs(x) - GO2.half_length_m, 0.0), max(abs(y) - GO2.half_width_m, 0.0))
        need = GO2.handler_radius_m + LIMITS.handler_clearance_m
        if gap < need:
            raise r.fail("handler", f"a handle set-up that puts the handler's {GO2.handler_radius_m:g} m circle "
                         f"{LIMITS.handler_clearance_m:g} m clear of the robot",
                         f"one {gap - GO2.handler_radius_m:.2f} m from it", described=True)
    return spec


def _check_map_size(paths: tuple[Path, ...], bounds: tuple[float, ...] | None, r: _Reader) -> None:
    """Refuse a map larger than ``LIMITS`` before anything is sampled or drawn (a Bezier curve
    lies inside its control points' bounding box)."""
    if bounds is None:
        pts = np.concatenate([p.points for p in paths])
        pad = MAP_MARGIN_M + max(p.width_m for p in paths)
        (x0, y0), (x1, y1) = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        key = "paths"
    else:
        x0, y0, x1, y1 = bounds
        key = "bounds"
    w, h = x1 - x0, y1 - y0
    if w * h > LIMITS.map_area_m2 or max(w, h) > LIMITS.map_side_m:
        raise r.fail(key, f"a map of at most {LIMITS.map_area_m2:g} m^2 with sides up to {LIMITS.map_side_m:g} m",
                     f"{w:.0f} x {h:.0f} m", described=True)


def world_from_dict(data: Any, source: str = "<dict>", folder: FsPath | None = None, check: bool = True) -> World:
    """Build and (optionally) check a ``World`` from parsed scenario data; ``ScenarioError`` names
    the key and what was expected for any value out of ``LIMITS``."""
    r = _Reader(source)
    folder = folder or FsPath.cwd()
    d = r.mapping(data, "", _TOP_KEYS)
    for required in ("paths", "start"):
        if required not in d:
            raise r.fail(required, "this key to be present")
    paths = tuple(_path(p, f"paths[{i}]", r) for i, p in enumerate(r.list_of(d["paths"], "paths")))
    if not paths:
        raise r.fail("paths", "at least one path")
    bounds = None if d.get("bounds") is None else r.vector(d["bounds"], "bounds", 4, coordinates=4)
    if bounds is not None and (bounds[2] <= bounds[0] or bounds[3] <= bounds[1]):
        raise r.fail("bounds", "[xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin", list(bounds))
    _check_map_size(paths, bounds, r)
    time_limit = r.number(d.get("time_limit_s", 60.0), "time_limit_s", within=LIMITS.time_limit_s,
                          what="an episode length", unit="s")
    goal = None
    if d.get("goal") is not None:
        g = r.mapping(d["goal"], "goal", {"center", "radius_m"})
        goal = Goal(center=r.vector(g.get("center"), "goal.center", 2, coordinates=2),  # type: ignore[arg-type]
                    radius_m=r.number(g.get("radius_m", 1.0), "goal.radius_m", within=LIMITS.goal_radius_m,
                                      what="a goal radius", unit="m"))
    dpad = []
    for i, e in enumerate(r.list_of(d.get("dpad"), "dpad")):
        e = r.mapping(e, f"dpad[{i}]", {"t_s", "button"})
        dpad.append(DpadEvent(t_s=r.number(e.get("t_s"), f"dpad[{i}].t_s", within=(0.0, time_limit),
                                           what="a press time within the time limit", unit="s"),
                              button=r.choice(e.get("button"), f"dpad[{i}].button",  # type: ignore[arg-type]
                                              ("center", "up", "down", "left", "right"))))
    world = World(
        name=r.text(d.get("name", FsPath(source).stem), "name"),
        paths=paths,
        obstacles=tuple(_obstacle(o, f"obstacles[{i}]", r) for i, o in enumerate(r.list_of(d.get("obstacles"),
                                                                                             "obstacles"))),
        pedestrians=tuple(_pedestrian(p, f"pedestrians[{i}]", r, folder, time_limit)
                          for i, p in enumerate(r.list_of(d.get("pedestrians"), "pedestrians"))),
        start=r.vector(d["start"], "start", 3, coordinates=2),  # type: ignore[arg-type]
        goal=goal,
        handler=_handler(d.get("handler", {}), r),
        speed_mps=r.number(d.get("speed_mps", 0.9), "speed_mps", within=LIMITS.walking_speed_mps,
                           what="a walking speed", unit="m/s"),
        time_limit_s=time_limit,
        dpad=tuple(sorted(dpad, key=lambda e: e.t_s)),
        bounds=bounds,  # type: ignore[arg-type]
    )
    if "description" in d:
        r.text(d["description"], "description")
    if check:
        check_world(world, source)
    return world


def check_world(world: World, source: str = "<world>", raster: MapRaster | None = None) -> MapRaster:
    """Raise ``ScenarioError`` if the start is off the walkable ground or the goal cannot be reached."""
    raster = raster or rasterize(world)
    start = np.array(world.start[:2])
    if raster.label_at(start) != Label.WALKABLE:
        raise ScenarioError(f"{source}: key 'start': expected a point on a path, got {list(world.start[:2])} "
                            "which is off the walkable ground")
    if world.goal is not None:
        walkable = (raster.labels == Label.WALKABLE).astype(np.uint8)
        row, col = raster.index(start)
        mask = np.zeros((walkable.shape[0] + 2, walkable.shape[1] + 2), np.uint8)
        cv2.floodFill(walkable, mask, (int(col), int(row)), 2, flags=8)
        grow = max(1, int(world.goal.radius_m / raster.res_m))
        g_row, g_col = raster.index(np.array(world.goal.center))
        window = walkable[max(0, g_row - grow): g_row + grow + 1, max(0, g_col - grow): g_col + grow + 1]
        if not (window == 2).any():
            raise ScenarioError(f"{source}: key 'goal': expected a goal reachable on the paths from the start, "
                                f"got {list(world.goal.center)} which no walkable route reaches")
    return raster


def load_scenario(path: str | FsPath, check: bool = True) -> World:
    """Load one scenario YAML file; a name without a folder is looked up in the shipped library."""
    p = FsPath(path)
    if not p.exists() and not p.is_absolute() and (SCENARIO_DIR / p).exists():
        p = SCENARIO_DIR / p
    if not p.exists() and (SCENARIO_DIR / f"{p}.yaml").exists():
        p = SCENARIO_DIR / f"{p}.yaml"
    if not p.exists():
        shipped = ", ".join(f.stem for f in list_scenarios())
        raise ScenarioError(f"{path}: no such scenario file, nor a shipped scenario of that name "
                            f"(expected a YAML file or one of: {shipped})")
    try:
        if p.stat().st_size > LIMITS.file_bytes:
            raise ScenarioError(f"{p}: expected a scenario file of at most {LIMITS.file_bytes:,} bytes, "
                                f"got {p.stat().st_size:,}")
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario file ({e.strerror})") from e
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{p}: expected a UTF-8 text file, got undecodable bytes at offset {e.start}") from e
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{p}: not valid YAML ({yaml_problem(e)})") from e
    except RecursionError as e:
        raise ScenarioError(f"{p}: expected a scenario mapping, got YAML nested too deeply to read") from e
    return world_from_dict(data, str(p), p.parent, check=check)


def list_scenarios() -> list[FsPath]:
    """The shipped scenario files."""
    return sorted(SCENARIO_DIR.glob("*.yaml"))
