"""Batched env contract: shapes, determinism, autoreset, termination, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from milo.sim import TERMS, make_vec_env


def _rollout(seed: int, steps: int = 130, n: int = 4) -> list[np.ndarray]:
    env = make_vec_env(n, seed=seed)
    obs, _ = env.reset()
    rng = np.random.default_rng(123)
    frames = [obs.copy()]
    for _ in range(steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        frames.append(obs.copy())
        frames.append(reward.copy())
    return frames


def test_same_seed_same_frames_bit_for_bit_across_resets():
    a, b = _rollout(7), _rollout(7)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    c = _rollout(8)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_shapes_and_dtypes():
    env = make_vec_env(3, seed=0)
    obs, info = env.reset()
    assert obs.shape == (3, 9, 200, 200) and obs.dtype == np.uint8
    obs, reward, terminated, truncated, info = env.step(np.zeros((3, 3), np.float32))
    assert reward.shape == (3,) and reward.dtype == np.float32
    assert terminated.dtype == bool and truncated.dtype == bool
    assert info["collisions"].shape == (3, 8)
    assert len(info["reward_terms"]) == len(TERMS)


def test_episodes_truncate_at_100_steps_and_autoreset_redraws_the_world():
    env = make_vec_env(2, seed=1)
    env.reset()
    first_world = env.worlds[0]
    for step in range(1, 101):
        _, _, terminated, truncated, _ = env.step(np.zeros((2, 3), np.float32))
        if terminated.any():
            pytest.skip("a robot left the map before the step limit")
        assert truncated.all() == (step == 100)
    assert env.worlds[0] is not first_world
    assert (env.steps == 0).all() and (env.t_s == 0).all()


def test_leaving_the_map_terminates(straight_world):
    from milo.sim import SimConfig

    world = straight_world(start=(19.5, 0.0, 0.0))
    env = make_vec_env(1, scenario=world, config=SimConfig(gap_prob=0.0))
    env.reset()
    done = False
    for _ in range(40):
        _, _, terminated, truncated, info = env.step(np.array([[1.0, 0.0, 0.0]], np.float32))
        if terminated[0]:
            done = True
            assert info["left_map"][0] and not truncated[0]
            break
    assert done


def test_goal_terminates_only_when_asked(straight_world):
    world = straight_world(start=(16.5, 0.0, 0.0))
    for end_at_goal in (False, True):
        env = make_vec_env(1, scenario=world, end_at_goal=end_at_goal, gap_prob=0.0)
        env.reset()
        reached = False
        for _ in range(12):
            _, _, terminated, _, info = env.step(np.zeros((1, 3), np.float32))
            reached |= bool(info["goal_reached"][0])
            if terminated[0]:
                break
        assert reached
        assert bool(terminated[0]) == end_at_goal


def test_generated_spawns_are_clear_of_walls_obstacles_and_pedestrians():
    from milo.sim import SERIOUS_COLLISIONS

    env = make_vec_env(64, seed=5, obs_size_px=40)
    env.reset()
    for _ in range(3):
        collisions, _ = env.reward_features()
        assert not collisions[:, list(SERIOUS_COLLISIONS)].any()
        for e in range(env.num_envs):
            env._reset_env(e)
        env._update_agents()


def test_spawn_clearance_covers_the_first_step():
    """Walking straight for one step from any spawn touches nothing (0.15 m margin)."""
    from milo.sim import SERIOUS_COLLISIONS

    env = make_vec_env(64, seed=9, obs_size_px=40)
    env.reset()
    _, _, _, _, info = env.step(np.zeros((64, 3), np.float32))
    assert not info["collisions"][:, list(SERIOUS_COLLISIONS)].any()


def test_terminate_on_ends_the_episode_at_a_contact_only_when_asked(straight_world):
    from milo.sim import SimConfig
    from milo.world.model import Obstacle

    box = Obstacle(shape="box", center=(5.0, 0.0), size_m=(0.6, 0.6), height_m=1.0)
    world = straight_world(obstacles=(box,))
    for terminate_on in ((), ("coll_obst_robot",)):
        env = make_vec_env(1, scenario=world, config=SimConfig(gap_prob=0.0, terminate_on=terminate_on))
        env.reset()
        for _ in range(40):
            _, _, terminated, _, info = env.step(np.zeros((1, 3), np.float32))
            if info["collisions"][0, 2]:
                break
        else:
            pytest.fail("the robot never reached the box")
        assert bool(terminated[0]) == bool(terminate_on) == bool(info["crashed"][0])


def test_terminate_on_rejects_unknown_terms():
    from milo.sim import SimConfig

    with pytest.raises(ValueError, match="coll_tree_robot"):
        SimConfig(terminate_on=("coll_tree_robot",))


def _head_on(straight_world, gives_way: bool, avoidance: bool):
    """Robot walking straight along a 3 m path toward a pedestrian on its centre line."""
    from milo.sim import ScenarioVariation, SimConfig
    from milo.sim.env import PedestrianAvoidance
    from milo.world.pedestrians import route_track

    track = route_track(np.array([[19.0, 0.05], [0.0, 0.05]]), 1.4)
    world = straight_world(pedestrians=(dataclasses.replace(track, gives_way=gives_way),))
    cfg = SimConfig(gap_prob=0.0, pedestrian_avoidance=PedestrianAvoidance() if avoidance else None,
                    variation=ScenarioVariation(start_xy_m=0.0, start_yaw_rad=0.0, pedestrian_time_s=0.0))
    env = make_vec_env(1, scenario=world, config=cfg)
    env.reset()
    contact, gap = False, np.inf
    for _ in range(40):
        _, _, _, _, info = env.step(np.zeros((1, 3), np.float32))
        contact |= bool(info["collisions"][0, [3, 7]].any())
        # distance from the pedestrian to the robot-handler segment (the handle must not be walked through)
        a, b, q = env.poses[0, :2], env.handlers[0, :2], env.peds[0, 0, :2]
        t = np.clip(np.dot(q - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        gap = min(gap, float(np.linalg.norm(q - (a + t * (b - a)))))
    return contact, gap, float(np.abs(env.ped_lateral).max())


def test_pedestrians_that_give_way_pass_robot_and_handler_clear(straight_world):
    contact, gap, _ = _head_on(straight_world, gives_way=True, avoidance=True)
    assert not contact
    assert gap > 0.5  # pedestrian radius 0.25 + handler radius 0.25: never between them or on them


@pytest.mark.parametrize(("gives_way", "avoidance"), [(False, True), (True, False)])
def test_blind_pedestrians_walk_their_track_into_the_robot(straight_world, gives_way, avoidance):
    contact, _, shift = _head_on(straight_world, gives_way=gives_way, avoidance=avoidance)
    assert contact and shift == 0.0


def test_generated_pedestrians_give_way_unless_configured_not_to():
    from milo.sim import WorldGenConfig, generate_world

    rng = np.random.default_rng(3)
    worlds = [generate_world(rng) for _ in range(20)]
    assert all(p.gives_way for w in worlds for p in w.pedestrians)
    blind = generate_world(np.random.default_rng(4), WorldGenConfig(give_way_prob=0.0))
    assert blind.pedestrians and not any(p.gives_way for p in blind.pedestrians)
    assert [p.position(0.0).tolist() for p in blind.pedestrians] == [
        p.position(0.0).tolist() for p in generate_world(np.random.default_rng(4)).pedestrians]


def test_give_way_probability_mixes_yielding_and_blind_pedestrians():
    from milo.sim import WorldGenConfig, generate_world

    rng = np.random.default_rng(5)
    flags = [p.gives_way for _ in range(60) for p in generate_world(rng, WorldGenConfig(give_way_prob=0.5)).pedestrians]
    assert len(flags) > 30 and 0.3 < np.mean(flags) < 0.7
    with pytest.raises(ValueError, match="give_way_prob"):
        WorldGenConfig(give_way_prob=1.5)


def test_returned_observation_survives_the_next_step():
    env = make_vec_env(2, seed=0)
    _obs, _ = env.reset()
    obs1, *_ = env.step(np.zeros((2, 3), np.float32))
    keep = obs1.copy()
    env.step(np.ones((2, 3), np.float32))
    assert np.array_equal(obs1, keep)


@pytest.mark.parametrize(("actions", "message"), [
    (np.zeros((2, 2), np.float32), "shape"),
    (np.array([[0, 0, 0], [0, np.nan, 0]], np.float32), "env 1, component 1 (lateral)"),
    (np.array([[1.5, 0, 0], [0, 0, 0]], np.float32), "env 0, component 0 (forward)"),
    (np.array([["a", "b", "c"]] * 2), "numeric"),
])
def test_bad_actions_are_rejected_with_a_clear_message(actions, message):
    env = make_vec_env(2, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        env.step(actions)


def test_bad_construction_arguments():
    with pytest.raises(ValueError, match="unknown viewport"):
        make_vec_env(1, viewport_m=5.0)
    with pytest.raises(ValueError, match="divisor of 200"):
        make_vec_env(1, obs_size_px=64)
    with pytest.raises(TypeError, match="unknown SimConfig fields"):
        make_vec_env(1, obs_size=100)
    with pytest.raises(ValueError, match="num_envs"):
        make_vec_env(0)
    env = make_vec_env(1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((1, 3), np.float32))
    with pytest.raises(ValueError, match="speed_mps"):
        env.set_speed(-1.0)


def test_speed_scales_the_whole_command():
    env = make_vec_env(1, seed=0)
    env.reset()
    env.set_speed(0.45)
    twist = env.action_to_twist(np.array([[0.0, 1.0, 1.0]], np.float32))
    assert twist[0] == pytest.approx([0.45, 0.75, 0.25])


def test_unknown_backend_is_named():
    with pytest.raises(ValueError, match=r"unknown simulator backend 'cuda'.*numba-cpu"):
        make_vec_env(1, backend="cuda")
