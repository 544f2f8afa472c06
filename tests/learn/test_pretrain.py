"""Encoder pretraining: look-ahead labels from the simulator's kernel, a real fit, loading into a real run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from milo.geometry import integrate_twist
from milo.learn.config import EncoderPretrainConfig, TrainConfig
from milo.learn.pretrain import ENCODER_PREFIX, auc, load_encoder, pretrain_encoder
from milo.learn.train import CheckpointError, _make_runner, read_checkpoint, train
from milo.sim.env import make_vec_env
from milo.sim.rewards import SERIOUS_COLLISIONS

from .conftest import TINY, tiny

SMALL = EncoderPretrainConfig(num_envs=3, steps_per_env=6, heldout_envs=2, updates=3, batch_size=8)


@pytest.fixture(scope="module")
def encoder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return pretrain_encoder(TINY, SMALL, tmp_path_factory.mktemp("enc") / "encoder.pt", progress=False).path


def test_look_ahead_poses_are_straight_on_and_stepped_aside_in_the_body_frame() -> None:
    env = make_vec_env(8, seed=4, obs_size_px=40, pedestrian_avoidance=None, autoreset=False)
    env.reset()
    for _ in range(12):
        env.step(np.zeros((8, 3), np.float32))
    speed = np.full(8, 0.9)
    horizons, laterals = (0.5, 1.5), (-0.4, 0.0, 0.4)
    got = env.look_ahead_contacts(speed, horizons, laterals)
    assert got.shape == (8, 2, 3) and got.dtype == bool
    for i, h in enumerate(horizons):
        for j, lat in enumerate(laterals):
            # a constant body twist with no yaw for h seconds moves (0.9 h, lat) in the body frame
            pose = integrate_twist(env.poses, np.tile([0.9, lat / h, 0.0], (8, 1)), h)
            flags, _ = env.probe_contacts(pose[:, None], np.array([h]))
            np.testing.assert_array_equal(got[:, i, j], flags[:, 0][:, list(SERIOUS_COLLISIONS)].any(axis=1))


def test_pretraining_writes_an_encoder_that_starts_a_runs_actor_and_critic(encoder: Path) -> None:
    data = torch.load(encoder, weights_only=False)
    assert data["train_config"] == {"obs_size_px": 40, "cnn_padding": "none", "viewport_m": 4.0}
    assert len(data["heldout_auc"]) == 9 and data["frames"] == SMALL.num_envs * SMALL.steps_per_env
    weights = data["encoder_state_dict"]
    assert weights and all(k.startswith(ENCODER_PREFIX) for k in weights)
    runner = _make_runner(TINY, None, env_seed=0)
    assert load_encoder(runner, encoder, TINY) == pytest.approx(data["wall_s"])
    for model in (runner.alg.actor, runner.alg.critic):
        own = model.state_dict()
        assert all(torch.equal(own[k], v) for k, v in weights.items())


def test_a_run_from_an_encoder_counts_its_pretraining_time(encoder: Path, tmp_path: Path) -> None:
    result = train(tiny(init_encoder=str(encoder), max_iterations=1), tmp_path / "run", progress=False)
    wall = torch.load(encoder, weights_only=False)["wall_s"]
    assert result.wall_s >= wall
    assert read_checkpoint(result.checkpoint)["infos"]["wall_s"] >= wall
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["wall_s"] >= wall


def test_a_mismatched_or_corrupt_encoder_is_refused(encoder: Path, tmp_path: Path) -> None:
    other = pretrain_encoder(tiny(obs_size_px=50), SMALL, tmp_path / "enc50.pt", progress=False).path
    with pytest.raises(CheckpointError, match=r"pretrained for .*obs_size_px.*50.*this run needs"):
        train(tiny(init_encoder=str(other)), tmp_path / "a", progress=False)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="not a readable encoder file"):
        train(tiny(init_encoder=str(bad)), tmp_path / "b", progress=False)
    with pytest.raises(CheckpointError, match="encoder file not found"):
        train(tiny(init_encoder=str(tmp_path / "missing.pt")), tmp_path / "c", progress=False)
    with pytest.raises(ValueError, match="init_encoder and init_from"):
        TrainConfig(init_encoder=str(encoder), init_from="runs/x/model_1.pt")
    with pytest.raises(ValueError, match="updates"):
        EncoderPretrainConfig(updates=0)


def test_auc_ranks_contact_frames_above_clear_ones() -> None:
    labels = np.array([0, 0, 1, 1, 0, 1], dtype=float)
    assert auc(labels + 0.1 * np.arange(6), labels) == 1.0
    assert auc(-labels, labels) == 0.0
    assert auc(np.array([0.3, 0.1, 0.2, 0.4]), np.array([0, 1, 0, 1.0])) == 0.5
    assert np.isnan(auc(np.arange(3.0), np.zeros(3)))
