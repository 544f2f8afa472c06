"""A real rsl-rl training loop on a tiny env: checkpoints, resume, refusals, reproducibility."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from milo.learn.train import CheckpointError, checkpoint_config, latest_checkpoint, read_checkpoint, train

from .conftest import TINY, tiny


def test_run_writes_checkpoints_metrics_figure_and_tensorboard(tiny_run: Path) -> None:
    assert latest_checkpoint(tiny_run).name == "model_1.pt"
    assert checkpoint_config(latest_checkpoint(tiny_run)) == TINY
    rows = [json.loads(line) for line in (tiny_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["it"] for r in rows] == [0, 1]
    assert rows[-1]["env_steps"] == 2 * TINY.num_envs * TINY.num_steps_per_env
    for key in ("update_s", "rollout_s", "sim_s", "reward/vel", "collision/wall_handler", "learning_rate"):
        assert key in rows[-1]
    assert (tiny_run / "training.png").stat().st_size > 1000
    assert list(tiny_run.glob("events.out.tfevents.*"))
    assert not list(tiny_run.glob("*.tmp"))


def test_resume_continues_and_refuses_a_changed_config(tiny_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    with pytest.raises(CheckpointError, match=r"changed config.*num_envs: 2 -> 3"):
        train(tiny(num_envs=3, max_iterations=3), run, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="already holds checkpoints"):
        train(tiny(max_iterations=3), run, progress=False)
    result = train(tiny(max_iterations=3), run, resume=True, progress=False)
    assert result.checkpoint.name == "model_2.pt"
    assert read_checkpoint(result.checkpoint)["iter"] == 2
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["it"] for r in rows] == [0, 1, 2]


def test_missing_or_corrupt_checkpoint_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="nothing to resume"):
        train(TINY, tmp_path / "empty", resume=True, progress=False)
    with pytest.raises(CheckpointError, match="not found"):
        read_checkpoint(tmp_path / "model_0.pt")
    bad = tmp_path / "model_0.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        read_checkpoint(bad)


def test_same_seed_same_run(tiny_run: Path, tmp_path: Path) -> None:
    again = train(TINY, tmp_path / "again", progress=False)
    a = read_checkpoint(latest_checkpoint(tiny_run))["actor_state_dict"]
    b = read_checkpoint(again.checkpoint)["actor_state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_time_budget_stops_early_with_a_final_checkpoint(tmp_path: Path) -> None:
    result = train(tiny(max_iterations=50, checkpoint_interval_iters=100, time_budget_s=1e-3), tmp_path / "b",
                   progress=False)
    assert result.iterations == 1
    assert result.checkpoint.name == "model_0.pt"
    assert read_checkpoint(result.checkpoint)["iter"] == 0


def test_init_from_continues_another_runs_networks_under_a_changed_config(tiny_run: Path, tmp_path: Path) -> None:
    from milo.learn.curve import run_checkpoints

    parent = tiny_run / "model_1.pt"
    parent_wall = read_checkpoint(parent)["infos"]["wall_s"]
    result = train(tiny(gamma=0.95, max_iterations=3, init_from=str(parent)), tmp_path / "child", progress=False)
    assert result.checkpoint.name == "model_2.pt"
    assert result.wall_s >= parent_wall
    rows = [json.loads(line) for line in (tmp_path / "child" / "metrics.jsonl").read_text().splitlines()]
    assert [r["it"] for r in rows] == [0, 1, 2]  # the parent's history, then this run's
    assert checkpoint_config(result.checkpoint).gamma == 0.95
    assert [it for it, _ in run_checkpoints(tmp_path / "child")] == [0, 1, 2]
    with pytest.raises(CheckpointError, match=r"same networks.*actor_hidden_dims"):
        train(tiny(actor_hidden_dims=(8,), init_from=str(parent), max_iterations=3), tmp_path / "bad", progress=False)


def test_linear_schedule_reaches_the_optimizer_and_survives_resume(tmp_path: Path) -> None:
    config = tiny(schedule="linear", learning_rate=4e-4, max_iterations=2)
    train(config, tmp_path / "lin", progress=False)
    train(dataclasses.replace(config, max_iterations=4), tmp_path / "lin", resume=True, progress=False)
    rows = [json.loads(line) for line in (tmp_path / "lin" / "metrics.jsonl").read_text().splitlines()]
    # iterations 0-1 under max_iterations 2; the resumed 2-3 under 4, from where that line stands
    assert [r["learning_rate"] for r in rows] == pytest.approx([4e-4, 2e-4, 2e-4, 1e-4])
    optimizer = read_checkpoint(tmp_path / "lin" / "model_3.pt")["optimizer_state_dict"]
    assert optimizer["param_groups"][0]["lr"] == 0.0


def test_training_episodes_are_as_long_as_the_config_says() -> None:
    from milo.learn.train import training_env

    env = training_env(tiny(num_envs=3, episode_steps=5, terminate_on_collision=False), env_seed=0)
    env.reset()
    ends = []
    for _ in range(10):
        _, _, terminated, truncated, _ = env.step(np.zeros((3, 3), dtype=np.float32))
        ends.append(truncated & ~terminated)
    assert np.array(ends).nonzero()[0].tolist() == [4, 4, 4, 9, 9, 9]  # steps 5 and 10, every env
    with pytest.raises(ValueError, match="episode_steps must be at least 1"):
        tiny(episode_steps=0)
