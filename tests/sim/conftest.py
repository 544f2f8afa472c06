"""Hand-built worlds for simulator tests."""

from __future__ import annotations

import numpy as np
import pytest

from milo.sim import ScenarioVariation, SimConfig
from milo.world.model import Goal, HandlerSpec, Obstacle, Path, PedestrianTrack, World

NO_VARIATION = ScenarioVariation(start_xy_m=0.0, start_yaw_rad=0.0, pedestrian_time_s=0.0)


def _straight_world(
    *, width_m: float = 3.0, walls: str = "none", obstacles: tuple[Obstacle, ...] = (),
    pedestrians: tuple[PedestrianTrack, ...] = (), start: tuple[float, float, float] = (2.0, 0.0, 0.0),
    handler_side: str = "right", offset_rad: float = 0.8, elevation_rad: float = 0.5, length_m: float = 1.0,
) -> World:
    """A 20 m straight path along +x through y = 0, handler angles fixed."""
    return World(
        name="test_straight",
        paths=(Path(kind="polyline", points=np.array([[0.0, 0.0], [20.0, 0.0]]), width_m=width_m, walls=walls),),
        obstacles=obstacles,
        pedestrians=pedestrians,
        start=start,
        goal=Goal(center=(18.0, 0.0), radius_m=1.0),
        handler=HandlerSpec(side=handler_side, handle_length_m=length_m, azimuth_offset_rad=offset_rad,
                            elevation_rad=elevation_rad),
        time_limit_s=30.0,
    )


@pytest.fixture
def exact_config() -> SimConfig:
    """No segmentation gaps, no scenario jitter: every pixel is predictable."""
    return SimConfig(gap_prob=0.0, variation=NO_VARIATION)


@pytest.fixture
def straight_world():
    """Builder of straight test worlds (see ``_straight_world``)."""
    return _straight_world
