"""TrainConfig: paper defaults, validation, the rsl-rl dict, and the resume comparison."""

from __future__ import annotations

import dataclasses

import pytest

from milo.learn.config import CNN_TABLE, TrainConfig


def test_defaults_are_the_papers_ppo_table_but_the_documented_discount_and_epochs() -> None:
    c = TrainConfig()
    assert (c.clip_param, c.num_mini_batches, c.learning_rate) == (0.2, 4, 3e-4)
    assert c.num_learning_epochs == 3  # paper 5; see the field's docstring
    assert (c.lam, c.entropy_coef, c.desired_kl, c.max_grad_norm) == (0.95, 0.01, 0.01, 1.0)
    assert c.gamma == 0.95  # paper 0.99; see the field's docstring
    assert c.num_steps_per_env == 64
    assert CNN_TABLE == {"output_channels": [32, 64, 64], "kernel_size": [8, 4, 3], "stride": [4, 2, 1],
                         "activation": "elu"}


def test_rsl_rl_cfg_is_a_fresh_copy_each_time() -> None:
    c = TrainConfig()
    a = c.rsl_rl_cfg()
    a["algorithm"].pop("learning_rate")
    a["actor"]["cnn_cfg"]["output_channels"].append(1)
    assert c.rsl_rl_cfg()["algorithm"]["learning_rate"] == 3e-4
    assert CNN_TABLE["output_channels"] == [32, 64, 64]


def test_round_trip_and_differences() -> None:
    c = TrainConfig(seed=3, actor_hidden_dims=(64, 64))
    assert TrainConfig.from_dict(c.to_dict()) == c
    assert c.differences(dataclasses.replace(c, max_iterations=9)) == []
    assert c.differences(dataclasses.replace(c, seed=4)) == ["seed: 3 -> 4"]
    with pytest.raises(ValueError, match="unknown TrainConfig fields"):
        TrainConfig.from_dict({"sead": 1})


@pytest.mark.parametrize("bad", [{"obs_size_px": 30}, {"obs_size_px": 25}, {"schedule": "cosine"}, {"num_envs": 0},
                                 {"cnn_padding": "same"}, {"cnn_padding": "zeros", "obs_size_px": 7},
                                 {"num_envs": 3, "num_steps_per_env": 3}, {"obstacle_count_range": (3, 1)},
                                 {"obstacle_count_range": (-1, 2)}, {"obstacle_count_range": (1, 2, 3)}])
def test_invalid_configs_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        TrainConfig(**bad)


def test_padding_keeps_a_spatial_map_at_the_training_resolution() -> None:
    from rsl_rl.modules.cnn import CNN

    def cnn(config: TrainConfig) -> CNN:
        return CNN((config.obs_size_px, config.obs_size_px), 9, **config.rsl_rl_cfg()["actor"]["cnn_cfg"])

    assert cnn(TrainConfig()).output_dim == 64  # 40 -> 9 -> 3 -> 1
    assert cnn(TrainConfig(cnn_padding="zeros")).output_dim == 64 * 5 * 5  # 40 -> 10 -> 5 -> 5
    assert TrainConfig(cnn_padding="zeros", obs_size_px=20).obs_size_px == 20  # below the unpadded minimum


def test_training_reward_overrides_reach_the_simulator() -> None:
    from milo.learn.train import training_rewards
    from milo.sim import RewardConfig

    coeffs = training_rewards(TrainConfig(reward_coeffs=("coll_off_robot=-1.5",))).coeffs
    assert coeffs["coll_off_robot"] == -1.5
    assert {k: v for k, v in coeffs.items() if k != "coll_off_robot"} == \
        {k: v for k, v in RewardConfig().coeffs.items() if k != "coll_off_robot"}
    for bad in (("coll_off=-1",), ("vel",), ("vel=fast",)):
        with pytest.raises(ValueError, match="reward_coeffs"):
            TrainConfig(reward_coeffs=bad)


def test_training_ends_episodes_at_serious_contacts_only() -> None:
    from milo.learn.train import _make_runner
    from milo.sim import COLLISION_TERMS, SERIOUS_COLLISIONS

    runner = _make_runner(TrainConfig(num_envs=2, num_steps_per_env=4, num_mini_batches=1), None, env_seed=0)
    assert set(runner.env.env.cfg.terminate_on) == {COLLISION_TERMS[k] for k in SERIOUS_COLLISIONS}
    assert not any(name.startswith("coll_off") for name in runner.env.env.cfg.terminate_on)
    off = _make_runner(TrainConfig(num_envs=2, num_steps_per_env=4, num_mini_batches=1,
                                   terminate_on_collision=False), None, env_seed=0)
    assert off.env.env.cfg.terminate_on == ()


def test_training_pedestrian_mix_reaches_the_generated_worlds() -> None:
    from milo.learn.train import _make_runner

    small = {"num_envs": 8, "num_steps_per_env": 4, "num_mini_batches": 1}
    yielding = _make_runner(TrainConfig(**small), None, env_seed=0).env.env
    blind = _make_runner(TrainConfig(**small, pedestrian_give_way_prob=0.0), None, env_seed=0).env.env
    assert yielding.ped_gives_way.any() and blind.ped_radius.any() and not blind.ped_gives_way.any()
    with pytest.raises(ValueError, match="pedestrian_give_way_prob"):
        TrainConfig(pedestrian_give_way_prob=-0.1)


def test_training_obstacle_density_reaches_the_generated_worlds() -> None:
    from milo.learn.train import _make_runner

    small = {"num_envs": 8, "num_steps_per_env": 4, "num_mini_batches": 1}
    default = _make_runner(TrainConfig(**small), None, env_seed=0).env.env
    dense = _make_runner(TrainConfig(**small, obstacle_count_range=(10, 10)), None, env_seed=0).env.env
    assert default.n_obstacles.max() <= 6
    assert dense.n_obstacles.min() >= 7  # a placement may fail near the spawn point, rarely 4 of 10
    assert dense.n_obstacles.mean() > default.n_obstacles.mean() + 4


def test_linear_schedule_falls_to_zero_at_the_last_iteration() -> None:
    config = TrainConfig(schedule="linear", learning_rate=4e-4, max_iterations=4)
    assert config.rsl_rl_cfg()["algorithm"]["schedule"] == "fixed"  # milo sets the rate, not rsl-rl
    assert [config.learning_rate_after(it) for it in range(4)] == pytest.approx([3e-4, 2e-4, 1e-4, 0.0])
