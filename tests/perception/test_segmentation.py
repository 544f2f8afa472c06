"""Weight-free walkable segmentation on a synthetic frame, scored against the ray-cast ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from milo.perception.errors import PerceptionInputError
from milo.perception.segmentation import ColourSeedSegmenter, prompt_points
from milo.robot.sim_sensors import HIT_GROUND
from milo.spec import Label


def true_walkable(sensors, pose, t):
    cam = sensors.camera
    dirs = sensors._cam_dirs
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.column_stack([c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]])
    o = np.array([pose[0] + c * cam.extrinsics.position_m[0], pose[1] + s * cam.extrinsics.position_m[0],
                  cam.extrinsics.position_m[2]])
    t_hit, kind, _, _ = sensors._cast(np.broadcast_to(o, d.shape), d, 12.0, t)
    hit = o + t_hit[:, None] * d
    walk = (kind == HIT_GROUND) & (sensors.raster.label_at(hit[:, :2]) == Label.WALKABLE)
    return walk.reshape(cam.shape)


def test_prompt_points_sit_near_the_lower_centre():
    p = prompt_points(900, 400)
    assert p.shape == (3, 2) and (np.abs(p[:, 0] - 450) < 120).all() and (p[:, 1] > 350).all()


def test_colour_seed_mask_matches_the_walkable_ground(demo_sensors, demo_frame):
    res = ColourSeedSegmenter().segment(demo_frame.image)
    assert res.degraded and res.mask.dtype == bool and res.mask.shape == (400, 900)
    truth = true_walkable(demo_sensors, np.array([3.0, 0.0, 0.0]), 4.0)
    iou = (res.mask & truth).sum() / (res.mask | truth).sum()
    assert iou > 0.9


def test_bad_frames_are_refused():
    with pytest.raises(PerceptionInputError, match="uint8 RGB"):
        ColourSeedSegmenter().segment(np.zeros((400, 900), dtype=np.uint8))
