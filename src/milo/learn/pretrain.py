"""Pretrain the policy's CNN to see danger ahead, before PPO.

PPO shapes its CNN only through the policy gradient. A supervised check showed the paper's CNN at
40 px can learn what matters from the BEV stack alone (would robot or handler touch something
half a second to a second and a half ahead, straight on or after a step aside), but PPO's own
encoder learns it slowly (``policies/README.md``). Here the envs are driven by a smooth random
walk (no policy needed), every frame is labelled by ``BatchedGuideDogEnv.look_ahead_contacts``
(the simulator's own collision kernel), and the CNN plus an MLP head fit the flags with binary
cross-entropy. Only the CNN's weights are kept: ``TrainConfig.init_encoder`` starts a fresh run's
actor and critic CNNs from them, and the pretraining's wall time counts toward that run.
Measured: +8 points of validation episodes collision-free after 12 min of wall time (65.8 % vs
58.0 %), and v4's 88-min quality after 9 min (``policies/README.md``).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from milo.learn.config import EncoderPretrainConfig, TrainConfig
from milo.learn.train import CheckpointError, actor_model

ENCODER_PREFIX = "cnns."
"""State-dict prefix of the image encoders in rsl-rl's ``CNNModel``; only these weights are kept."""

ENCODER_FIELDS = ("obs_size_px", "cnn_padding", "viewport_m")
"""TrainConfig fields an encoder must have been pretrained under to fit a run."""


class EncoderError(CheckpointError):
    """An encoder file that is missing, unreadable or made for other inputs (a ``CheckpointError``,
    so ``milo train`` reports it like a bad checkpoint)."""


@dataclass(frozen=True)
class EncoderResult:
    path: Path
    heldout_auc: list[float]
    """Per look-ahead flag (horizon-major, then lateral offset): P(score of a contact frame > score
    of a clear frame) on the held-out worlds."""
    wall_s: float


def encoder_inputs(config: TrainConfig) -> dict[str, Any]:
    """The ``ENCODER_FIELDS`` of a config: what an encoder file records and a run must match."""
    values = config.to_dict()
    return {k: values[k] for k in ENCODER_FIELDS}


def collect(config: TrainConfig, cfg: EncoderPretrainConfig, num_envs: int, seed: int,
            progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(frames (F, 9, s, s) uint8, flags (F, H * L) float32) from ``num_envs`` random walks."""
    from milo.sim.env import handler_overrides, make_vec_env

    env = make_vec_env(num_envs, seed=seed, viewport_m=config.viewport_m, obs_size_px=config.obs_size_px,
                       **handler_overrides(config.handler_model))
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    s, n_flags = config.obs_size_px, len(cfg.horizons_s) * len(cfg.lateral_offsets_m)
    frames = np.empty((cfg.steps_per_env * num_envs, 9, s, s), dtype=np.uint8)
    flags = np.empty((cfg.steps_per_env * num_envs, n_flags), dtype=np.float32)
    action = np.zeros((num_envs, 3), dtype=np.float32)
    speed = env.action_to_twist(np.zeros((num_envs, 3), dtype=np.float32))[:, 0]
    for t in tqdm(range(cfg.steps_per_env), desc=f"frames ({num_envs} envs)", disable=not progress, unit="step"):
        action = np.clip(cfg.action_memory * action + rng.normal(0.0, cfg.action_noise, action.shape), -1.0, 1.0)
        rows = slice(t * num_envs, (t + 1) * num_envs)
        frames[rows] = obs
        flags[rows] = env.look_ahead_contacts(speed, cfg.horizons_s, cfg.lateral_offsets_m).reshape(num_envs, -1)
        obs, *_ = env.step(action.astype(np.float32))
    return frames, flags


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Rank AUC of one flag (NaN when the labels hold one class only)."""
    pos = labels > 0.5
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if not n_pos or not n_neg:
        return float("nan")
    ranks = np.empty(len(scores))
    ranks[np.argsort(scores, kind="stable")] = np.arange(1, len(scores) + 1)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def pretrain_encoder(config: TrainConfig, cfg: EncoderPretrainConfig, out: str | Path, *,
                     progress: bool = True) -> EncoderResult:
    """Collect, fit and write the encoder file ``out`` (atomically); see the module docstring."""
    from tensordict import TensorDict

    started = time.perf_counter()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(config.num_threads)
    frames, flags = collect(config, cfg, cfg.num_envs, cfg.seed, progress)
    held_frames, held_flags = collect(config, cfg, cfg.heldout_envs, cfg.seed + 1, progress)
    model = actor_model(config, flags.shape[1], distribution=False)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    rng = np.random.default_rng(cfg.seed)

    def predict(x: np.ndarray) -> torch.Tensor:
        return model(TensorDict({"bev": torch.from_numpy(x).float().div_(255.0)}, batch_size=[len(x)]))

    bar = tqdm(range(cfg.updates), desc="encoder", disable=not progress, unit="update")
    for _ in bar:
        idx = rng.integers(0, len(frames), cfg.batch_size)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(predict(frames[idx]), torch.from_numpy(flags[idx]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        bar.set_postfix(bce=f"{loss.item():.3f}")
    with torch.inference_mode():
        scores = torch.cat([predict(held_frames[i:i + 1024]) for i in range(0, len(held_frames), 1024)]).numpy()
    heldout = [auc(scores[:, k], held_flags[:, k]) for k in range(flags.shape[1])]
    wall_s = time.perf_counter() - started
    data = {"encoder_state_dict": {k: v for k, v in model.state_dict().items() if k.startswith(ENCODER_PREFIX)},
            "train_config": encoder_inputs(config), "pretrain_config": cfg.to_dict(),
            "heldout_auc": heldout, "frames": len(frames), "wall_s": wall_s}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(data, tmp)
    os.replace(tmp, out)
    return EncoderResult(path=out, heldout_auc=heldout, wall_s=wall_s)


def load_encoder(runner: Any, path: str | Path, config: TrainConfig) -> float:
    """Copy the encoder file's CNN weights into the runner's actor and critic; returns its
    pretraining wall time. ``EncoderError`` names what does not fit."""
    if not Path(path).is_file():
        raise EncoderError(f"{path}: encoder file not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
        weights, made_for = data["encoder_state_dict"], data["train_config"]
    except Exception as e:  # zip, pickle and EOF errors for truncated or foreign files, missing keys
        raise EncoderError(f"{path}: not a readable encoder file ({type(e).__name__}: {e})") from e
    wanted = encoder_inputs(config)
    if made_for != wanted:
        raise EncoderError(f"{path}: pretrained for {json.dumps(made_for)}, this run needs {json.dumps(wanted)}")
    for model in (runner.alg.actor, runner.alg.critic):
        own = {k: v for k, v in model.state_dict().items() if k.startswith(ENCODER_PREFIX)}
        if set(own) != set(weights) or any(own[k].shape != weights[k].shape for k in own):
            raise EncoderError(f"{path}: its CNN weights do not fit this run's CNN")
        model.load_state_dict(weights, strict=False)
    return float(data.get("wall_s", 0.0))
