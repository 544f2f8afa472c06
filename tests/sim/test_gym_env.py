"""The single-env Gymnasium API, checked by Gymnasium's own checker."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from milo.sim import ENV_ID
from milo.sim.gym_env import GuideDogEnv


def test_registered_env_passes_gymnasiums_checker():
    env = gym.make(ENV_ID)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_reset_with_seed_is_reproducible_and_render_returns_the_newest_frame():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    assert np.array_equal(a, b)
    frame = env.render()
    assert frame.shape == (200, 200, 3) and np.array_equal(frame, np.moveaxis(a[6:9], 0, -1))
    obs, reward, _terminated, _truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (9, 200, 200) and isinstance(reward, float)
    assert set(info["reward_terms"]) and info["collisions"].shape == (8,)


def test_episode_ends_with_truncation_after_100_steps():
    env = gym.make(ENV_ID, obs_size_px=40)
    env.reset(seed=0)
    for t in range(1, 101):
        _, _, terminated, truncated, _ = env.step(np.zeros(3, np.float32))
        if terminated:
            return
        assert truncated == (t == 100)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, np.float32))


def test_bad_action_shape_and_render_mode():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="render_mode"):
        GuideDogEnv(render_mode="video")
