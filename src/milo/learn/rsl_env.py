"""rsl-rl ``VecEnv`` adapter over the batched simulator.

Observations go out as a ``TensorDict`` with one image group, ``"bev"``: (N, 9, H, W) float32
scaled to [0, 1] (rsl-rl's observation normaliser does not touch image groups, so the scaling
happens here). rsl-rl's Gaussian policy samples unbounded actions; they are clipped to the
action box [-1, 1] here, which is the paper's action scaling, before the simulator sees them.

Besides the per-step means of every reward term and collision flag, ``extras["log"]`` carries
per-episode figures (return, length, share of episodes free of serious collisions) on the steps
where episodes end, so TensorBoard and the live figure show the quantity the policy is judged by.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from milo.sim.env import ACTION_DIM, BatchedGuideDogEnv
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS

OBS_GROUP = "bev"


def bev_observations(obs: np.ndarray, device: str | torch.device = "cpu") -> TensorDict:
    """(N, 9, H, W) uint8 BEV stacks -> the policy's input: one float32 group scaled to [0, 1]."""
    t = torch.from_numpy(np.ascontiguousarray(obs)).to(device, dtype=torch.float32).div_(255.0)
    return TensorDict({OBS_GROUP: t}, batch_size=[len(obs)], device=device)


class RslGuideDogEnv(VecEnv):
    """rsl-rl view of a ``BatchedGuideDogEnv`` (which must autoreset)."""

    def __init__(self, env: BatchedGuideDogEnv, device: str | torch.device = "cpu") -> None:
        if not env.autoreset:
            raise ValueError("rsl-rl needs an autoresetting env: build it with autoreset=True")
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = ACTION_DIM
        self.max_episode_length = env.max_steps
        self.device = torch.device(device)
        self.cfg = dataclasses.asdict(env.cfg)
        self._obs: TensorDict | None = None
        self._ep_return = np.zeros(self.num_envs)
        self._ep_hit = np.zeros(self.num_envs, dtype=bool)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self.sim_time_s = 0.0
        """Wall time spent inside the simulator's ``step``, cumulative (for throughput figures)."""
        self.last_step_end_s = time.perf_counter()
        """``time.perf_counter()`` at the end of the latest ``step``."""

    @property
    def episode_length_buf(self) -> torch.Tensor:  # type: ignore[override]
        return torch.from_numpy(self.env.steps.copy()).to(self.device)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl randomises episode progress at start so that resets spread over iterations
        self.env.steps[:] = np.asarray(value.detach().cpu(), dtype=np.int64).clip(0, self.max_episode_length - 1)

    def _wrap(self, obs: np.ndarray) -> TensorDict:
        return bev_observations(obs, self.device)

    def get_observations(self) -> TensorDict:
        if self._obs is None:
            obs, _ = self.env.reset()
            self._obs = self._wrap(obs)
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if self._obs is None:
            self.get_observations()
        a = actions.detach().to("cpu", dtype=torch.float32).numpy().clip(-1.0, 1.0)
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(a)
        self.sim_time_s += time.perf_counter() - t0
        self._obs = self._wrap(obs)
        dones = torch.from_numpy(terminated | truncated).to(self.device)
        log: dict[str, float] = {f"/reward/{k}": float(v.mean()) for k, v in info["reward_terms"].items()}
        coll = info["collisions"]
        for k, name in enumerate(COLLISION_TERMS):
            log[f"/collision/{name.removeprefix('coll_')}"] = float(coll[:, k].mean())
        log["/speed/forward_mps"] = float(info["twist"][:, 0].mean())
        log.update(self._episode_log(reward, coll, terminated | truncated))
        extras = {"time_outs": torch.from_numpy(truncated).to(self.device), "log": log}
        self.last_step_end_s = time.perf_counter()
        return self._obs, torch.from_numpy(reward).to(self.device), dones, extras

    def _episode_log(self, reward: np.ndarray, coll: np.ndarray, done: np.ndarray) -> dict[str, float]:
        """Per-episode figures of the episodes that ended this step (none: no keys)."""
        self._ep_return += reward
        self._ep_len += 1
        self._ep_hit |= coll[:, list(SERIOUS_COLLISIONS)].any(axis=1)
        if not done.any():
            return {}
        out = {
            "/episode/return": float(self._ep_return[done].mean()),
            "/episode/collision_free": float(1.0 - self._ep_hit[done].mean()),
            "/episode/length": float(self._ep_len[done].mean()),
        }
        self._ep_return[done] = 0.0
        self._ep_len[done] = 0
        self._ep_hit[done] = False
        return out
