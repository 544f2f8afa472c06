"""The rsl-rl VecEnv adapter under rsl-rl's real OnPolicyRunner."""

from __future__ import annotations

import pytest
import torch

from milo.learn.rsl_env import OBS_GROUP, RslGuideDogEnv
from milo.sim import make_vec_env

CNN = {"output_channels": [8, 8], "kernel_size": [8, 4], "stride": [4, 2], "activation": "elu"}


def _cfg() -> dict:
    return {
        "num_steps_per_env": 4, "save_interval": 10, "obs_groups": {"actor": [OBS_GROUP], "critic": [OBS_GROUP]},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 1},
        "actor": {"class_name": "CNNModel", "hidden_dims": [16], "cnn_cfg": CNN,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0}},
        "critic": {"class_name": "CNNModel", "hidden_dims": [16], "cnn_cfg": CNN},
    }


def test_real_on_policy_runner_trains_on_the_adapter():
    from rsl_rl.runners import OnPolicyRunner

    env = RslGuideDogEnv(make_vec_env(4, seed=0, obs_size_px=40))
    runner = OnPolicyRunner(env, _cfg(), log_dir=None, device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(2, init_at_random_ep_len=True)
    after = list(runner.alg.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_observations_rewards_dones_and_timeouts():
    env = RslGuideDogEnv(make_vec_env(2, seed=0, obs_size_px=40))
    obs = env.get_observations()
    assert obs[OBS_GROUP].shape == (2, 9, 40, 40) and obs[OBS_GROUP].dtype == torch.float32
    assert float(obs[OBS_GROUP].min()) >= 0.0 and float(obs[OBS_GROUP].max()) <= 1.0
    env.episode_length_buf = torch.tensor([98, 0])
    for _k in range(2):
        obs, reward, dones, extras = env.step(torch.full((2, 3), 5.0))  # clipped to the action box
        assert reward.shape == (2,)
        assert set(extras) >= {"time_outs", "log"}
        assert any(key.startswith("/reward/") for key in extras["log"])
    assert bool(dones[0]) and bool(extras["time_outs"][0]) and not bool(dones[1])
    assert int(env.episode_length_buf[0]) == 0 and int(env.episode_length_buf[1]) == 2


def test_needs_autoreset():
    with pytest.raises(ValueError, match="autoreset"):
        RslGuideDogEnv(make_vec_env(1, autoreset=False))
