"""Single-env Gymnasium API over the batched simulator (``milo/GuideDog-v0``)."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from milo.sim.env import ACTION_DIM, BatchedGuideDogEnv, SimConfig, make_vec_env
from milo.spec import FRAME_STACK, frame_from_stack
from milo.world.model import World


class GuideDogEnv(gym.Env):
    """One guide-dog episode at a time: obs (9, H, W) uint8, action (3,) float32 in [-1, 1].

    Episodes end with ``truncated`` at the step limit, ``terminated`` when the robot leaves
    the map; there is no autoreset (Gymnasium's convention): call ``reset``.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        scenario: World | str | FsPath | None = None,
        config: SimConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}: expected one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._env: BatchedGuideDogEnv = make_vec_env(1, scenario=scenario, config=config, autoreset=False,
                                                     **overrides)
        size = self._env.cfg.obs_size_px
        self.observation_space = gym.spaces.Box(0, 255, (3 * FRAME_STACK, size, size), dtype=np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), dtype=np.float32)
        self._obs: np.ndarray | None = None

    @property
    def sim(self) -> BatchedGuideDogEnv:
        """The underlying batched simulator (one env)."""
        return self._env

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is None and self._obs is None:
            seed = int(self.np_random.integers(2**31))
        obs, info = self._env.reset(seed=seed)
        self._obs = obs[0].copy()
        return self._obs.copy(), {"t_s": float(info["t_s"][0])}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
        obs, reward, terminated, truncated, info = self._env.step(a[None])
        self._obs = obs[0].copy()
        out = {
            "reward_terms": {k: float(v[0]) for k, v in info["reward_terms"].items()},
            "collisions": info["collisions"][0].copy(),
            "goal_reached": bool(info["goal_reached"][0]),
            "pose": info["pose"][0],
            "handler_xy": info["handler_xy"][0],
            "t_s": float(info["t_s"][0]),
        }
        return self._obs.copy(), float(reward[0]), bool(terminated[0]), bool(truncated[0]), out

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._obs is None:
            return None
        return frame_from_stack(self._obs)
