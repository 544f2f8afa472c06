"""A privileged planner that drives the simulator well, as the teacher for imitation.

PPO on two CPU cores plateaued at ~70 % collision-free episodes within 90 minutes (the model
card's runs table). This expert sees what the policy cannot: the simulator's own world state.
Every step it tries a fixed set of commands (forward x lateral x yaw), each held for
``hold_steps`` and then continued without lateral or yaw motion up to ``horizon_steps``, checks
every predicted robot pose and the handler at its handle offset with the simulator's collision
kernel (``BatchedGuideDogEnv.probe_contacts``, pedestrians moved along their routes), and takes
the first command of the cheapest rollout. It is receding-horizon model-predictive control with a
perfect model, except for the pedestrians' give-way reaction, which it does not predict.

It is slow (a few hundred env steps per second on two cores) and needs the simulator's state,
so it cannot run on the robot; ``milo.learn.imitate`` distils it into the onboard CNN policy.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from milo.geometry import integrate_twist
from milo.sim.env import BatchedGuideDogEnv
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS


@dataclass(frozen=True, kw_only=True)
class ExpertConfig:
    """Candidate commands and rollout costs of ``PrivilegedExpert``.

    Measured on 100 validation episodes (seed 2000003, pedestrians giving way), collision-free:
    horizon 8 held throughout 86 %, 10 held 89 %, 12 held 6 then straight 91 %, 12 held 4 then
    straight 93 % (a prototype whose danger-circle patch was cut to the bodies' reach), 94 % for
    the default here; checking every 2nd step of a 12- or 16-step horizon missed thin obstacles
    (79-82 %). The default on the 500 held-out episodes: 93.2 %, blind pedestrians 89.6 %, at
    0.83 m/s (``policies/README.md``).
    """

    forward_actions: tuple[float, ...] = (0.0, -0.6, -1.0)
    """Normalised forward actions tried (0 = the default walking speed, -1 = slowest)."""
    lateral_actions: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    yaw_actions: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    horizon_steps: int = 12
    """Rollout length in policy steps (12 = 3 s, ~2.7 m at the default speed)."""
    hold_steps: int = 4
    """Steps a candidate's lateral and yaw command is held; after that the rollout goes straight
    at the candidate's forward speed (a turn held for 3 s would curl far off any path)."""
    discount: float = 0.9
    """Per-step weight of later contacts: a contact soon costs more than one late."""
    contact_cost: float = 100.0
    """Cost of a predicted wall, obstacle or pedestrian contact of robot or handler, per step."""
    robot_offroad_cost: float = 3.0
    handler_offroad_cost: float = 1.5
    inner_danger_cost: float = 2.0
    """Times the occupancy of the paper's inner safety circle (0.6 m around the pair's middle)."""
    slow_cost: float = 1.5
    """Times |forward action|: walking slower than the default costs a little."""
    turn_cost: float = 0.3
    """Times the squared lateral and yaw actions."""
    change_cost: float = 0.3
    """Times the squared change from the previous action (smoothness)."""

    def __post_init__(self) -> None:
        if not 1 <= self.hold_steps <= self.horizon_steps:
            raise ValueError(f"need 1 <= hold_steps <= horizon_steps, got {self.hold_steps} and {self.horizon_steps}")
        for name in ("forward_actions", "lateral_actions", "yaw_actions"):
            values = getattr(self, name)
            if not values or any(abs(v) > 1.0 for v in values):
                raise ValueError(f"{name} must be non-empty normalised actions in [-1, 1], got {values}")

    def candidates(self) -> np.ndarray:
        """(C, 3) float32 candidate actions."""
        grid = itertools.product(self.forward_actions, self.lateral_actions, self.yaw_actions)
        return np.array(list(grid), dtype=np.float32)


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
        straight = twist.copy()
        straight[..., 1:] = 0.0
        pose = np.repeat(env.poses[:, None], c, axis=1)
        poses = np.empty((n, cfg.horizon_steps, c, 3))
        for h in range(cfg.horizon_steps):
            pose = integrate_twist(pose, twist if h < cfg.hold_steps else straight, env.cfg.dt_s)
            poses[:, h] = pose
        ahead_s = np.repeat(np.arange(1, cfg.horizon_steps + 1) * env.cfg.dt_s, c)
        flags, occupancy = env.probe_contacts(poses.reshape(n, cfg.horizon_steps * c, 3), ahead_s)
        flags = flags.reshape(n, cfg.horizon_steps, c, 8)
        occupancy = occupancy.reshape(n, cfg.horizon_steps, c, 2)
        serious = flags[..., list(SERIOUS_COLLISIONS)].any(axis=-1)
        step_cost = (cfg.contact_cost * serious
                     + cfg.robot_offroad_cost * flags[..., COLLISION_TERMS.index("coll_off_robot")]
                     + cfg.handler_offroad_cost * flags[..., COLLISION_TERMS.index("coll_off_handler")]
                     + cfg.inner_danger_cost * occupancy[..., 0])
        weights = cfg.discount ** np.arange(cfg.horizon_steps)
        cost = np.einsum("h,nhc->nc", weights, step_cost)
        cost += cfg.slow_cost * np.abs(cands[:, 0]) + cfg.turn_cost * (cands[:, 1] ** 2 + cands[:, 2] ** 2)
        cost += cfg.change_cost * ((cands[None] - env.prev_actions[:, None]) ** 2).sum(axis=-1)
        return cost

    def act(self, obs: np.ndarray | None = None) -> np.ndarray:
        """The cheapest candidate per env (``obs`` is ignored: the expert reads the env's state)."""
        return self.candidates[self.costs().argmin(axis=1)]

    def reset(self) -> None:
        """Stateless (the previous action is the env's)."""
