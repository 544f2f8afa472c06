"""The weight-free default segmenter on the Go2's real frames (against the paper's NanoSAM masks), on their
synthetic stand-ins and on the synthetic camera (against the ray-cast truth), against the colour-only
default it replaced."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from milo.perception.errors import PerceptionInputError
from milo.perception.ground import GroundSeedConfig, GroundSeedSegmenter
from milo.perception.models import SEGMENTERS, build_pipeline
from milo.perception.pipeline import PerceptionPipeline
from milo.perception.real_frames import REAL_FRAMES, STAND_INS, real_frame
from milo.perception.segmentation import ColourSeedSegmenter
from milo.perception.types import CameraFrame
from milo.robot.sim_sensors import SimSensors
from milo.spec import Label
from milo.world.scenario import load_scenario


def iou(mask: np.ndarray, truth: np.ndarray) -> float:
    return float((mask & truth).sum() / (mask | truth).sum())


@pytest.mark.parametrize("name", REAL_FRAMES)
def test_real_frames_reach_the_nanosam_masks(name):
    frame = real_frame(name)
    res = GroundSeedSegmenter().segment(frame.image)
    assert res.degraded and res.method == "ground-seed" and res.mask.shape == frame.walkable.shape
    assert iou(res.mask, frame.walkable) >= 0.85


def test_outdoor_no_longer_leaks_into_the_road():
    frame = real_frame("outdoor")
    assert iou(ColourSeedSegmenter().segment(frame.image).mask, frame.walkable) < 0.7
    assert iou(GroundSeedSegmenter().segment(frame.image).mask, frame.walkable) > 0.9


@pytest.mark.parametrize(("name", "at_least"), [("gravel_path", 0.9), ("glass_corridor", 0.85),
                                                ("tiled_plaza", 0.68)])
def test_stand_ins_do_better_than_the_colour_segmenter(name, at_least):
    frame = STAND_INS[name]()
    new = iou(GroundSeedSegmenter().segment(frame.image).mask, frame.walkable)
    assert new >= at_least and new > iou(ColourSeedSegmenter().segment(frame.image).mask, frame.walkable)


def test_facing_a_wall_nothing_is_walkable():
    frame = STAND_INS["facing_wall"]()
    assert ColourSeedSegmenter().segment(frame.image).mask.mean() > 0.9  # NanoSAM's mistake, too
    assert GroundSeedSegmenter().segment(frame.image).mask.mean() < 0.02


def test_synthetic_frame_matches_the_ray_cast_truth(demo_sensors, demo_frame):
    truth = demo_sensors.walkable_truth(np.array([3.0, 0.0, 0.0]), 4.0)
    new = iou(GroundSeedSegmenter().segment(demo_frame.image).mask, truth)
    assert new > 0.98 and new >= iou(ColourSeedSegmenter().segment(demo_frame.image).mask, truth) - 0.005


@pytest.mark.parametrize("name", REAL_FRAMES)
def test_a_larger_frame_is_grown_at_the_working_width_and_refined(name):
    frame = real_frame(name)
    big = np.repeat(np.repeat(frame.image, 3, axis=0), 3, axis=1)
    mask = GroundSeedSegmenter().segment(big).mask
    assert mask.shape == big.shape[:2] and iou(mask[1::3, 1::3], frame.walkable) >= 0.85


def test_a_uniform_frame_is_all_ground_only_below_the_top_band():
    image = np.full((100, 200, 3), 120, np.uint8)
    image[:30] = (40, 90, 200)  # sky
    mask = GroundSeedSegmenter().segment(image).mask
    assert mask[32:].all() and not mask[:29].any()  # the edge itself is a barrier
    cfg = GroundSeedConfig(wall_cover_fraction=1.0)
    assert GroundSeedSegmenter(cfg).segment(np.full((100, 200, 3), 120, np.uint8)).mask.all()


def test_bad_frames_are_refused():
    with pytest.raises(PerceptionInputError, match="uint8 RGB"):
        GroundSeedSegmenter().segment(np.zeros((400, 900, 3), dtype=np.float32))


def test_the_ground_segmenter_is_the_default_everywhere():
    from milo.cli import build_parser

    assert build_pipeline().segmenter.name == "ground-seed" == PerceptionPipeline().segmenter.name
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    for command in ("perceive", "guide"):
        option = next(a for a in sub[command]._actions if a.dest == "segmenter")
        assert option.default == "ground" and tuple(option.choices) == SEGMENTERS
    assert build_pipeline(segmenter="colour").segmenter.name == "colour-seed"
    with pytest.raises(ValueError, match=str(sorted(SEGMENTERS))):
        build_pipeline(segmenter="nope")


def facing_the_tee_wall(segmenter, image=None, lidar: bool = True) -> np.ndarray:
    """The fused BEV of a robot 0.7 m from the end wall of ``tee_end``, facing it, after two LiDAR sweeps and
    two camera frames (``image`` in place of the synthetic camera's when given)."""
    world = load_scenario("tee_end")
    sensors = SimSensors(world=world, seed=0)
    pose = np.array([0.0, 0.3, np.pi / 2])
    pipe = PerceptionPipeline(segmenter=segmenter)
    for t in (0.75, 1.0):
        if lidar:
            pipe.on_lidar(sensors.lidar(pose, t), pose)
        frame = sensors.camera_frame(pose, t)
        shown = frame.image if image is None else cv2.resize(image, frame.image.shape[1::-1])
        pipe.on_camera(CameraFrame(image=shown, camera=frame.camera, stamp_s=t), pose)
    return pipe.bev(pose, 1.0).labels


def test_facing_a_wall_the_fused_bev_has_the_wall_and_no_ground_beyond():
    for image in (None, STAND_INS["facing_wall"]().image):
        labels = facing_the_tee_wall(GroundSeedSegmenter(), image)
        wall_rows = np.flatnonzero((labels == Label.WALL).any(axis=1))
        assert wall_rows.min() < 65  # the wall 0.7 m ahead: BEV row 100 - 35
        assert not (labels[:wall_rows.min() + 3] == Label.WALKABLE).any()



def _lawn_and_path(path_cols: slice, h: int = 180, w: int = 320, seed: int = 0) -> np.ndarray:
    """A lawn with a grey path over ``path_cols`` from the horizon down, a little noise."""
    rng = np.random.default_rng(seed)
    image = np.empty((h, w, 3), dtype=np.float32)
    image[:] = (72, 118, 52)
    image[:40] = (205, 222, 240)
    image[40:, path_cols] = (150, 148, 142)
    return np.clip(image + rng.normal(0, 4, image.shape), 0, 255).astype(np.uint8)


def test_off_the_path_the_lawn_stays_unwalkable_while_the_path_is_in_view():
    seg = GroundSeedSegmenter()
    on_path = seg.segment(_lawn_and_path(slice(100, 220))).mask
    assert on_path[150, 160] and not on_path[150, 20], "on the path: the path is walkable, the lawn not"
    for k in range(10):  # the pair has stepped onto the lawn; the path is still in view on the right
        off = seg.segment(_lawn_and_path(slice(230, 320), seed=k + 1)).mask
        assert not off[150, 160] and off[150, 280], f"frame {k}: the lawn under the robot is not walkable"
    fresh = GroundSeedSegmenter(GroundSeedConfig(memory_frames=0)).segment(_lawn_and_path(slice(230, 320))).mask
    assert fresh[150, 160], "without memory the seed's lawn would be called walkable"


def test_a_new_ground_is_learnt_once_the_old_one_is_out_of_view_and_reset_forgets():
    seg = GroundSeedSegmenter()
    seg.segment(_lawn_and_path(slice(100, 220)))
    lawn_only = _lawn_and_path(slice(0, 0))
    masks = [seg.segment(lawn_only).mask for _ in range(seg.config.relearn_frames + 1)]
    assert not masks[0][150, 160], "the grey ground out of view: nothing walkable at first..."
    assert masks[-1][150, 160], "...then the ground under the robot is the new ground"
    seg.reset()
    assert seg.segment(_lawn_and_path(slice(100, 220))).mask[150, 160], "reset: the first frame sets the ground"


def test_a_pipeline_starts_its_segmenter_afresh():
    seg = GroundSeedSegmenter()
    seg.segment(_lawn_and_path(slice(100, 220)))
    PerceptionPipeline(segmenter=seg)
    assert seg.segment(_lawn_and_path(slice(0, 0))).mask[150, 160]
