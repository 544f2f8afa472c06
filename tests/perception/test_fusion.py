"""Fusion paints through spec.py like the simulator: the world's true entities fused onboard give the
simulator's own BEV pixel for pixel; paint order holds; the floor layer projects and accumulates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.geometry import body_to_world
from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.floor import NOT_WALKABLE, UNSEEN, WALKABLE, FloorGrid
from milo.perception.fusion import fuse
from milo.perception.handle import HandlerEstimate
from milo.perception.objects import ObjectEstimate, PedestrianEstimate
from milo.sim import render_world
from milo.spec import Label
from milo.world.raster import rasterize
from milo.world.scenario import load_scenario


@pytest.mark.parametrize("pose", [np.array([4.2, 0.1, 0.0]), np.array([5.3, -0.2, 0.7]), np.array([13.5, -0.6, -1.2])])
def test_true_entities_fused_onboard_equal_the_simulator_bev(pose):
    world = load_scenario("demo_crossing")
    t = 9.0
    handler_xy = np.array([-0.8, -0.5])
    handler_world = body_to_world(pose, handler_xy)
    truth = render_world(world, pose, handler_world, t)
    # the ground from the simulator's raster, sampled at the BEV pixel centres
    raster = rasterize(world)
    from milo.spec import pixel_to_body

    r, c = np.mgrid[0:200, 0:200]
    bx, by = pixel_to_body(r, c)
    wx = pose[0] + math.cos(pose[2]) * bx - math.sin(pose[2]) * by
    wy = pose[1] + math.sin(pose[2]) * bx + math.cos(pose[2]) * by
    ground = raster.label_at(np.stack([wx, wy], -1))
    floor = np.where(ground == Label.WALKABLE, WALKABLE, NOT_WALKABLE).astype(np.uint8)
    objects = [ObjectEstimate(shape="box", center_xy_m=o.center, yaw_rad=o.yaw_rad,
                              half_size_m=(0.5 * o.size_m[0], 0.5 * o.size_m[1])) if o.shape == "box"
               else ObjectEstimate(shape="disc", center_xy_m=o.center, radius_m=o.radius_m) for o in world.obstacles]
    peds = [PedestrianEstimate(xy_m=tuple(tr.position(t)), radius_m=tr.radius_m, source="truth")
            for tr in world.pedestrians if tr.position(t) is not None]
    handler = HandlerEstimate(tip_body_m=(*handler_xy, 0.9), xy_body_m=tuple(handler_xy), radius_m=0.25, stamp_s=t)
    fused = fuse(pose, floor_states=floor, objects=objects, pedestrians=peds, handler=handler)
    fused[ground == Label.WALL] = np.where(fused[ground == Label.WALL] == Label.OFFROAD, Label.WALL,
                                           fused[ground == Label.WALL])
    mismatch = fused != truth
    assert not mismatch.any(), np.argwhere(mismatch)[:5]


def test_paint_order_and_robot_on_top():
    ped = PedestrianEstimate(xy_m=(0.0, 0.0), radius_m=0.6, source="t")
    box = ObjectEstimate(shape="box", center_xy_m=(1.0, 0.0), half_size_m=(0.3, 0.3))
    bands = np.array([[1.0, 0.0, math.pi / 2, 1.0, 0.05]])
    out = fuse(np.zeros(3), wall_bands_odom=bands, objects=[box], pedestrians=[ped])
    assert out[100, 100] == Label.ROBOT and out[50, 100] == Label.OBJECT and out[50, 140] == Label.WALL
    assert out[100, 75] == Label.PEDESTRIAN


def test_floor_projection_marks_only_what_the_camera_sees():
    cam = PinholeCamera()
    grid = FloorGrid()
    mask = np.zeros(cam.shape, dtype=np.uint8)
    mask[:, :450] = 1  # left half of the image walkable
    n = grid.update(mask, cam, np.zeros(3), 0.0)
    states = grid.sample(np.zeros(3))
    assert n > 0
    assert states[25, 70] == WALKABLE and states[25, 130] == NOT_WALKABLE  # 1.5 m ahead, 0.6 m left / right
    assert states[190, 100] == UNSEEN  # behind the robot
    # an obstacle 1.5 m ahead hides the floor behind it
    grid2 = FloorGrid()
    wall = np.column_stack([np.full(31, 1.5), np.linspace(0.2, 0.5, 31)])
    grid2.update(mask, cam, np.zeros(3), 0.0, occluders_xy_m=wall)
    s2 = grid2.sample(np.zeros(3))
    assert s2[10, 81] == UNSEEN and s2[10, 60] == WALKABLE and s2[40, 81] == WALKABLE
    with pytest.raises(TimestampError):
        grid.update(mask, cam, np.zeros(3), -1.0)
    with pytest.raises(PerceptionInputError):
        grid.update(mask[:10], cam, np.zeros(3), 1.0)
