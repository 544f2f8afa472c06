"""Hand-built inputs for the speech tests: BEVs painted from body-frame shapes, fused frames and LiDAR objects."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from milo.perception.objects import LidarObjects, ObjectEstimate, PedestrianEstimate
from milo.perception.pipeline import FusedBev
from milo.spec import BEV_SIZE_PX, Label, pixel_to_body

_ROWS, _COLS = np.meshgrid(np.arange(BEV_SIZE_PX), np.arange(BEV_SIZE_PX), indexing="ij")
BODY_X, BODY_Y = pixel_to_body(_ROWS, _COLS)
"""Body-frame coordinates (x forward, y left) of every BEV pixel centre."""


def paint(walkable: Callable[[np.ndarray, np.ndarray], np.ndarray],
          wall: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """A (200, 200) label BEV: walkable where ``walkable(x, y)``, walls where ``wall(x, y)``, the robot's
    footprint at the centre, off-road elsewhere."""
    labels = np.zeros((BEV_SIZE_PX, BEV_SIZE_PX), dtype=np.uint8)
    labels[walkable(BODY_X, BODY_Y)] = Label.WALKABLE
    if wall is not None:
        labels[wall(BODY_X, BODY_Y)] = Label.WALL
    labels[(np.abs(BODY_X) <= 0.35) & (np.abs(BODY_Y) <= 0.15)] = Label.ROBOT
    return labels


def corridor(width_m: float = 2.0) -> np.ndarray:
    return paint(lambda x, y: np.abs(y) <= width_m / 2)


def right_branch(at_m: float = 1.3, width_m: float = 2.0, branch_m: float = 1.6) -> np.ndarray:
    """A corridor with a branch to the right whose centre is ``at_m`` ahead."""
    return paint(lambda x, y: (np.abs(y) <= width_m / 2) | ((np.abs(x - at_m) <= branch_m / 2) & (y < 0)))


def fused(labels: np.ndarray, pedestrians: tuple[PedestrianEstimate, ...] = ()) -> FusedBev:
    return FusedBev(labels=labels, degraded=(), pedestrians=pedestrians, handler=None)


def lidar(objects: list[ObjectEstimate] = (), wall_bands: np.ndarray | None = None) -> LidarObjects:
    return LidarObjects(wall_bands=np.zeros((0, 5)) if wall_bands is None else wall_bands, objects=list(objects),
                        pedestrians=[])


def bin_at(x: float, y: float) -> ObjectEstimate:
    return ObjectEstimate(shape="disc", center_xy_m=(x, y), radius_m=0.3, label="bin")


def person(x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> PedestrianEstimate:
    return PedestrianEstimate(xy_m=(x, y), radius_m=0.25, source="lidar", velocity_mps=(vx, vy))
