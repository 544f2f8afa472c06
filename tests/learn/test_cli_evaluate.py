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
    # held-out quality is the collision-free share; ``success_rate`` stays its old name for now
    assert a.success_rate == a.collision_free_rate == a.to_dict()["success_rate"] == a.to_dict()["collision_free_rate"]


def test_failed_episodes_name_the_same_worlds_in_a_longer_evaluation() -> None:
    # fixed order: with 5 env slots the first 5 episodes are every slot's first, in both runs
    short = evaluate(ZeroPolicy(), num_episodes=5, num_envs=5, obs_size_px=20, seed=3)
    long = evaluate(ZeroPolicy(), num_episodes=15, num_envs=5, obs_size_px=20, seed=3)
    for r in (short, long):
        assert len(r.failed_episodes) == round((1 - r.success_rate) * r.episodes)
        assert list(r.failed_episodes) == sorted(set(r.failed_episodes)) and max(r.failed_episodes) < r.episodes
    assert long.failed_episodes and short.failed_episodes == tuple(i for i in long.failed_episodes if i < 5)


def test_blind_pedestrians_are_the_harder_variant() -> None:
    give_way = evaluate(ZeroPolicy(), num_episodes=40, num_envs=20, obs_size_px=20, seed=11)
    blind = evaluate(ZeroPolicy(), num_episodes=40, num_envs=20, obs_size_px=20, seed=11, pedestrians_give_way=False)
    assert give_way.pedestrians_give_way and not blind.pedestrians_give_way
    ped = ("coll_ped_robot", "coll_ped_handler")
    assert sum(blind.collision_rates[k] for k in ped) > sum(give_way.collision_rates[k] for k in ped)
    # walls and obstacles do not depend on how pedestrians walk
    assert blind.collision_rates["coll_wall_robot"] == give_way.collision_rates["coll_wall_robot"]


def test_cli_eval_only_reports_both_pedestrian_variants(tiny_export: tuple[Path, Path],
                                                        capsys: pytest.CaptureFixture) -> None:
    assert main(["train", "--eval-only", str(tiny_export[0]), "--eval-episodes", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["give_way"]["episodes"] == 3 and out["give_way"]["pedestrians_give_way"]
    assert not out["blind_pedestrians"]["pedestrians_give_way"]


def test_cli_eval_only_expert_runs_the_privileged_planner(capsys: pytest.CaptureFixture) -> None:
    assert main(["train", "--eval-only", "expert", "--eval-episodes", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["policy"] == "expert" and out["give_way"]["episodes"] == 2
    assert out["give_way"]["mean_forward_mps"] < 0.9  # it slows down where the default walk would not


def test_cli_eval_only_mpc_runs_the_bev_planner(capsys: pytest.CaptureFixture) -> None:
    assert main(["train", "--eval-only", "mpc", "--eval-episodes", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["policy"] == "mpc" and out["blind_pedestrians"]["episodes"] == 2
    assert out["give_way"]["mean_forward_mps"] < 0.9


def test_cli_eval_only_mpc_takes_the_teacher_flags(capsys: pytest.CaptureFixture) -> None:
    from milo.nav.mpc import BevMPCConfig, SimBevMPC

    flags = ["--imitation-mpc-clearance-m", "0.6", "--imitation-mpc-clearance-cost", "8"]
    assert main(["train", "--eval-only", "mpc", "--eval-episodes", "2", *flags]) == 0
    got = json.loads(capsys.readouterr().out)["give_way"]["mean_forward_mps"]
    wide = evaluate(SimBevMPC(config=BevMPCConfig(clearance_m=0.6, clearance_cost=8.0)), num_episodes=2)
    default = evaluate(SimBevMPC(), num_episodes=2)
    assert got == pytest.approx(wide.mean_forward_mps) and got != pytest.approx(default.mean_forward_mps)
