"""The bird's-eye-view guide-dog simulator: procedural worlds, batched env, Gymnasium env."""

import gymnasium as gym

from milo.sim.env import BatchedGuideDogEnv, ScenarioVariation, SimConfig, make_vec_env, render_world
from milo.sim.generate import WorldGenConfig, generate_world
from milo.sim.rewards import COLLISION_TERMS, TERMS, RewardConfig

ENV_ID = "milo/GuideDog-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="milo.sim.gym_env:GuideDogEnv")

__all__ = [
    "COLLISION_TERMS", "ENV_ID", "TERMS", "BatchedGuideDogEnv", "RewardConfig", "ScenarioVariation", "SimConfig",
    "WorldGenConfig", "generate_world", "make_vec_env", "render_world",
]
