"""Shared fixtures: the demo scenario's synthetic sensors (numba kernels compile once per session)."""

from __future__ import annotations

import numpy as np
import pytest

from milo.robot.sim_sensors import SimSensors
from milo.world.scenario import load_scenario


@pytest.fixture(scope="session")
def demo_world():
    return load_scenario("demo_crossing")


@pytest.fixture(scope="session")
def demo_sensors(demo_world):
    return SimSensors(world=demo_world, seed=0)


@pytest.fixture(scope="session")
def demo_frame(demo_sensors):
    return demo_sensors.camera_frame(np.array([3.0, 0.0, 0.0]), 4.0)
