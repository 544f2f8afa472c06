"""DAgger: distil a planner into the onboard CNN policy.

PPO alone on two CPU cores plateaued at ~70 % collision-free held-out episodes within 90 min.
Two teachers (``ImitationConfig.teacher``):

- ``"bev_mpc"`` (default): ``milo.nav.mpc.BevMPC``, model-predictive control on the student's
  own BEV (~91 % of validation episodes collision-free at 40 px). Its labels are a function of
  what the student sees, and its soft-min actions a smooth one, so they can be learned.
- ``"privileged"``: ``milo.learn.expert.PrivilegedExpert`` on the simulator's state (93 %), whose
  choices depend on what the BEV does not show; distilled, it learned more slowly than PPO
  (53 % of 200 validation episodes after 33 min; ``policies/README.md``).

Imitation turns the teacher into the same network PPO trains (rsl-rl's ``CNNModel`` built from
the ``TrainConfig``, optionally started from a pretrained encoder, ``init_encoder``), so the
result is an ordinary training checkpoint: ``milo train --export-only`` exports it and
``milo train --init-from`` fine-tunes it with PPO. ``TrainConfig.time_budget_s`` ends the rounds
early; the encoder's pretraining time counts in the run's wall time.

Each round the envs run for ``steps_per_round`` steps, each step driven by the teacher with
probability ``expert_share_decay ** round`` (round 0: the teacher alone) and by the student's mean
action otherwise; the teacher labels every visited state, the labels are added to one growing
data set (DAgger's aggregation, Ross et al. 2011), and the student takes ``updates_per_round``
Adam steps of mean-squared error on it (optionally on left-right mirrored frames too, ``mirror``,
at a learning rate that may fall on a cosine, ``final_lr_ratio``). The critic is fitted alongside
on the discounted training returns of the same rollouts, so PPO starts from a critic that knows
the task (unless ``critic_weight`` is 0). rsl-rl's own
``Distillation`` needs its teacher to be a network over an observation group and keeps no data
set between iterations; these teachers are planners.

With ``regret_weight`` the BEV teacher also scores the student's own command in every visited
state (``BevMPC.act_with_regret``: one more rollout among its 105) and the frame weighs
``1 + regret_weight x min(regret, regret_cap)`` in the loss, so the few states where the student
would run into something count more than the many where any sensible command does. Measured
(session 11, ``policies/README.md``): at 0.05 the student learns faster (87.8 / 86.6 % of the
validation episodes at round 50, where v7's run had 82.0 / 83.0 %) but plateaus no higher.

With ``teacher_obs_size_px`` (200 for the 40 px student) the envs render at that size: the teacher
labels from the fine image and the student sees and stores each block's centre pixel, what the
exported network samples from the robot's 200 px BEV.

Episodes end at serious contacts, as in training, so the data cover fresh starts. The live
quality figure, logged every round, is ``student_collision_free``: the share of the episodes that
ended in the round, among those the student drove at least one step of, without such a contact
(stochastic in early rounds, where the teacher drives most steps; short failed episodes end more
often, so it reads lower than a per-episode evaluation).
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from milo.learn.config import ImitationConfig, TrainConfig
from milo.learn.expert import PrivilegedExpert
from milo.learn.rsl_env import bev_observations
from milo.learn.train import CheckpointError, TrainResult, _make_runner, latest_checkpoint, training_env
from milo.nav.mpc import SimBevMPC
from milo.sim.rewards import SERIOUS_COLLISIONS


class _Dataset:
    """Aggregated (observation, teacher action, return, loss weight) frames in a ring of ``cap``
    frames: past it the oldest frames are overwritten."""

    def __init__(self, cap: int) -> None:
        self.cap = cap
        self.size = 0
        self._next = 0
        self.obs: np.ndarray | None = None
        self.actions = np.empty((cap, 3), dtype=np.float32)
        self.returns = np.empty(cap, dtype=np.float32)
        self.weights = np.empty(cap, dtype=np.float32)

    def add(self, obs: np.ndarray, actions: np.ndarray, returns: np.ndarray, weights: np.ndarray) -> None:
        if self.obs is None:
            self.obs = np.empty((self.cap, *obs.shape[1:]), dtype=obs.dtype)
        rows = (self._next + np.arange(len(obs))) % self.cap
        self.obs[rows], self.actions[rows], self.returns[rows], self.weights[rows] = obs, actions, returns, weights
        self._next = int(rows[-1] + 1) % self.cap
        self.size = min(self.size + len(obs), self.cap)

    def sample(self, rng: np.random.Generator, batch: int,
               mirror: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``batch`` random frames (observations, actions, returns, weights); with ``mirror`` a
        random half of them flipped left-right."""
        assert self.obs is not None
        idx = rng.integers(0, self.size, batch)
        obs, actions = self.obs[idx], self.actions[idx]
        if mirror:
            flip = rng.random(batch) < 0.5
            obs[flip], actions[flip] = mirror_frames(obs[flip], actions[flip])
        return obs, actions, self.returns[idx], self.weights[idx]


def mirror_frames(obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left-right mirror of BEV stacks (N, C, S, S) and their actions (N, 3): columns flipped (the
    body's y axis, ``milo.spec.body_to_pixel``), lateral and yaw negated."""
    return obs[..., ::-1], actions * np.array([1.0, -1.0, -1.0], dtype=actions.dtype)


def cosine_lr(config: ImitationConfig, rnd: int) -> float:
    """Learning rate of round ``rnd``: a cosine from ``learning_rate`` to ``learning_rate x final_lr_ratio``."""
    frac = min(rnd / max(config.rounds - 1, 1), 1.0)
    ratio = config.final_lr_ratio + (1.0 - config.final_lr_ratio) * 0.5 * (1.0 + np.cos(np.pi * frac))
    return config.learning_rate * float(ratio)


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, bootstrap: np.ndarray, gamma: float) -> np.ndarray:
    """(T, N) returns of a rollout: episodes end at ``dones``; the last step bootstraps from
    ``bootstrap`` (N,) (the critic's value of the state after the rollout)."""
    out = np.empty_like(rewards)
    running = bootstrap.astype(rewards.dtype)
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running * (1.0 - dones[t])
        out[t] = running
    return out


def imitate(config: TrainConfig, imitation: ImitationConfig, run_dir: str | Path, *,
            progress: bool = True) -> TrainResult:
    """Run DAgger into a new ``run_dir``: one rsl-rl checkpoint per round (``model_<round>.pt``),
    one line per round in ``imitation.jsonl`` (not ``metrics.jsonl``, which is PPO's history and
    what ``--init-from`` carries over)."""
    from tqdm import tqdm

    stride = _teacher_stride(config, imitation)
    run_dir = Path(run_dir)
    if run_dir.is_dir() and latest_checkpoint(run_dir) is not None:
        raise CheckpointError(f"{run_dir}: already holds checkpoints; use a new folder")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    (run_dir / "imitation.json").write_text(json.dumps(imitation.to_dict(), indent=2) + "\n")
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    runner = _make_runner(config, None, env_seed=config.seed)
    wall_before = 0.0
    if config.init_encoder:
        from milo.learn.pretrain import load_encoder

        wall_before = load_encoder(runner, config.init_encoder, config)
    runner.wall_s_before = wall_before
    actor, critic = runner.alg.actor, runner.alg.critic
    # the envs the teacher labels: the runner's own, or ones rendered at teacher_obs_size_px
    env = runner.env.env if stride == 1 else training_env(config, config.seed, stride * config.obs_size_px)
    student_view = _centre_pixels(stride)
    teacher = (SimBevMPC(env, imitation.mpc) if imitation.teacher == "bev_mpc"
               else PrivilegedExpert(env, imitation.expert))
    params = list(dict.fromkeys([*actor.parameters(), *critic.parameters()]))
    optimizer = torch.optim.Adam(params, lr=imitation.learning_rate)
    rng = np.random.default_rng(config.seed)
    data = _Dataset(imitation.max_frames)
    n, steps = env.num_envs, imitation.steps_per_round
    teacher_obs = env.reset()[0]
    obs = student_view(teacher_obs)
    history_path = run_dir / "imitation.jsonl"
    history_path.write_text("")
    started = time.perf_counter()
    runner.started_s = started
    hit = np.zeros(n, dtype=bool)  # the env's running episode has had a serious contact
    by_student = np.zeros(n, dtype=bool)  # the student drove at least one step of it
    bar = tqdm(total=imitation.rounds, disable=not progress, unit="round", dynamic_ncols=True)
    for rnd in range(imitation.rounds):
        t0 = time.perf_counter()
        share = imitation.expert_share_decay ** rnd
        frames = np.empty((steps, *obs.shape), dtype=np.uint8)
        labels = np.empty((steps, n, 3), dtype=np.float32)
        rewards = np.empty((steps, n), dtype=np.float32)
        dones = np.empty((steps, n), dtype=np.float32)
        # None: plain DAgger; else the teacher also scores the student's command in every state
        regrets = np.zeros((steps, n), dtype=np.float32) if imitation.regret_weight > 0 else None
        ended = free = 0
        for t in range(steps):
            frames[t] = obs
            with torch.no_grad():
                student = actor(bev_observations(obs)).clamp(-1.0, 1.0).numpy()
            if regrets is not None:
                labels[t], regrets[t] = teacher.act_with_regret(teacher_obs, student)
            else:
                labels[t] = teacher.act(teacher_obs)
            use_expert = rng.random(n) < share
            by_student |= ~use_expert
            teacher_obs, reward, terminated, truncated, info = env.step(
                np.where(use_expert[:, None], labels[t], student))
            obs = student_view(teacher_obs)
            rewards[t], done = reward, terminated | truncated
            dones[t] = done
            hit |= info["collisions"][:, list(SERIOUS_COLLISIONS)].any(axis=1)
            counted = done & by_student
            ended += int(counted.sum())
            free += int((counted & ~hit).sum())
            hit[done], by_student[done] = False, False
        collect_s = time.perf_counter() - t0
        with torch.no_grad():
            bootstrap = critic(bev_observations(obs)).squeeze(-1).numpy()
        # a step-limit end is cut like a terminal one (its successor is the next episode's first
        # state): a small bias in the last ~1/(1 - gamma) steps of such episodes
        returns = discounted_returns(rewards, dones, bootstrap, config.gamma)
        weights = (np.ones((steps, n), dtype=np.float32) if regrets is None
                   else 1.0 + imitation.regret_weight * np.minimum(regrets, imitation.regret_cap))
        data.add(frames.reshape(-1, *obs.shape[1:]), labels.reshape(-1, 3), returns.reshape(-1), weights.reshape(-1))
        t1 = time.perf_counter()
        lr = cosine_lr(imitation, rnd)
        for group in optimizer.param_groups:
            group["lr"] = lr
        losses = _fit(actor, critic, optimizer, data, imitation, rng)
        row = {"round": rnd, "wall_s": wall_before + time.perf_counter() - started, "expert_share": share,
               "frames": data.size, "collect_s": collect_s,
               "fit_s": time.perf_counter() - t1, "lr": lr, "student_episodes": ended,
               **_regret_figures(regrets),
               "student_collision_free": free / ended if ended else None, **losses}
        with history_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        runner.current_learning_iteration = rnd
        runner.save(str(run_dir / f"model_{rnd}.pt"), {"imitation": imitation.to_dict(), "imitation_round": rnd})
        bar.update(1)
        bar.set_postfix(free="-" if not ended else f"{free / ended:.2f}", bc=f"{losses['actor_mse']:.3f}")
        if config.time_budget_s and row["wall_s"] >= config.time_budget_s:
            break
    bar.close()
    if rnd + 1 < imitation.rounds and imitation.final_lr_ratio < 1.0:
        warnings.warn(f"the time budget ({config.time_budget_s:.0f} s) ended the run after {rnd + 1} of "
                      f"{imitation.rounds} rounds, with the learning rate at {lr / imitation.learning_rate:.2f} of "
                      f"its start instead of final_lr_ratio {imitation.final_lr_ratio}: set rounds to about what "
                      f"the budget fits (imitation.jsonl logs wall_s per round)", stacklevel=2)
    last = latest_checkpoint(run_dir)
    assert last is not None
    return TrainResult(run_dir=run_dir, checkpoint=last, iterations=rnd + 1,
                       env_steps=(rnd + 1) * steps * n, wall_s=row["wall_s"],
                       final_metrics=row)


def _regret_figures(regrets: np.ndarray | None) -> dict[str, float | None]:
    """The round's mean student regret and the share of states above 50 (half a contact step);
    None where the regret was not computed (``regret_weight`` 0)."""
    if regrets is None:
        return {"student_regret_mean": None, "student_regret_over_50": None}
    return {"student_regret_mean": float(regrets.mean()), "student_regret_over_50": float((regrets > 50).mean())}


def _teacher_stride(config: TrainConfig, imitation: ImitationConfig) -> int:
    """k with ``teacher_obs_size_px`` = k x ``obs_size_px`` (1 without it); refuses a k that is not odd."""
    size = imitation.teacher_obs_size_px or config.obs_size_px
    stride = size // config.obs_size_px
    if stride * config.obs_size_px != size or stride % 2 == 0:
        raise ValueError(f"ImitationConfig.teacher_obs_size_px must be an odd multiple of obs_size_px "
                         f"{config.obs_size_px} (only then do block centres fall on pixel centres), got {size}")
    return stride


def _centre_pixels(stride: int) -> Callable[[np.ndarray], np.ndarray]:
    """The student's view of the teacher's (N, C, kS, kS) stacks: every block's centre pixel,
    ``x[..., k//2::k, k//2::k]``, as the exported network samples the 200 px BEV."""
    if stride == 1:
        return lambda obs: obs
    offset = stride // 2
    return lambda obs: np.ascontiguousarray(obs[:, :, offset::stride, offset::stride])


def _fit(actor: Any, critic: Any, optimizer: torch.optim.Optimizer, data: _Dataset, cfg: ImitationConfig,
         rng: np.random.Generator) -> dict[str, float | None]:
    """``updates_per_round`` Adam steps on random mini-batches of the whole data set, the actor's
    squared errors weighted by the frames' weights (normalised to a mean of 1 per batch); with
    ``critic_weight`` 0 the critic is left out (no forward pass: the actor's update alone).
    ``actor_mse`` reports the unweighted error."""
    with_critic = cfg.critic_weight > 0
    actor.train()
    critic.train()
    a_sum = c_sum = 0.0
    for _ in range(cfg.updates_per_round):
        obs, actions, returns, weights = data.sample(rng, cfg.batch_size, cfg.mirror)
        batch = bev_observations(obs)
        squared = ((actor(batch) - torch.from_numpy(actions)) ** 2).mean(dim=1)
        w = torch.from_numpy(weights)
        loss = (squared * w).sum() / w.sum()
        a_loss = squared.mean().detach()
        if with_critic:
            c_loss = torch.nn.functional.mse_loss(critic(batch).squeeze(-1), torch.from_numpy(returns))
            loss = loss + cfg.critic_weight * c_loss
            c_sum += c_loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        a_sum += a_loss.item()
    actor.eval()
    critic.eval()
    return {"actor_mse": a_sum / cfg.updates_per_round,
            "critic_mse": c_sum / cfg.updates_per_round if with_critic else None}
