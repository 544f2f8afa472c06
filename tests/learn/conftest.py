"""Shared fixtures: one tiny real training run (rsl-rl's OnPolicyRunner, no mocks) per session."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from milo.learn.config import TrainConfig

TINY = TrainConfig(num_envs=2, num_steps_per_env=4, obs_size_px=40, max_iterations=2, num_learning_epochs=1,
                   num_mini_batches=2, actor_hidden_dims=(16,), critic_hidden_dims=(16,), num_threads=1,
                   checkpoint_interval_iters=1, figure_interval_iters=1)
"""Smallest config that still runs every part of a real training loop."""


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 2-iteration run directory (checkpoints, metrics, figure, TensorBoard)."""
    from milo.learn.train import train

    run_dir = tmp_path_factory.mktemp("learn") / "tiny"
    train(TINY, run_dir, progress=False)
    return run_dir


@pytest.fixture(scope="session")
def tiny_export(tiny_run: Path) -> tuple[Path, Path]:
    """(TorchScript, ONNX) exported from the tiny run's last checkpoint."""
    from milo.learn.train import export_checkpoint, latest_checkpoint

    ckpt = latest_checkpoint(tiny_run)
    assert ckpt is not None
    return export_checkpoint(ckpt, tiny_run / "policy")


def tiny(**changes: object) -> TrainConfig:
    return dataclasses.replace(TINY, **changes)  # type: ignore[arg-type]
