"""The privileged expert: its what-if check agrees with the simulator, and it drives better than straight."""

from __future__ import annotations

import numpy as np
import pytest

from milo.geometry import integrate_twist
from milo.learn.expert import ExpertConfig, PrivilegedExpert
from milo.sim.env import make_vec_env
from milo.sim.rewards import SERIOUS_COLLISIONS


def test_probe_contacts_predicts_what_step_reports() -> None:
    # blind pedestrians: the only thing the probe does not predict is the give-way reaction
    env = make_vec_env(6, seed=11, obs_size_px=40, pedestrian_avoidance=None, autoreset=False)
    env.reset()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(40):
        actions = rng.uniform(-1.0, 1.0, (6, 3)).astype(np.float32)
        nxt = integrate_twist(env.poses, env.action_to_twist(actions), env.cfg.dt_s)
        predicted, occupancy = env.probe_contacts(nxt[:, None], np.array([env.cfg.dt_s]))
        _, _, terminated, truncated, info = env.step(actions)
        np.testing.assert_array_equal(predicted[:, 0], info["collisions"])
        assert occupancy.shape == (6, 1, 2) and ((occupancy >= 0) & (occupancy <= 1)).all()
        checked += int(info["collisions"].any())
        if (terminated | truncated).any():
            break
    assert checked > 0  # the random walk touched something, so the comparison had positives


def test_probe_contacts_refuses_wrong_shapes() -> None:
    env = make_vec_env(2, seed=0, obs_size_px=40)
    env.reset()
    with pytest.raises(ValueError, match=r"poses must be \(2, K, 3\)"):
        env.probe_contacts(np.zeros((3, 1, 3)), np.zeros(1))
    with pytest.raises(ValueError, match="ahead_s"):
        env.probe_contacts(np.zeros((2, 4, 3)), np.zeros(3))


def _collision_free_share(act, env) -> float:
    """Share of every env's first episode without a wall, obstacle or pedestrian contact."""
    hit = np.zeros(env.num_envs, dtype=bool)
    live = np.ones(env.num_envs, dtype=bool)
    while live.any():
        _, _, terminated, truncated, info = env.step(act())
        hit |= live & info["collisions"][:, list(SERIOUS_COLLISIONS)].any(axis=1)
        live &= ~(terminated | truncated)
    return float(1.0 - hit.mean())


def test_expert_drives_far_better_than_walking_straight() -> None:
    n = 10
    straight = make_vec_env(n, seed=5, obs_size_px=40, episode_steps=60)
    straight.reset()
    zero = np.zeros((n, 3), dtype=np.float32)
    baseline = _collision_free_share(lambda: zero, straight)
    env = make_vec_env(n, seed=5, obs_size_px=40, episode_steps=60)
    env.reset()
    expert = PrivilegedExpert(env)
    first = expert.act()
    assert first.shape == (n, 3) and first.dtype == np.float32 and (np.abs(first) <= 1.0).all()
    assert _collision_free_share(expert.act, env) >= max(0.75, baseline + 0.3)


def test_expert_config_is_checked() -> None:
    with pytest.raises(ValueError, match="hold_steps"):
        ExpertConfig(horizon_steps=4, hold_steps=5)
    with pytest.raises(ValueError, match="yaw_actions"):
        ExpertConfig(yaw_actions=(0.0, 1.5))
    small = ExpertConfig(forward_actions=(0.0,), lateral_actions=(0.0, 1.0), yaw_actions=(0.0,))
    assert small.candidates().shape == (2, 3)
