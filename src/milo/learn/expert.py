"""A privileged planner that drives the simulator well, as the teacher for imitation.

PPO on two CPU cores plateaued at ~70 % collision-free episodes within 90 minutes (the model
card's runs table). This expert sees what the policy cannot: the simulator's own world state.
Every step it tries a fixed set of commands (forward x lateral x yaw), each held for
``hold_steps`` and then continued without lateral or yaw motion up to ``horizon_steps``, checks
every predicted robot pose and the handler at its handle offset with the simulator's collision
kernel (``BatchedGuideDogEnv.probe_contacts``, pedestrians moved along their routes), and takes
the first command of the cheapest rollout. It is receding-horizon model-predictive control with a
perfect model, except for the pedestrians' give-way reaction, which it does not predict.

It is slow (about 100 env steps per second on two cores, measured) and needs the simulator's state,
so it cannot run on the robot. ``milo.nav.mpc.BevMPC`` scores the same rollouts on the BEV instead
and is the default teacher of ``milo.learn.imitate``; this one is the other.
"""

from __future__ import annotations

import numpy as np

from milo.learn.config import ExpertConfig
from milo.nav.mpc import candidate_poses
from milo.sim.env import BatchedGuideDogEnv
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS


class PrivilegedExpert:
    """Drives a ``BatchedGuideDogEnv`` from its state; ``act()`` returns (N, 3) actions in [-1, 1]."""

    def __init__(self, env: BatchedGuideDogEnv | None = None, config: ExpertConfig | None = None) -> None:
        self.env = env
        self.cfg = config or ExpertConfig()
        self.candidates = self.cfg.candidates()

    def attach(self, env: BatchedGuideDogEnv) -> None:
        """Drive ``env`` from now on (``milo.learn.evaluate`` attaches the env it builds)."""
        self.env = env

    def costs(self) -> np.ndarray:
        """(N, C) rollout cost of every candidate in every env, from the env's current state."""
        if self.env is None:
            raise RuntimeError("PrivilegedExpert has no env: pass one or call attach(env) first")
        env, cfg, cands = self.env, self.cfg, self.candidates
        n, c = env.num_envs, len(cands)
        twist = env.action_to_twist(np.broadcast_to(cands, (n, c, 3)))
        poses = candidate_poses(env.poses, twist, cfg, env.cfg.dt_s)
        ahead_s = np.repeat(np.arange(1, cfg.horizon_steps + 1) * env.cfg.dt_s, c)
        flags, occupancy = env.probe_contacts(poses.reshape(n, cfg.horizon_steps * c, 3), ahead_s)
        flags = flags.reshape(n, cfg.horizon_steps, c, 8)
        occupancy = occupancy.reshape(n, cfg.horizon_steps, c, 2)
        serious = flags[..., list(SERIOUS_COLLISIONS)].any(axis=-1)
        step_cost = (cfg.contact_cost * serious
                     + cfg.robot_offroad_cost * flags[..., COLLISION_TERMS.index("coll_off_robot")]
                     + cfg.handler_offroad_cost * flags[..., COLLISION_TERMS.index("coll_off_handler")]
                     + cfg.inner_danger_cost * occupancy[..., 0])
        return np.einsum("h,nhc->nc", cfg.weights(), step_cost) + cfg.command_costs(cands, env.prev_actions)

    def act(self, obs: np.ndarray | None = None) -> np.ndarray:
        """The cheapest candidate per env (``obs`` is ignored: the expert reads the env's state)."""
        return self.candidates[self.costs().argmin(axis=1)]

    def reset(self) -> None:
        """Stateless (the previous action is the env's)."""
