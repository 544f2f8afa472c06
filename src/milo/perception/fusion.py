"""Fusion: the perception layers painted into the policy's BEV through ``spec.py``, in paint order.

Inputs are in the ``odom`` frame (walls, objects, pedestrians, floor) or the body frame (handler);
the output is the (200, 200) label image a robot at ``pose`` sees, with the same conventions
as ``milo.sim.render_world``: floor < walls < objects < pedestrians < handler < robot.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from milo.bev.paint import empty_bev, paint_boxes, paint_discs
from milo.geometry import GO2, RobotGeometry, body_to_world
from milo.perception.floor import WALKABLE
from milo.perception.handle import HandlerEstimate
from milo.perception.objects import ObjectEstimate, PedestrianEstimate
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, Label, check_viewport


def fuse(
    pose: np.ndarray,
    *,
    floor_states: np.ndarray | None = None,
    wall_bands_odom: np.ndarray | None = None,
    objects: Sequence[ObjectEstimate] = (),
    pedestrians: Sequence[PedestrianEstimate] = (),
    handler: HandlerEstimate | None = None,
    viewport_m: float = DEFAULT_VIEWPORT_M,
    size_px: int = BEV_SIZE_PX,
    geometry: RobotGeometry = GO2,
) -> np.ndarray:
    """(size_px, size_px) uint8 BEV labels for a robot at ``pose`` (x, y, yaw in odom).

    ``floor_states`` is a ``FloorGrid.sample`` of the same pose and viewport; ``wall_bands_odom``
    (N, 5) odom boxes x, y, yaw, half length, half width.
    """
    viewport_m = check_viewport(viewport_m)
    pose = np.asarray(pose, dtype=np.float64)
    labels = empty_bev(size_px)
    if floor_states is not None:
        if floor_states.shape != labels.shape:
            raise ValueError(f"floor states have shape {floor_states.shape}, expected {labels.shape}")
        labels[floor_states == WALKABLE] = Label.WALKABLE
    if wall_bands_odom is not None and len(wall_bands_odom):
        paint_boxes(labels, pose, wall_bands_odom, Label.WALL, viewport_m)
    boxes = [(*o.center_xy_m, o.yaw_rad, *o.half_size_m) for o in objects if o.shape == "box"]
    discs = [(*o.center_xy_m, o.radius_m) for o in objects if o.shape == "disc"]
    if boxes:
        paint_boxes(labels, pose, np.array(boxes), Label.OBJECT, viewport_m)
    if discs:
        paint_discs(labels, pose, np.array(discs), Label.OBJECT, viewport_m)
    if pedestrians:
        paint_discs(labels, pose, np.array([(*q.xy_m, q.radius_m) for q in pedestrians]), Label.PEDESTRIAN, viewport_m)
    if handler is not None:
        xy = body_to_world(pose, np.array(handler.xy_body_m))
        paint_discs(labels, pose, np.array([[xy[0], xy[1], handler.radius_m]]), Label.HANDLER, viewport_m)
    paint_boxes(labels, pose, np.array([[*pose, geometry.half_length_m, geometry.half_width_m]]), Label.ROBOT,
                viewport_m)
    return labels

