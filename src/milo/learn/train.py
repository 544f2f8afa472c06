"""PPO training with rsl-rl's own ``OnPolicyRunner``: checkpoints, resume, live figure, export.

A run lives in one folder::

    run_dir/config.json      the TrainConfig
    run_dir/model_<it>.pt    rsl-rl checkpoints (written atomically, config embedded)
    run_dir/metrics.jsonl    one line per iteration (wall time, steps, timings, means)
    run_dir/training.png     live figure, redrawn every ``figure_interval_iters``
    run_dir/events.*         TensorBoard, written by rsl-rl's logger
    run_dir/rsl_rl.log       rsl-rl's per-iteration console report
    run_dir/policy.pt/.onnx  the exported policy at the end

Reproducibility: one seed seeds torch and the envs' worlds, so a fresh run repeats exactly on
the same machine and thread count. A resumed run restores networks, optimiser and iteration,
and reseeds the envs from (seed, iteration): it is repeatable, but not bit-identical to the
uninterrupted run (the envs' in-flight episodes are not in the checkpoint).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from milo.learn.config import TrainConfig
from milo.learn.figures import plot_training
from milo.learn.network import BevPolicy, bev_policy_from_actor, export_onnx, export_torchscript
from milo.nav.policy import PolicyMetadata, expected_metadata
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS, RewardConfig

CHECKPOINT_RE = re.compile(r"model_(\d+)\.pt$")


class _BudgetSpent(Exception):
    """Raised from the iteration callback to end ``learn`` when ``time_budget_s`` is used up."""


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or belongs to a different configuration."""


@dataclass(frozen=True, kw_only=True)
class TrainResult:
    """What a finished ``train`` call produced."""

    run_dir: Path
    checkpoint: Path
    iterations: int
    """Iterations completed in total (all resumed parts included)."""
    env_steps: int
    wall_s: float
    """Training wall time, all resumed parts included."""
    final_metrics: dict[str, Any]


def checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(iteration, path) of every ``model_<it>.pt`` in ``run_dir``, by iteration."""
    return sorted((int(m.group(1)), p) for p in Path(run_dir).glob("model_*.pt") if (m := CHECKPOINT_RE.search(p.name)))


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The highest-iteration ``model_<it>.pt`` in ``run_dir``, or None."""
    found = checkpoints(run_dir)
    return found[-1][1] if found else None


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by ``train``; ``CheckpointError`` if missing or corrupt."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        data = torch.load(str(path), map_location="cpu", weights_only=False)
    except Exception as e:  # zip, pickle and EOF errors for truncated or foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from e
    infos = data.get("infos") if isinstance(data, dict) else None
    if not isinstance(infos, dict) or "train_config" not in infos or "actor_state_dict" not in data:
        raise CheckpointError(f"{path}: not a milo training checkpoint (no actor or train_config)")
    return data


def checkpoint_config(path: str | Path) -> TrainConfig:
    """The ``TrainConfig`` a checkpoint was trained with."""
    return TrainConfig.from_dict(read_checkpoint(path)["infos"]["train_config"])


def git_commit() -> str:
    """Short commit of the source checkout (``unknown`` outside git), for provenance."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def training_rewards(config: TrainConfig) -> RewardConfig:
    """The simulator's paper rewards with the config's training-only coefficient overrides."""
    base = RewardConfig()
    return dataclasses.replace(base, coeffs={**base.coeffs, **config.reward_overrides()})


ARCHITECTURE_FIELDS: tuple[str, ...] = ("obs_size_px", "viewport_m", "cnn_padding", "actor_hidden_dims",
                                         "critic_hidden_dims", "share_cnn_encoder", "num_envs")
"""Fields ``init_from`` must share with its checkpoint (network shapes and inputs; rsl-rl's
rollout storage is sized by ``num_envs``)."""


def training_terminations(config: TrainConfig) -> tuple[str, ...]:
    """Collision terms that end a training episode."""
    return tuple(COLLISION_TERMS[k] for k in SERIOUS_COLLISIONS) if config.terminate_on_collision else ()


def training_env(config: TrainConfig, env_seed: int, obs_size_px: int | None = None) -> Any:
    """The training envs of ``config`` (rewards, episode ends, world settings), rendered at
    ``obs_size_px`` (default: the config's)."""
    from milo.sim.env import handler_overrides, make_vec_env
    from milo.sim.generate import WorldGenConfig

    world = WorldGenConfig(give_way_prob=config.pedestrian_give_way_prob,
                           obstacle_count_range=config.obstacle_count_range)
    return make_vec_env(config.num_envs, seed=env_seed, viewport_m=config.viewport_m,
                        obs_size_px=obs_size_px or config.obs_size_px, rewards=training_rewards(config),
                        terminate_on=training_terminations(config), episode_steps=config.episode_steps,
                        **handler_overrides(config.handler_model, world))


def _make_runner(config: TrainConfig, run_dir: Path | None, env_seed: int) -> Any:
    from rsl_rl.runners import OnPolicyRunner

    from milo.learn.rsl_env import RslGuideDogEnv

    commit = git_commit()  # the code the run (or this resumed part of it) started with

    class MiloRunner(OnPolicyRunner):
        """rsl-rl's runner with atomic checkpoints that carry the milo config and wall time."""

        wall_s_before = 0.0
        started_s = time.perf_counter()

        def save(self, path: str, infos: dict | None = None) -> None:
            info = {"train_config": config.to_dict(), "commit": commit,
                    "wall_s": self.wall_s_before + time.perf_counter() - self.started_s, **(infos or {})}
            tmp = f"{path}.tmp"
            super().save(tmp, info)
            os.replace(tmp, path)

    env = RslGuideDogEnv(training_env(config, env_seed))
    with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints both model summaries
        return MiloRunner(env, config.rsl_rl_cfg(), log_dir=None if run_dir is None else str(run_dir), device="cpu")


def set_learning_rate(runner: Any, rate: float) -> None:
    """Set the PPO learning rate for the next update (rsl-rl reads ``alg.learning_rate`` only
    under its adaptive schedule; the optimizer's groups are what the step uses)."""
    runner.alg.learning_rate = rate
    for group in runner.alg.optimizer.param_groups:
        group["lr"] = rate


def _iteration_means(runner: Any) -> dict[str, float]:
    """Means of this iteration's per-step logs (rsl-rl clears them right after the callback)."""
    sums: dict[str, list[float]] = {}
    for entry in runner.logger.ep_extras:
        for k, v in entry.items():
            sums.setdefault(k.lstrip("/"), []).append(float(v))
    return {k: sum(v) / len(v) for k, v in sums.items()}


def policy_metadata(config: TrainConfig, extra: dict[str, Any]) -> PolicyMetadata:
    """The metadata an exported policy carries: the build's contract plus provenance."""
    base = expected_metadata(config.viewport_m)
    return PolicyMetadata(**{**base.__dict__, "extra": {"train_config": config.to_dict(),
                                                         "train_obs_size_px": config.obs_size_px, **extra}})


def actor_model(config: TrainConfig, outputs: int, *, distribution: bool = True) -> Any:
    """The actor network the config trains (rsl-rl ``CNNModel``), built without an env; without
    ``distribution`` a plain network of ``outputs`` values (a supervised head on the same CNN)."""
    from rsl_rl.models import CNNModel
    from tensordict import TensorDict

    cfg = config.rsl_rl_cfg()
    actor_cfg = cfg["actor"]
    actor_cfg.pop("class_name")
    if not distribution:
        actor_cfg.pop("distribution_cfg")
    s = config.obs_size_px
    obs = TensorDict({"bev": torch.zeros(1, 9, s, s)}, batch_size=[1])
    return CNNModel(obs, cfg["obs_groups"], "actor", outputs, **actor_cfg)


def policy_from_checkpoint(path: str | Path) -> tuple[BevPolicy, TrainConfig, dict[str, Any]]:
    """Rebuild the deployable network from a checkpoint without an env: (policy, config, infos)."""
    from milo.sim.env import ACTION_DIM

    data = read_checkpoint(path)
    config = TrainConfig.from_dict(data["infos"]["train_config"])
    actor = actor_model(config, ACTION_DIM)
    try:
        actor.load_state_dict(data["actor_state_dict"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: actor weights do not fit its config ({e})") from e
    return bev_policy_from_actor(actor, config.stride_px), config, data["infos"]


def export_checkpoint(path: str | Path, out_stem: str | Path, extra: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``<out_stem>.pt`` (TorchScript) and ``<out_stem>.onnx`` from a checkpoint."""
    policy, config, infos = policy_from_checkpoint(path)
    meta = policy_metadata(config, {"checkpoint": Path(path).name, "iterations": int(read_checkpoint(path)["iter"]) + 1,
                                    "train_wall_s": infos.get("wall_s"), "commit": infos.get("commit"),
                                    **(extra or {})})
    out_stem = Path(out_stem)
    pt = export_torchscript(policy, out_stem.with_suffix(".pt"), meta)
    onnx_path = export_onnx(policy, out_stem.with_suffix(".onnx"), meta)
    return pt, onnx_path


def _read_history(path: Path, upto_it: int) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if r["it"] <= upto_it]


def train(config: TrainConfig, run_dir: str | Path, *, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train (or with ``resume`` continue) the run in ``run_dir`` up to ``config.max_iterations``.

    Refuses to start a fresh run over an existing one, and to resume into a config that differs
    from the checkpoint's in anything but ``RESUME_FREE_FIELDS``.
    """
    from tqdm import tqdm

    run_dir = Path(run_dir)
    ckpt = latest_checkpoint(run_dir) if run_dir.is_dir() else None
    start_it, wall_before = 0, 0.0
    if resume:
        if ckpt is None:
            raise CheckpointError(f"{run_dir}: nothing to resume (no model_<it>.pt checkpoint)")
        saved = checkpoint_config(ckpt)
        diff = saved.differences(config)
        if diff:
            raise CheckpointError(f"{ckpt}: cannot resume into a changed config ({'; '.join(diff)}); "
                                  "start a new run directory instead")
        data = read_checkpoint(ckpt)
        start_it = int(data["iter"]) + 1
        wall_before = float(data["infos"].get("wall_s", 0.0))
    elif ckpt is not None:
        raise CheckpointError(f"{run_dir}: already holds checkpoints ({ckpt.name}); pass resume or use a new folder")
    parent = Path(config.init_from) if config.init_from and not resume else None
    if parent is not None:
        data = read_checkpoint(parent)
        others = frozenset(config.to_dict()) - frozenset(ARCHITECTURE_FIELDS)
        clash = TrainConfig.from_dict(data["infos"]["train_config"]).differences(config, ignore=others)
        if clash:
            raise CheckpointError(f"{parent}: init_from needs the same networks and inputs ({'; '.join(clash)})")
        start_it = int(data["iter"]) + 1
        wall_before = float(data["infos"].get("wall_s", 0.0))
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")

    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed + 100_003 * start_it)
    runner = _make_runner(config, run_dir, env_seed=config.seed + 100_003 * start_it)
    if config.init_encoder and not resume:  # a resumed run's checkpoint already holds it
        from milo.learn.pretrain import load_encoder

        wall_before += load_encoder(runner, config.init_encoder, config)
    runner.wall_s_before = wall_before
    if resume or parent is not None:
        runner.load(str(ckpt if resume else parent))
    if config.schedule == "linear":  # on resume: the rate of this config's schedule, not the saved one
        set_learning_rate(runner, config.learning_rate_after(start_it - 1))
    history_path = run_dir / "metrics.jsonl"
    history = _read_history(parent.parent / "metrics.jsonl" if parent is not None else history_path, start_it - 1)
    history_path.write_text("".join(json.dumps(r) + "\n" for r in history))
    remaining = config.max_iterations - start_it
    if remaining <= 0:
        raise CheckpointError(f"{ckpt}: already at iteration {start_it}; raise max_iterations to train further")

    env = runner.env
    samples = config.num_envs * config.num_steps_per_env
    bar = tqdm(total=config.max_iterations, initial=start_it, disable=not progress, unit="it", dynamic_ncols=True)
    clock = {"t": time.perf_counter(), "sim": env.sim_time_s}

    def on_iteration(r: Any, it: int, loss: dict[str, float], stats: dict[str, float]) -> None:
        now = time.perf_counter()
        means = _iteration_means(r)
        row = {
            "it": it, "env_steps": (it + 1) * samples, "wall_s": wall_before + now - runner.started_s,
            "iteration_s": now - clock["t"], "update_s": now - env.last_step_end_s,
            "sim_s": env.sim_time_s - clock["sim"], "learning_rate": stats["Optimizer/learning_rate"],
            "policy_std": stats["Model/mean_policy_std"], **{f"loss/{k}": v for k, v in loss.items()}, **means,
        }
        row["rollout_s"] = row["iteration_s"] - row["update_s"]
        clock["t"], clock["sim"] = now, env.sim_time_s
        history.append(row)
        with history_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        if (it + 1) % config.figure_interval_iters == 0 or it + 1 == config.max_iterations:
            plot_training(history, run_dir / "training.png", title=f"{run_dir.name}: iteration {it + 1}")
        bar.update(1)
        bar.set_postfix(ret=f"{means.get('episode/return', float('nan')):.1f}",
                        free=f"{means.get('episode/collision_free', float('nan')):.2f}",
                        fwd=f"{means.get('speed/forward_mps', float('nan')):.2f}", lr=f"{row['learning_rate']:.1e}")
        if config.schedule == "linear":
            set_learning_rate(r, config.learning_rate_after(it))
        if config.time_budget_s and row["wall_s"] >= config.time_budget_s:
            raise _BudgetSpent

    runner.iteration_callbacks.append(on_iteration)
    runner.started_s = time.perf_counter()
    with open(run_dir / "rsl_rl.log", "a") as log, contextlib.redirect_stdout(log):
        try:
            runner.learn(remaining, init_at_random_ep_len=True)
        except _BudgetSpent:
            # rsl-rl's loop re-raises after closing its writer; save what the budget bought
            runner.save(str(run_dir / f"model_{runner.current_learning_iteration}.pt"))
    bar.close()
    last = latest_checkpoint(run_dir)
    assert last is not None  # rsl-rl saves after the final iteration, and so does the budget stop
    done = int(runner.current_learning_iteration) + 1
    final = history[-1] if history else {}
    return TrainResult(run_dir=run_dir, checkpoint=last, iterations=done, env_steps=done * samples,
                       wall_s=float(final.get("wall_s", 0.0)), final_metrics=final)
