"""Scenario files (YAML, DESIGN.md) -> ``World``, with errors that name file, key and expectation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path as FsPath
from typing import Any

import cv2
import numpy as np
import yaml

from milo.spec import Label
from milo.world.model import DpadEvent, Goal, HandlerSpec, Obstacle, Path, PedestrianTrack, World
from milo.world.pedestrians import DATA_DIR, load_track, route_track
from milo.world.raster import MapRaster, rasterize

SCENARIO_DIR = FsPath(__file__).resolve().parent.parent / "scenarios"
"""Scenario library shipped with the package."""

_TOP_KEYS = {
    "name", "paths", "obstacles", "pedestrians", "start", "goal", "handler", "speed_mps",
    "time_limit_s", "dpad", "bounds", "description",
}


class ScenarioError(ValueError):
    """A scenario file is malformed or contradictory."""


class _Reader:
    """Typed access to a YAML mapping that reports ``file: key: expected ..., got ...``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, expected: str, got: Any = None) -> ScenarioError:
        got_txt = "" if got is None else f", got {got!r}"
        return ScenarioError(f"{self.source}: key '{key}': expected {expected}{got_txt}")

    def mapping(self, value: Any, key: str, allowed: set[str] | None = None) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, "a mapping", value)
        if allowed is not None:
            unknown = sorted(set(value) - allowed)
            if unknown:
                raise self.fail(f"{key}.{unknown[0]}" if key else unknown[0],
                                f"one of the known keys {sorted(allowed)}")
        return value

    def number(self, value: Any, key: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(key, "a finite number", value)
        if positive and value <= 0:
            raise self.fail(key, "a positive number", value)
        if nonneg and value < 0:
            raise self.fail(key, "a number >= 0", value)
        return float(value)

    def vector(self, value: Any, key: str, n: int) -> tuple[float, ...]:
        if not isinstance(value, list | tuple) or len(value) != n:
            raise self.fail(key, f"a list of {n} numbers", value)
        return tuple(self.number(v, f"{key}[{i}]") for i, v in enumerate(value))

    def points(self, value: Any, key: str, min_len: int = 2) -> np.ndarray:
        if not isinstance(value, list) or len(value) < min_len:
            raise self.fail(key, f"a list of at least {min_len} [x, y] points", value)
        return np.array([self.vector(p, f"{key}[{i}]", 2) for i, p in enumerate(value)])

    def choice(self, value: Any, key: str, options: tuple[str, ...]) -> str:
        if value not in options:
            raise self.fail(key, f"one of {list(options)}", value)
        return value

    def list_of(self, value: Any, key: str) -> list:
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.fail(key, "a list", value)
        return value


def _resolve_data(rel: str, folder: FsPath, r: _Reader, key: str) -> FsPath:
    for base in (folder, DATA_DIR):
        candidate = (base / rel).resolve()
        if candidate.is_file():
            return candidate
    raise r.fail(key, f"a file relative to {folder} or {DATA_DIR}", rel)


def _path(d: Any, key: str, r: _Reader) -> Path:
    d = r.mapping(d, key, {"kind", "points", "width_m", "walls"})
    kind = r.choice(d.get("kind", "polyline"), f"{key}.kind", ("bezier", "polyline"))
    return Path(
        kind=kind,  # type: ignore[arg-type]
        points=r.points(d.get("points"), f"{key}.points"),
        width_m=r.number(d.get("width_m"), f"{key}.width_m", positive=True),
        walls=r.choice(d.get("walls", "none"), f"{key}.walls", ("none", "left", "right", "both")),  # type: ignore[arg-type]
    )


def _obstacle(d: Any, key: str, r: _Reader) -> Obstacle:
    d = r.mapping(d, key, {"shape", "center", "size_m", "yaw_rad", "radius_m", "height_m"})
    shape = r.choice(d.get("shape"), f"{key}.shape", ("box", "cylinder"))
    center = r.vector(d.get("center"), f"{key}.center", 2)
    height = r.number(d.get("height_m", 1.0), f"{key}.height_m", positive=True)
    if shape == "box":
        size = r.vector(d.get("size_m"), f"{key}.size_m", 2)
        if min(size) <= 0:
            raise r.fail(f"{key}.size_m", "two positive sizes", list(size))
        yaw = r.number(d.get("yaw_rad", 0.0), f"{key}.yaw_rad")
        return Obstacle(shape="box", center=center, size_m=size, yaw_rad=yaw, height_m=height)  # type: ignore[arg-type]
    radius = r.number(d.get("radius_m"), f"{key}.radius_m", positive=True)
    return Obstacle(shape="cylinder", center=center, radius_m=radius, height_m=height)  # type: ignore[arg-type]


def _pedestrian(d: Any, key: str, r: _Reader, folder: FsPath) -> PedestrianTrack:
    d = r.mapping(d, key, {"route", "speed_mps", "start_s", "trajectory", "id", "offset", "rotate_rad",
                           "radius_m", "gives_way"})
    gives_way = d.get("gives_way", False)
    if not isinstance(gives_way, bool):
        raise r.fail(f"{key}.gives_way", "true or false", gives_way)
    return dataclasses.replace(_track(d, key, r, folder), gives_way=gives_way)


def _track(d: dict, key: str, r: _Reader, folder: FsPath) -> PedestrianTrack:
    radius = r.number(d.get("radius_m", 0.25), f"{key}.radius_m", positive=True)
    start = r.number(d.get("start_s", 0.0), f"{key}.start_s")
    if ("route" in d) == ("trajectory" in d):
        raise r.fail(key, "exactly one of 'route' or 'trajectory'", sorted(d))
    if "route" in d:
        route = r.points(d["route"], f"{key}.route")
        speed = r.number(d.get("speed_mps"), f"{key}.speed_mps", positive=True)
        return route_track(route, speed, start, radius)
    file = _resolve_data(str(d["trajectory"]), folder, r, f"{key}.trajectory")
    if "id" not in d or isinstance(d["id"], bool) or not isinstance(d["id"], int):
        raise r.fail(f"{key}.id", "an integer pedestrian id", d.get("id"))
    offset = r.vector(d.get("offset", [0.0, 0.0]), f"{key}.offset", 2)
    rotate = r.number(d.get("rotate_rad", 0.0), f"{key}.rotate_rad")
    try:
        return load_track(file, d["id"], offset, rotate, start, radius)  # type: ignore[arg-type]
    except ValueError as e:
        raise r.fail(f"{key}.id", "an id present in the trajectory file", f"{d['id']} ({e})") from e


def world_from_dict(data: Any, source: str = "<dict>", folder: FsPath | None = None, check: bool = True) -> World:
    """Build and (optionally) check a ``World`` from parsed scenario data."""
    r = _Reader(source)
    folder = folder or FsPath.cwd()
    d = r.mapping(data, "", _TOP_KEYS)
    for required in ("paths", "start"):
        if required not in d:
            raise r.fail(required, "this key to be present")
    paths = tuple(_path(p, f"paths[{i}]", r) for i, p in enumerate(r.list_of(d["paths"], "paths")))
    if not paths:
        raise r.fail("paths", "at least one path")
    goal = None
    if d.get("goal") is not None:
        g = r.mapping(d["goal"], "goal", {"center", "radius_m"})
        goal = Goal(center=r.vector(g.get("center"), "goal.center", 2),  # type: ignore[arg-type]
                    radius_m=r.number(g.get("radius_m", 1.0), "goal.radius_m", positive=True))
    h = r.mapping(d.get("handler", {}), "handler",
                  {"side", "handle_length_m", "azimuth_offset_rad", "elevation_rad"})
    handler = HandlerSpec(
        side=r.choice(h.get("side", "right"), "handler.side", ("left", "right")),  # type: ignore[arg-type]
        handle_length_m=r.number(h.get("handle_length_m", 1.0), "handler.handle_length_m", positive=True),
        azimuth_offset_rad=None if h.get("azimuth_offset_rad") is None
        else r.number(h["azimuth_offset_rad"], "handler.azimuth_offset_rad"),
        elevation_rad=None if h.get("elevation_rad") is None else r.number(h["elevation_rad"], "handler.elevation_rad"),
    )
    dpad = []
    for i, e in enumerate(r.list_of(d.get("dpad"), "dpad")):
        e = r.mapping(e, f"dpad[{i}]", {"t_s", "button"})
        dpad.append(DpadEvent(t_s=r.number(e.get("t_s"), f"dpad[{i}].t_s", nonneg=True),
                              button=r.choice(e.get("button"), f"dpad[{i}].button",  # type: ignore[arg-type]
                                              ("center", "up", "down", "left", "right"))))
    bounds = None if d.get("bounds") is None else r.vector(d["bounds"], "bounds", 4)
    if bounds is not None and (bounds[2] <= bounds[0] or bounds[3] <= bounds[1]):
        raise r.fail("bounds", "[xmin, ymin, xmax, ymax] with xmax > xmin and ymax > ymin", list(bounds))
    world = World(
        name=str(d.get("name", FsPath(source).stem)),
        paths=paths,
        obstacles=tuple(_obstacle(o, f"obstacles[{i}]", r) for i, o in enumerate(r.list_of(d.get("obstacles"),
                                                                                             "obstacles"))),
        pedestrians=tuple(_pedestrian(p, f"pedestrians[{i}]", r, folder)
                          for i, p in enumerate(r.list_of(d.get("pedestrians"), "pedestrians"))),
        start=r.vector(d["start"], "start", 3),  # type: ignore[arg-type]
        goal=goal,
        handler=handler,
        speed_mps=r.number(d.get("speed_mps", 0.9), "speed_mps", positive=True),
        time_limit_s=r.number(d.get("time_limit_s", 60.0), "time_limit_s", positive=True),
        dpad=tuple(sorted(dpad, key=lambda e: e.t_s)),
        bounds=bounds,  # type: ignore[arg-type]
    )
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
    try:
        text = p.read_text()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario file ({e.strerror})") from e
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{p}: not valid YAML ({e})") from e
    return world_from_dict(data, str(p), p.parent, check=check)


def list_scenarios() -> list[FsPath]:
    """The shipped scenario files."""
    return sorted(SCENARIO_DIR.glob("*.yaml"))
