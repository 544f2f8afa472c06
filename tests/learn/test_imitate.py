"""DAgger from the BEV planner or the privileged expert: a real run that the PPO trainer and the exporter accept."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from milo.learn.config import ImitationConfig
from milo.learn.imitate import _Dataset, cosine_lr, discounted_returns, imitate, mirror_frames
from milo.learn.train import CheckpointError, export_checkpoint, read_checkpoint, train
from milo.nav.mpc import BevMPCConfig
from milo.nav.policy import load_policy

from .conftest import tiny

TINY_IMITATION = ImitationConfig(rounds=3, steps_per_round=6, updates_per_round=30, batch_size=16)


@pytest.fixture(scope="module")
def imitation_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("imitate") / "run"
    imitate(tiny(num_envs=3), TINY_IMITATION, run_dir, progress=False)
    return run_dir


def test_run_writes_one_checkpoint_per_round_and_metrics(imitation_run: Path) -> None:
    assert sorted(p.name for p in imitation_run.glob("model_*.pt")) == ["model_0.pt", "model_1.pt", "model_2.pt"]
    rows = [json.loads(line) for line in (imitation_run / "imitation.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [0, 1, 2]
    assert [r["expert_share"] for r in rows] == [1.0, 0.5, 0.25]
    assert [r["frames"] for r in rows] == [18, 36, 54]
    assert all(r["student_regret_mean"] is None for r in rows)  # regret_weight 0: not computed
    assert json.loads((imitation_run / "imitation.json").read_text())["rounds"] == 3
    infos = read_checkpoint(imitation_run / "model_2.pt")["infos"]
    assert infos["imitation_round"] == 2 and infos["wall_s"] > 0


def test_student_learns_the_teachers_actions(imitation_run: Path, tmp_path: Path) -> None:
    from milo.learn.train import _make_runner, policy_from_checkpoint
    from milo.nav.mpc import SimBevMPC

    rows = [json.loads(line) for line in (imitation_run / "imitation.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["actor_mse"]) and np.isfinite(r["critic_mse"]) for r in rows)
    config = tiny(num_envs=3)
    one = ImitationConfig(rounds=1, steps_per_round=20, updates_per_round=200, batch_size=32)
    imitate(config, one, tmp_path / "one", progress=False)
    # round 0 is driven by the teacher (the default, the BEV planner) alone: replay it to get the
    # student's training data back
    env = _make_runner(config, None, env_seed=config.seed).env.env
    obs, _ = env.reset()
    teacher = SimBevMPC(env, one.mpc)
    frames, labels = [], []
    for _ in range(one.steps_per_round):
        frames.append(obs.copy())
        labels.append(teacher.act(obs))
        obs, *_ = env.step(labels[-1])
    x = torch.from_numpy(np.concatenate(frames)).float() / 255.0
    y = np.concatenate(labels)
    student, _, _ = policy_from_checkpoint(tmp_path / "one" / "model_0.pt")
    with torch.no_grad():
        error = float(((student.forward_coarse(x).numpy() - y) ** 2).mean())
    assert (y ** 2).mean() > 0.01  # the teacher did more than walk straight
    assert error < 0.3 * float((y ** 2).mean())  # far better than a network that outputs 0


def test_teacher_labels_from_the_finer_render(tmp_path: Path) -> None:
    from milo.learn.train import policy_from_checkpoint, training_env
    from milo.nav.mpc import SimBevMPC

    config = tiny(num_envs=3)
    one = ImitationConfig(rounds=1, steps_per_round=20, updates_per_round=200, batch_size=32,
                          teacher_obs_size_px=200)
    imitate(config, one, tmp_path / "fine", progress=False)
    # replay round 0 (the teacher drives alone) at 200 px; the student saw the block centres
    env = training_env(config, config.seed, 200)
    obs, _ = env.reset()
    teacher = SimBevMPC(env, one.mpc)
    fine, coarse, centres = [], [], []
    for _ in range(one.steps_per_round):
        centres.append(np.ascontiguousarray(obs[:, :, 2::5, 2::5]))
        fine.append(teacher.act(obs))
        coarse.append(teacher.act(centres[-1]))  # what the 40 px teacher would have said
        obs, *_ = env.step(fine[-1])
    y_fine, y_coarse = np.concatenate(fine), np.concatenate(coarse)
    assert ((y_fine - y_coarse) ** 2).mean() > 0.002  # the two resolutions label differently
    student, _, _ = policy_from_checkpoint(tmp_path / "fine" / "model_0.pt")
    with torch.no_grad():
        out = student.forward_coarse(torch.from_numpy(np.concatenate(centres)).float() / 255.0).numpy()
    assert ((out - y_fine) ** 2).mean() < ((out - y_coarse) ** 2).mean()  # it learned the fine labels
    with pytest.raises(ValueError, match="odd multiple of obs_size_px 40"):
        imitate(config, dataclasses.replace(one, teacher_obs_size_px=80), tmp_path / "even", progress=False)
    assert not (tmp_path / "even").exists()  # refused before anything is written


def test_checkpoint_exports_and_ppo_fine_tunes_it(imitation_run: Path, tmp_path: Path) -> None:
    pt, onnx_path = export_checkpoint(imitation_run / "model_2.pt", tmp_path / "student")
    policy = load_policy(pt)
    act = policy.act(np.zeros((2, 9, 200, 200), dtype=np.uint8))
    assert act.shape == (2, 3) and (np.abs(act) <= 1.0).all() and onnx_path.is_file()
    result = train(tiny(num_envs=3, max_iterations=4, init_from=str(imitation_run / "model_2.pt")),
                   tmp_path / "ppo", progress=False)
    assert result.checkpoint.name == "model_3.pt"


def test_privileged_teacher_labels_from_the_simulator_state(tmp_path: Path) -> None:
    from milo.learn.expert import PrivilegedExpert
    from milo.learn.train import _make_runner

    config = tiny(num_envs=2)
    imitate(config, ImitationConfig(teacher="privileged", rounds=1, steps_per_round=4, updates_per_round=2,
                                    batch_size=4), tmp_path / "priv", progress=False)
    assert json.loads((tmp_path / "priv" / "imitation.json").read_text())["teacher"] == "privileged"
    env = _make_runner(config, None, env_seed=config.seed).env.env
    env.reset()
    np.testing.assert_array_equal(PrivilegedExpert(env).act(), PrivilegedExpert(env).act(None))


def test_time_budget_and_pretrained_encoder_count_in_the_runs_wall_time(tmp_path: Path) -> None:
    from milo.learn.config import EncoderPretrainConfig
    from milo.learn.pretrain import pretrain_encoder

    enc = pretrain_encoder(tiny(), EncoderPretrainConfig(num_envs=2, steps_per_env=4, heldout_envs=2, updates=2,
                                                          batch_size=4), tmp_path / "enc.pt", progress=False)
    annealed = dataclasses.replace(TINY_IMITATION, final_lr_ratio=0.5)
    with pytest.warns(UserWarning, match=r"after 1 of 3 rounds, with the learning rate at 1.00 of its start"):
        result = imitate(tiny(num_envs=2, init_encoder=str(enc.path), time_budget_s=1e-3), annealed,
                         tmp_path / "run", progress=False)
    assert result.iterations == 1 and sorted(p.name for p in (tmp_path / "run").glob("model_*.pt")) == ["model_0.pt"]
    row = json.loads((tmp_path / "run" / "imitation.jsonl").read_text())
    assert row["wall_s"] >= enc.wall_s and result.wall_s == row["wall_s"]
    assert read_checkpoint(result.checkpoint)["infos"]["wall_s"] >= enc.wall_s
    with pytest.raises(CheckpointError, match="encoder file not found"):
        imitate(tiny(num_envs=2, init_encoder=str(tmp_path / "none.pt")), TINY_IMITATION, tmp_path / "r2",
                progress=False)


def test_critic_weight_zero_fits_the_actor_alone(tmp_path: Path) -> None:
    from milo.learn.train import _make_runner

    config = tiny(num_envs=2)
    torch.manual_seed(config.seed)  # as imitate does: the run's initial weights
    fresh = _make_runner(config, None, env_seed=config.seed).alg
    imitate(config, ImitationConfig(rounds=1, steps_per_round=4, updates_per_round=5, batch_size=4,
                                    critic_weight=0.0), tmp_path / "a", progress=False)
    row = json.loads((tmp_path / "a" / "imitation.jsonl").read_text())
    assert row["critic_mse"] is None and np.isfinite(row["actor_mse"])
    saved = read_checkpoint(tmp_path / "a" / "model_0.pt")
    for name, value in fresh.critic.state_dict().items():
        assert torch.equal(saved["critic_state_dict"][name], value), name
    assert any(not torch.equal(saved["actor_state_dict"][k], v) for k, v in fresh.actor.state_dict().items())


def test_mirrored_frames_carry_the_teachers_mirrored_labels() -> None:
    """Mirror augmentation is only right if the mirrored label is what the teacher does in the mirrored
    state: the BEV planner on real simulator frames, handle offset and last command mirrored too."""
    from milo.nav.mpc import BevMPC
    from milo.sim.env import make_vec_env

    env = make_vec_env(16, seed=9, obs_size_px=40)
    obs, _ = env.reset()
    planner = BevMPC()
    for _ in range(15):
        obs, *_ = env.step(planner.act(obs, env.speed_mps, env.handler_body, env.prev_actions))
    labels = planner.act(obs, env.speed_mps, env.handler_body, env.prev_actions)
    m_obs, m_labels = mirror_frames(obs, labels)
    flip = np.array([1.0, -1.0, -1.0], dtype=np.float32)
    again = planner.act(np.ascontiguousarray(m_obs), env.speed_mps, env.handler_body * flip[:2],
                        env.prev_actions * flip)
    # exact in most states; the rest differ where a rollout point lies on a pixel edge (the
    # planner reads the pixel right of its centre line): on 2,560 states 85 % exact, squared
    # difference 0.0024, against a label power of 0.107
    diff = ((again - m_labels) ** 2).mean(axis=1)
    assert (diff < 1e-6).mean() >= 0.6, diff
    assert diff.mean() < 0.1 * (labels**2).mean(), diff
    assert not np.allclose(labels[:, 1:], 0.0)  # the frames include turns, so the check can fail


def test_dataset_mirrors_half_of_a_batch() -> None:
    data = _Dataset(8)
    obs = np.arange(8 * 9 * 4 * 4, dtype=np.uint8).reshape(8, 9, 4, 4)
    actions = np.tile(np.array([[0.5, 0.25, -0.75]], dtype=np.float32), (8, 1))
    data.add(obs, actions, np.zeros(8, dtype=np.float32), np.ones(8, dtype=np.float32))
    got_obs, got_actions, _, _ = data.sample(np.random.default_rng(0), 400, mirror=True)
    flipped = got_actions[:, 1] < 0
    assert 0.4 < flipped.mean() < 0.6
    np.testing.assert_array_equal(got_actions[flipped], [[0.5, -0.25, 0.75]] * int(flipped.sum()))
    originals = {o.tobytes() for o in obs}
    assert all(o[..., ::-1].tobytes() in originals for o in got_obs[flipped])
    assert all(o.tobytes() in originals for o in got_obs[~flipped])
    plain_obs, plain_actions, _, _ = data.sample(np.random.default_rng(0), 50)
    assert (plain_actions == actions[0]).all() and all(o.tobytes() in originals for o in plain_obs)


def test_regret_weights_pull_the_fit_towards_the_heavy_frames() -> None:
    """Two labels for one and the same frame: the plain fit lands between them, the weighted fit
    (5 : 1) on the heavy one's side, towards the weighted mean (5 x 0.5 - 0.5) / 6 = 0.33."""
    from milo.learn.imitate import _fit
    from milo.learn.rsl_env import bev_observations
    from milo.learn.train import actor_model

    torch.manual_seed(0)
    config = tiny()
    obs = np.full((2, 9, 40, 40), 128, dtype=np.uint8)
    actions = np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]], dtype=np.float32)
    fitted = []
    for weights in ([1.0, 1.0], [5.0, 1.0]):
        actor = actor_model(config, 3)
        data = _Dataset(2)
        data.add(obs, actions, np.zeros(2, dtype=np.float32), np.array(weights, dtype=np.float32))
        cfg = ImitationConfig(updates_per_round=300, batch_size=8, critic_weight=0.0)
        row = _fit(actor, actor, torch.optim.Adam(actor.parameters(), lr=3e-3), data, cfg, np.random.default_rng(0))
        with torch.no_grad():
            fitted.append(float(actor(bev_observations(obs[:1]))[0, 0]))
        assert row["actor_mse"] > 0.05  # unweighted, over 3 dims: 0.25 / 3 at the plain fit's 0
    assert abs(fitted[0]) < 0.1
    assert 0.15 < fitted[1] < 0.45


def test_regret_weighted_run_logs_the_students_regret_and_weighs_its_frames(tmp_path: Path) -> None:
    cfg = ImitationConfig(rounds=2, steps_per_round=20, updates_per_round=2, batch_size=4, regret_weight=0.05)
    imitate(tiny(num_envs=4), cfg, tmp_path / "r", progress=False)
    rows = [json.loads(line) for line in (tmp_path / "r" / "imitation.jsonl").read_text().splitlines()]
    # an untrained student drives into things the planner avoids
    assert all(r["student_regret_mean"] > 0 for r in rows)
    assert any(r["student_regret_over_50"] > 0 for r in rows)
    assert json.loads((tmp_path / "r" / "imitation.json").read_text())["regret_weight"] == 0.05


def test_learning_rate_falls_on_a_cosine_and_is_logged(tmp_path: Path) -> None:
    cfg = ImitationConfig(rounds=3, steps_per_round=3, updates_per_round=2, batch_size=4, final_lr_ratio=0.1,
                          mirror=True)
    assert [cosine_lr(cfg, r) for r in range(3)] == pytest.approx([1e-3, 5.5e-4, 1e-4])
    assert cosine_lr(ImitationConfig(), 30) == ImitationConfig().learning_rate  # ratio 1: constant
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        imitate(tiny(num_envs=2), cfg, tmp_path / "r", progress=False)
    assert not [w for w in caught if "time budget" in str(w.message)]  # all rounds ran: nothing to warn of
    rows = [json.loads(line) for line in (tmp_path / "r" / "imitation.jsonl").read_text().splitlines()]
    assert [r["lr"] for r in rows] == pytest.approx([1e-3, 5.5e-4, 1e-4])


def test_cli_imitation_flags_reach_the_config() -> None:
    from milo.cli import build_parser
    from milo.learn.cli import _imitation_config

    args = build_parser().parse_args(["train", "--imitate", "--imitation-mirror", "--imitation-final-lr-ratio",
                                      "0.2", "--imitation-rounds", "7"])
    cfg = _imitation_config(args)
    assert cfg.mirror and cfg.final_lr_ratio == 0.2 and cfg.rounds == 7
    assert not _imitation_config(build_parser().parse_args(["train", "--imitate"])).mirror
    teacher = _imitation_config(build_parser().parse_args(
        ["train", "--imitate", "--imitation-mpc-change-cost", "0", "--imitation-mpc-horizon-steps", "16",
         "--imitation-mpc-lateral-actions", "-1", "0", "1"])).mpc
    assert (teacher.change_cost, teacher.horizon_steps, teacher.hold_steps) == (0.0, 16, BevMPCConfig().hold_steps)
    assert teacher.lateral_actions == (-1.0, 0.0, 1.0) and len(teacher.candidates()) == 3 * 3 * 5
    assert _imitation_config(build_parser().parse_args(["train", "--imitate"])).mpc == BevMPCConfig()
    with pytest.raises(ValueError, match="hold_steps <= horizon_steps"):
        _imitation_config(build_parser().parse_args(["train", "--imitate", "--imitation-mpc-horizon-steps", "2"]))


def test_refusals(imitation_run: Path) -> None:
    with pytest.raises(CheckpointError, match="already holds checkpoints"):
        imitate(tiny(num_envs=3), TINY_IMITATION, imitation_run, progress=False)
    with pytest.raises(ValueError, match="rounds must be at least 1"):
        ImitationConfig(rounds=0)
    with pytest.raises(ValueError, match="expert_share_decay"):
        ImitationConfig(expert_share_decay=1.5)
    with pytest.raises(ValueError, match="critic_weight must be >= 0"):
        ImitationConfig(critic_weight=-1.0)
    with pytest.raises(ValueError, match="final_lr_ratio must be in"):
        ImitationConfig(final_lr_ratio=0.0)
    with pytest.raises(ValueError, match="teacher must be one of"):
        ImitationConfig(teacher="oracle")
    with pytest.raises(ValueError, match="regret_weight >= 0"):
        ImitationConfig(regret_weight=-0.1)
    with pytest.raises(ValueError, match="regret_weight needs the 'bev_mpc' teacher"):
        ImitationConfig(regret_weight=0.1, teacher="privileged")


def test_cli_imitate_refuses_resume(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from milo.cli import build_parser

    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["train", "--imitate", "--resume", "--run-dir", str(tmp_path / "x")])
    assert exit_.value.code == 2
    assert "argument --resume: not allowed with argument --imitate" in capsys.readouterr().err


def test_discounted_returns_cut_at_episode_ends() -> None:
    rewards = np.array([[1.0], [1.0], [1.0]], dtype=np.float32)
    dones = np.array([[0.0], [1.0], [0.0]], dtype=np.float32)
    out = discounted_returns(rewards, dones, np.array([10.0]), gamma=0.5)
    np.testing.assert_allclose(out[:, 0], [1.5, 1.0, 6.0])


def test_quality_curve_of_an_imitation_run(imitation_run: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    from milo.cli import main

    png = tmp_path / "curve.png"
    assert main(["train", "--run-dir", str(imitation_run), "--quality-curve", str(png),
                 "--curve-episodes", "2", "--curve-every", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["it"] for r in rows] == [0, 1, 2]
    steps = TINY_IMITATION.steps_per_round * 3  # rounds x steps per round x 3 envs
    assert [r["env_steps"] for r in rows] == [steps, 2 * steps, 3 * steps]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_validate_names_the_best_checkpoint_on_the_validation_seeds(imitation_run: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from milo.cli import main
    from milo.learn.curve import CoarseActor, validate
    from milo.learn.evaluate import HELDOUT_SEED, VALIDATION_SEEDS, evaluate
    from milo.learn.train import policy_from_checkpoint

    ckpts = [str(imitation_run / f"model_{r}.pt") for r in (0, 2)]
    assert main(["train", "--validate", *ckpts, "--eval-episodes", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["checkpoints"]
    assert [r["checkpoint"] for r in rows] == ckpts
    for r in rows:
        assert set(r["per_seed"]) == {str(s) for s in VALIDATION_SEEDS} and r["episodes"] == 2 * len(VALIDATION_SEEDS)
        assert r["success_rate"] == pytest.approx(np.mean([v["success_rate"] for v in r["per_seed"].values()]))
    assert out["best"] == max(rows, key=lambda r: r["success_rate"])["checkpoint"]
    policy, config, _ = policy_from_checkpoint(ckpts[1])
    direct = evaluate(CoarseActor(policy), num_episodes=2, seed=VALIDATION_SEEDS[0], obs_size_px=config.obs_size_px)
    assert rows[1]["per_seed"][str(VALIDATION_SEEDS[0])]["mean_forward_mps"] == pytest.approx(direct.mean_forward_mps)
    with pytest.raises(ValueError, match="held-out seed"):
        validate([Path(ckpts[0])], num_episodes=1, seeds=(HELDOUT_SEED,))
    assert main(["train", "--validate", str(imitation_run / "model_9.pt")]) == 2
    assert "model_9.pt" in capsys.readouterr().err
