"""The privileged expert: its what-if check agrees with the simulator, and it drives better than straight."""

from __future__ import annotations

import numpy as np
import pytest

from milo.geometry import integrate_twist
from milo.learn.config import ExpertConfig
from milo.learn.evaluate import ZeroPolicy, evaluate
from milo.learn.expert import PrivilegedExpert
from milo.sim.env import make_vec_env


def test_probe_contacts_predicts_what_step_reports() -> None:
    # blind pedestrians and the rigid handler: the only thing the probe does not predict is the give-way
    # reaction (a following handler is foretold where it would settle, not where its walk takes it)
    env = make_vec_env(6, seed=11, obs_size_px=40, pedestrian_avoidance=None, autoreset=False,
                       handler_model="rigid")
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


def test_expert_drives_far_better_than_walking_straight() -> None:
    # evaluate() hands the expert its env (attach); the same episodes for both
    straight = evaluate(ZeroPolicy(), num_episodes=10, seed=5, obs_size_px=40)
    expert = evaluate(PrivilegedExpert(), num_episodes=10, seed=5, obs_size_px=40)
    assert expert.success_rate >= max(0.8, straight.success_rate + 0.3)
    assert expert.mean_forward_mps >= 0.7


def test_expert_acts_in_the_action_box_and_needs_an_env() -> None:
    env = make_vec_env(3, seed=1, obs_size_px=40)
    env.reset()
    first = PrivilegedExpert(env).act()
    assert first.shape == (3, 3) and first.dtype == np.float32 and (np.abs(first) <= 1.0).all()
    with pytest.raises(RuntimeError, match="attach"):
        PrivilegedExpert().act()


def test_expert_config_is_checked() -> None:
    with pytest.raises(ValueError, match="hold_steps"):
        ExpertConfig(horizon_steps=4, hold_steps=5)
    with pytest.raises(ValueError, match="yaw_actions"):
        ExpertConfig(yaw_actions=(0.0, 1.5))
    small = ExpertConfig(forward_actions=(0.0,), lateral_actions=(0.0, 1.0), yaw_actions=(0.0,))
    assert small.candidates().shape == (2, 3)
