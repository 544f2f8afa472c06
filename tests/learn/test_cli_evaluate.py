"""``milo train`` flags and the held-out evaluation on a tiny number of episodes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from milo.cli import main
from milo.learn.evaluate import ZeroPolicy, evaluate
from milo.nav.policy import load_policy
from milo.sim.rewards import COLLISION_TERMS


def test_cli_export_only_and_resume_refusal(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    ckpt = tiny_run / "model_1.pt"
    assert main(["train", "--export-only", str(ckpt), "--out", str(tmp_path / "p")]) == 0
    assert json.loads(capsys.readouterr().out)["onnx"].endswith("p.onnx")
    load_policy(tmp_path / "p.pt")
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    before = (run / "model_1.pt").read_bytes()
    assert main(["train", "--run-dir", str(run), "--resume", "--num-envs", "4", "--no-progress"]) == 2
    assert "changed config" in capsys.readouterr().err
    assert (run / "model_1.pt").read_bytes() == before


def test_evaluate_counts_every_episode_once(tiny_export: tuple[Path, Path]) -> None:
    result = evaluate(load_policy(tiny_export[0]), num_episodes=5, num_envs=3, obs_size_px=200)
    assert result.episodes == 5
    assert set(result.collision_rates) == set(COLLISION_TERMS)
    assert 0.0 <= result.success_rate <= 1.0
    assert result.success_incl_handler_offroad_rate <= result.success_rate
    assert 0.4 - 1e-6 <= result.mean_forward_mps <= 1.4 + 1e-6


def test_evaluate_is_deterministic_for_a_seed() -> None:
    a = evaluate(ZeroPolicy(), num_episodes=4, num_envs=2, obs_size_px=20, seed=7)
    b = evaluate(ZeroPolicy(), num_episodes=4, num_envs=2, obs_size_px=20, seed=7)
    assert a == b
    assert np.isclose(a.mean_forward_mps, 0.9)
