"""A small simulated robot for runtime tests: the real sim backend and perception pipeline with a
coarse LiDAR and a small camera, so a simulated second costs little."""

from __future__ import annotations

import math

import pytest

from milo.perception.pipeline import PerceptionPipeline
from milo.robot.sim import SimBackend, small_sensors
from milo.world.scenario import load_scenario, world_from_dict

SMALL = small_sensors()


def straight_world(**extra):
    """A 30 m open path, start at its beginning."""
    data = {"name": "straight", "paths": [{"kind": "polyline", "points": [[0, 0], [30, 0]], "width_m": 2.0}],
            "start": [1.0, 0.0, 0.0], "goal": {"center": [29.0, 0.0], "radius_m": 1.0}, "time_limit_s": 40,
            "handler": {"side": "right", "azimuth_offset_rad": 0.6, "elevation_rad": 0.5}}
    data.update(extra)
    return world_from_dict(data)


def junction_world(dpad):
    """A straight path with a branch to the left 5 m ahead."""
    return world_from_dict({
        "name": "junction",
        "paths": [{"kind": "polyline", "points": [[0, 0], [16, 0]], "width_m": 1.6},
                  {"kind": "polyline", "points": [[6, 0], [6, 12]], "width_m": 1.6}],
        "start": [1.0, 0.0, 0.0], "time_limit_s": 30, "dpad": dpad,
        "handler": {"side": "right", "azimuth_offset_rad": 0.6, "elevation_rad": 0.5}})


@pytest.fixture
def make_backend():
    def make(world=None, seed=0, episode=0, **kw):
        return SimBackend(world if world is not None else straight_world(), seed=seed, episode=episode,
                          config=SMALL, **kw)
    return make


@pytest.fixture
def pipeline():
    return PerceptionPipeline()


@pytest.fixture(scope="session")
def policy_controller():
    from milo.nav.controller import PolicyNav
    from milo.nav.policy import find_default_policy

    path = find_default_policy()
    assert path is not None, "the repository ships a policy in policies/"
    return PolicyNav(path)


@pytest.fixture(scope="session")
def demo_world():
    return load_scenario("demo_crossing")


def near(a, b, tol=1e-6):
    return math.isclose(a, b, abs_tol=tol)
