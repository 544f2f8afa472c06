"""Time-to-quality: held-out evaluation of a run's checkpoints against training wall time.

Checkpoints are evaluated at the training resolution (the sim's coarse render, which the
exported 200 px network reproduces, see ``milo.learn.network``) because it is ~10x cheaper to
simulate; the shipped policy's final figures come from the 200 px path (``evaluate`` on
``load_policy``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm import tqdm

from milo.learn.evaluate import HELDOUT_SEED, VALIDATION_SEEDS, evaluate
from milo.learn.network import BevPolicy
from milo.learn.train import CHECKPOINT_RE, checkpoint_config, checkpoints, policy_from_checkpoint
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS

if TYPE_CHECKING:
    from milo.scale.executor import Executor


class CoarseActor:
    """Deterministic actor on coarse (training-resolution) uint8 observations."""

    def __init__(self, policy: BevPolicy) -> None:
        self.policy = policy

    def act(self, obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            out = self.policy.forward_coarse(torch.from_numpy(obs).float().div_(255.0)).numpy()
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def reset(self) -> None:
        """Stateless."""


def run_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(iteration, path) of a run's checkpoints, preceded by those of the run it was initialised
    from, up to the checkpoint it started from."""
    found = checkpoints(run_dir)
    if not found:
        return []
    parent = checkpoint_config(found[0][1]).init_from
    if not parent:
        return found
    m = CHECKPOINT_RE.search(Path(parent).name)
    if m is None:
        raise ValueError(f"{run_dir}: init_from {parent!r} is not a model_<iteration>.pt checkpoint")
    return [c for c in run_checkpoints(Path(parent).parent) if c[0] <= int(m.group(1))] + found


def quality_curve(run_dir: str | Path, *, num_episodes: int = 100, every: int = 4,
                  seed: int = HELDOUT_SEED, progress: bool = False) -> list[dict[str, Any]]:
    """Evaluate every ``every``-th checkpoint (and the last) of ``run_dir`` and of the runs it
    started from (``TrainConfig.init_from``, followed back); rows with wall time, env steps,
    success rate, forward speed and the 8 collision rates, also written to
    ``run_dir/quality_curve.json``."""
    run_dir = Path(run_dir)
    found = run_checkpoints(run_dir)
    if not found:
        raise FileNotFoundError(f"{run_dir}: no checkpoints to evaluate")
    picked = found[::every] + ([found[-1]] if (len(found) - 1) % every else [])
    rows = []
    for it, path in tqdm(picked, desc="quality curve", unit="checkpoint", disable=not progress):
        policy, config, infos = policy_from_checkpoint(path)
        result = evaluate(CoarseActor(policy), num_episodes=num_episodes, seed=seed, obs_size_px=config.obs_size_px,
                          viewport_m=config.viewport_m, handler_model=config.handler_model)
        per_it = infos["imitation"]["steps_per_round"] if "imitation" in infos else config.num_steps_per_env
        rows.append({"it": it, "wall_s": infos.get("wall_s"), "env_steps": (it + 1) * config.num_envs * per_it,
                     **result.to_dict()})
    tmp = run_dir / "quality_curve.json.tmp"
    tmp.write_text(json.dumps(rows, indent=2) + "\n")
    os.replace(tmp, run_dir / "quality_curve.json")
    return rows


def validate(paths: list[Path], *, num_episodes: int = 500, seeds: tuple[int, ...] = VALIDATION_SEEDS,
             progress: bool = False, executor: Executor | None = None) -> list[dict[str, Any]]:
    """Collision-free share and speed of every checkpoint on ``num_episodes`` validation episodes
    per seed at the training resolution, per seed and pooled (``collision_free_rate``, also under its
    old name ``success_rate``): what a run's checkpoint is chosen on, never the held-out episodes.
    Each checkpoint and seed is one job of ``executor`` (default: this process); a job that fails
    leaves its checkpoint a row with its ``error``."""
    if HELDOUT_SEED in seeds:
        raise ValueError(f"validation seeds {seeds} include the held-out seed {HELDOUT_SEED}")
    from milo.learn.jobs import EvalJob, run_eval_job
    from milo.scale.executor import LocalExecutor, TaskFailure

    executor = executor or LocalExecutor()
    jobs, infos_of = [], []
    for path in paths:
        policy, config, infos = policy_from_checkpoint(path)
        infos_of.append(infos)
        actor = executor.share(CoarseActor(policy))
        jobs += [EvalJob(actor=actor, options={"num_episodes": num_episodes, "seed": seed,
                                               "obs_size_px": config.obs_size_px, "viewport_m": config.viewport_m,
                                               "handler_model": config.handler_model})
                 for seed in seeds]
    bar = tqdm(total=len(jobs) * num_episodes, desc="validate", unit="ep", disable=not progress)
    results = executor.map(run_eval_job, jobs, on_result=lambda i, r: bar.update(num_episodes))
    bar.close()
    rows = []
    for k, (path, infos) in enumerate(zip(paths, infos_of, strict=True)):
        per_seed = results[k * len(seeds): (k + 1) * len(seeds)]
        failed = next((r for r in per_seed if isinstance(r, TaskFailure)), None)
        if failed is not None:  # its Ray worker died twice: no figure, and why
            rows.append({"checkpoint": str(path), "wall_s": infos.get("wall_s"), "error": failed.error})
            continue
        pooled = float(np.mean([r.collision_free_rate for r in per_seed]))
        rows.append({"checkpoint": str(path), "wall_s": infos.get("wall_s"),
                     "collision_free_rate": pooled, "success_rate": pooled,
                     "mean_forward_mps": float(np.mean([r.mean_forward_mps for r in per_seed])),
                     "episodes": num_episodes * len(seeds),
                     "per_seed": {str(r.seed): {"collision_free_rate": r.collision_free_rate,
                                                "success_rate": r.collision_free_rate,
                                                "mean_forward_mps": r.mean_forward_mps} for r in per_seed}})
    return rows


def plot_quality_curve(rows: list[dict[str, Any]], history: list[dict[str, Any]], path: str | Path,
                       title: str = "") -> Path:
    """Learning curve PNG: held-out success and speed, and the training return (PPO's
    ``metrics.jsonl`` rows) or the imitation loss (``imitation.jsonl`` rows), against wall minutes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2))
    minutes = [r["wall_s"] / 60.0 for r in rows]
    a0.plot(minutes, [r.get("collision_free_rate", r["success_rate"]) for r in rows], "o-",
            label="held-out collision-free episodes")
    a0.plot(minutes, [r["mean_forward_mps"] for r in rows], "s-", label="held-out mean forward speed [m/s]")
    colours = {"wall": "tab:red", "obst": "tab:green", "ped": "tab:purple"}
    for name in (COLLISION_TERMS[k] for k in SERIOUS_COLLISIONS):
        _, kind, body = name.split("_")
        a0.plot(minutes, [r["collision_rates"][name] for r in rows], lw=1, color=colours[kind],
                ls="--" if body == "handler" else "-.", label=f"{kind} contact, {body} (episodes)")
    a0.axhline(0.9, color="k", lw=0.6, ls=":")
    a0.axhline(0.7, color="grey", lw=0.6, ls=":")
    a0.set_ylim(0.0, 1.05)
    a0.set_xlabel("training wall time [min]")
    a0.legend(fontsize=7)
    a0.set_title("time to quality (held-out generated episodes)")
    imitation = any("actor_mse" in h for h in history)
    key = "actor_mse" if imitation else "episode/return"
    xs = [h["wall_s"] / 60.0 for h in history if h.get(key) is not None]
    ys = [h[key] for h in history if h.get(key) is not None]
    if ys:
        k = max(1, len(ys) // 50)
        smooth = np.convolve(ys, np.ones(k) / k, mode="valid")
        a1.plot(xs[: len(smooth)], smooth)
    a1.set_xlabel("training wall time [min]")
    a1.set_title("imitation loss (actor MSE to the teacher's actions)" if imitation
                 else "training episode return (stochastic policy, smoothed)")
    for a in (a0, a1):
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)
    return path
