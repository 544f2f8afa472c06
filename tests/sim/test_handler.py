"""The handler who follows (``milo.sim.handler``) against the paper's rigid one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from milo.geometry import GO2, handler_to_handle_angles
from milo.sim import SimConfig, make_vec_env
from milo.sim.handler import HandlerFollowConfig
from milo.sim.rewards import COLLISION_TERMS

HANDLER_WALL = COLLISION_TERMS.index("coll_wall_handler")


def _corridor_env(straight_world, exact_config, model: str, width_m: float = 1.0):
    world = straight_world(width_m=width_m, walls="both", start=(1.0, 0.0, 0.0), offset_rad=0.9)
    cfg = dataclasses.replace(exact_config, handler_model=model)
    env = make_vec_env(1, seed=0, scenario=world, config=cfg)
    env.reset()
    return env


def _walk(env, steps: int, action=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Handler body offsets (steps, 2) and collision flags (steps, 8) walking ``action``."""
    body, flags = [], []
    for _ in range(steps):
        *_, info = env.step(np.array([action], dtype=np.float32))
        body.append(env.handler_body[0].copy())
        flags.append(info["collisions"][0])
    return np.array(body), np.array(flags)


def test_in_a_corridor_narrower_than_the_pair_the_follower_falls_in_behind(straight_world, exact_config):
    """1.0 m between walls, a handler 0.69 m to the robot's right: the rigid one walks in the wall
    every step, the follower behind the robot, touching nothing."""
    rigid_body, rigid_flags = _walk(_corridor_env(straight_world, exact_config, "rigid"), 30)
    follow_body, follow_flags = _walk(_corridor_env(straight_world, exact_config, "follow"), 30)
    assert rigid_flags[:, HANDLER_WALL].all()
    np.testing.assert_allclose(rigid_body, np.broadcast_to(rigid_body[0], rigid_body.shape))  # fixed offset
    assert not follow_flags[:, HANDLER_WALL].any()
    assert (np.abs(follow_body[:, 1]) < 0.5 - GO2.handler_radius_m).all()  # inside the corridor
    assert (follow_body[:, 0] < -GO2.half_length_m).all()  # behind the robot


def test_with_room_the_follower_walks_at_the_preferred_place(straight_world, exact_config):
    env = _corridor_env(straight_world, exact_config, "follow", width_m=3.0)
    body, flags = _walk(env, 20)
    np.testing.assert_allclose(body[-1], env.handler_pref_body[0], atol=0.02)
    assert not flags[:, HANDLER_WALL].any()


def test_the_handle_bounds_and_a_persons_pace_hold_under_any_commands():
    """Random commands: the handler stays within the handle's reach of the joint, clear of the
    robot's footprint, and where the handle does not pull, walks within a person's speed."""
    f = HandlerFollowConfig()
    env = make_vec_env(16, seed=3)
    env.reset()
    rng = np.random.default_rng(0)
    mount = np.array(GO2.handle_mount_xy_m)
    for _ in range(60):
        before = env.handlers[:, :2].copy()
        env.step(rng.uniform(-1, 1, (16, 3)).astype(np.float32))
        reach = np.linalg.norm(env.handler_body - mount, axis=1)
        assert (reach <= env.handle_length_m * math.cos(f.min_elevation_rad) + 1e-9).all()
        gap = np.hypot(np.maximum(np.abs(env.handler_body[:, 0]) - GO2.half_length_m, 0),
                       np.maximum(np.abs(env.handler_body[:, 1]) - GO2.half_width_m, 0))
        assert (gap >= GO2.handler_radius_m - 1e-6).all()
        fresh = env.steps == 1  # autoreset this step: a new world, not a walk
        pulled = reach >= env.handle_length_m * math.cos(f.min_elevation_rad) - 1e-6
        speed = np.linalg.norm(env.handlers[:, :2] - before, axis=1) / env.cfg.dt_s
        assert (speed[~fresh & ~pulled] <= f.max_speed_mps + 0.5).all()


def test_the_handle_angles_follow_the_handler(straight_world, exact_config):
    """The encoders' angles put the handle's tip over where the follower is."""
    env = _corridor_env(straight_world, exact_config, "follow")
    pref_az, _ = handler_to_handle_angles(env.handler_pref_body[0], float(env.handle_length_m[0]))
    _walk(env, 10)
    az, el = handler_to_handle_angles(env.handler_body[0], float(env.handle_length_m[0]))
    assert abs(az) > abs(pref_az) + 0.3  # swung toward straight behind
    assert 0.0 <= el < math.pi / 2


def test_the_sim_backend_streams_the_followers_angles(straight_world):
    from milo.robot.sim import SimBackend

    world = straight_world(width_m=1.0, walls="both", start=(1.0, 0.0, 0.0), offset_rad=0.9)
    backend = SimBackend(world, seed=0)
    pref_az, _ = handler_to_handle_angles(backend.env.handler_pref_body[0], float(backend.env.handle_length_m[0]))
    for k in range(1, 41):
        backend.send_velocity(0.9, 0.0, 0.0)
        backend.advance_to(0.05 * k)
    reading = backend.values.latest("handle")
    assert reading is not None and abs(reading.azimuth_rad) > abs(pref_az) + 0.2
    assert not any(s.collisions[HANDLER_WALL] for s in backend.truth[10:])


@pytest.mark.parametrize("bad", [{"max_speed_mps": 0.0}, {"catch_s": -1.0}, {"arc_steps": 0},
                                 {"min_elevation_rad": 2.0}])
def test_bad_follow_settings_name_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        HandlerFollowConfig(**bad)


def test_unknown_handler_model_is_refused():
    with pytest.raises(ValueError, match="handler_model"):
        SimConfig(handler_model="floating")  # type: ignore[arg-type]
