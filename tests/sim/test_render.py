"""The rendered BEV against the contract in milo.spec, and the kernel against the NumPy reference."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from milo import spec
from milo.sim import kernels, make_vec_env, render_world
from milo.spec import Label, frame_from_stack
from milo.world.model import Obstacle, PedestrianTrack

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from reference_render import reference_frame, reference_labels


def _labels(obs: np.ndarray, env_index: int = 0) -> np.ndarray:
    return spec.decode(frame_from_stack(obs[env_index]))


def test_obstacle_one_metre_ahead_half_metre_right_lands_where_the_contract_says(exact_config, straight_world):
    world = straight_world(obstacles=(Obstacle(shape="cylinder", center=(3.0, -0.5), radius_m=0.1),))
    env = make_vec_env(1, seed=0, scenario=world, config=exact_config)
    obs, _ = env.reset()
    labels = _labels(obs)
    rows, cols = np.nonzero(labels == Label.OBJECT)
    x, y = spec.pixel_to_body(rows.mean(), cols.mean())
    assert x == pytest.approx(1.0, abs=0.02)
    assert y == pytest.approx(-0.5, abs=0.02)
    assert rows.mean() < spec.BEV_SIZE_PX / 2  # ahead is up
    assert cols.mean() > spec.BEV_SIZE_PX / 2  # right is right


def test_robot_footprint_is_centred_and_points_up(exact_config, straight_world):
    env = make_vec_env(1, seed=0, scenario=straight_world(start=(5.0, 0.0, 1.0)), config=exact_config)
    obs, _ = env.reset()
    rows, cols = np.nonzero(_labels(obs) == Label.ROBOT)
    assert rows.mean() == pytest.approx(99.5, abs=0.5) and cols.mean() == pytest.approx(99.5, abs=0.5)
    res = spec.metres_per_px()
    assert (rows.max() - rows.min() + 1) * res == pytest.approx(0.70, abs=0.03)  # length along the image's up
    assert (cols.max() - cols.min() + 1) * res == pytest.approx(0.31, abs=0.03)


def test_paint_order_and_palette(exact_config, straight_world):
    # a pedestrian standing on a box on a walled path: the pedestrian is painted over the box
    ped = PedestrianTrack(times_s=np.array([0.0, 100.0]), xy=np.array([[3.5, 0.0], [3.5, 0.0]]))
    world = straight_world(walls="both", width_m=2.0, pedestrians=(ped,),
                           obstacles=(Obstacle(shape="box", center=(3.5, 0.0), size_m=(1.0, 1.0)),))
    env = make_vec_env(1, seed=0, scenario=world, config=exact_config)
    obs, _ = env.reset()
    labels = _labels(obs)
    row, col = (int(v) for v in spec.body_to_pixel(1.5, 0.0))
    assert labels[row, col] == Label.PEDESTRIAN
    row, col = (int(v) for v in spec.body_to_pixel(1.5, 0.45))
    assert labels[row, col] == Label.OBJECT
    row, col = (int(v) for v in spec.body_to_pixel(0.0, 1.05))  # the left wall just outside the 2 m path
    assert labels[row, col] == Label.WALL
    row, col = (int(v) for v in spec.body_to_pixel(0.0, 1.6))
    assert labels[row, col] == Label.OFFROAD
    assert set(np.unique(labels)) == {int(v) for v in Label}
    frame = frame_from_stack(obs[0])
    for label in Label:
        assert (frame[labels == label] == spec.PALETTE[label]).all()


def test_handler_drawn_behind_right_of_the_robot_by_default(exact_config, straight_world):
    env = make_vec_env(1, seed=0, scenario=straight_world(), config=exact_config)
    obs, _ = env.reset()
    rows, cols = np.nonzero(_labels(obs) == Label.HANDLER)
    x, y = spec.pixel_to_body(rows.mean(), cols.mean())
    assert x < 0 and y < 0


def test_eight_metre_viewport_shows_twice_the_ground(exact_config, straight_world):
    world = straight_world(obstacles=(Obstacle(shape="cylinder", center=(5.0, 0.0), radius_m=0.2),))
    near = make_vec_env(1, scenario=world, config=exact_config)
    far = make_vec_env(1, scenario=world, viewport_m=8.0, config=exact_config)
    assert (_labels(near.reset()[0]) == Label.OBJECT).sum() == 0  # 3 m ahead: outside 4 m
    lab = _labels(far.reset()[0])
    rows, _ = np.nonzero(lab == Label.OBJECT)
    x, _ = spec.pixel_to_body(rows.mean(), 100, viewport_m=8.0)
    assert x == pytest.approx(3.0, abs=0.04)


def test_frame_stack_is_oldest_first(exact_config, straight_world):
    world = straight_world(obstacles=(Obstacle(shape="cylinder", center=(3.5, 0.5), radius_m=0.2),))
    env = make_vec_env(1, seed=0, scenario=world, config=exact_config)
    obs, _ = env.reset()
    frames = [obs.copy()]
    for _ in range(2):
        obs, *_ = env.step(np.array([[1.0, 0.0, 0.0]], np.float32))
        frames.append(obs.copy())
    newest = frames[-1][0]
    assert (newest[0:3] == frames[0][0][6:9]).all()
    assert (newest[3:6] == frames[1][0][6:9]).all()
    assert not (newest[6:9] == newest[0:3]).all()  # the world moved


def test_kernel_matches_numpy_reference_pixel_for_pixel():
    env = make_vec_env(6, seed=11)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(15):
        obs, *_ = env.step(rng.uniform(-1, 1, (6, 3)).astype(np.float32))
    for e in range(6):
        p = env.poses[e]
        ref = reference_labels(200, env.grids[e], tuple(env.grid_origins[e]), env.cfg.map_res_m,
                               kernels.OBS_GROUND_LUT, p[0], p[1], p[2], env.res_m,
                               env.obstacles[e, : env.n_obstacles[e]], env.peds[e], env.handlers[e], p,
                               *env._half, True)
        assert (reference_frame(ref) == obs[e, 6:9]).all()


def test_render_world_matches_env_frame(exact_config, straight_world):
    world = straight_world(obstacles=(Obstacle(shape="box", center=(3.0, 0.3), size_m=(0.5, 0.4), yaw_rad=0.3),))
    env = make_vec_env(1, scenario=world, config=exact_config)
    obs, _ = env.reset()
    labels = render_world(world, env.poses[0], env.handlers[0, :2])
    assert (labels == _labels(obs)).mean() > 0.999
