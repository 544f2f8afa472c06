"""The bird's-eye-view guide-dog simulator: procedural worlds, batched env, Gymnasium env.

Names are imported on first use (PEP 562), so ``milo --help`` does not load numba.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

ENV_ID = "milo/GuideDog-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="milo.sim.gym_env:GuideDogEnv")

_EXPORTS = {
    "BatchedGuideDogEnv": "milo.sim.env", "ScenarioVariation": "milo.sim.env", "SimConfig": "milo.sim.env",
    "make_vec_env": "milo.sim.env", "render_world": "milo.sim.env",
    "WorldGenConfig": "milo.sim.generate", "generate_world": "milo.sim.generate",
    "COLLISION_TERMS": "milo.sim.rewards", "SERIOUS_COLLISIONS": "milo.sim.rewards", "TERMS": "milo.sim.rewards",
    "PAPER_TERMS": "milo.sim.rewards", "RewardConfig": "milo.sim.rewards",
}

__all__ = ["ENV_ID", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'milo.sim' has no attribute {name!r}")
