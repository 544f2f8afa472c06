"""Model-predictive control over the BEV: the planner that sees only what the policy sees.

Every step it tries a fixed set of commands (forward x lateral x yaw), each held for
``hold_steps`` and then continued without lateral or yaw motion up to ``horizon_steps``, and
scores every predicted robot footprint and the handler (at the handle's offset, from the
encoders) against the newest BEV frame: a wall, object or pedestrian pixel within a body's reach is
a contact, off-road ground under its centre costs a little, and so does coming closer than
``clearance_m``. Ground outside the BEV counts as free, pedestrians as standing still. The action
is the soft-min average of the commands (weights ``exp(-cost / temperature)``), which walks more
carefully than the single cheapest command and is a smooth function of the image.

Why it exists: it keeps 91.4 % of the 500 held-out episodes free of wall, obstacle and pedestrian
contacts (at 200 px; 90.8 % at the training resolution, 40 px) where PPO's CNN plateaued at ~70 %
(``policies/README.md``), so the information is in the BEV; it is the teacher that
``milo.learn.imitate`` distils into the onboard CNN. It needs no network and runs onboard from
the same inputs as the policy (BEV, handle encoders, D-pad speed, previous command).

``RolloutConfig`` and ``candidate_poses`` are shared with the privileged simulator expert
(``milo.learn.expert``), which scores the same rollouts against the world state instead.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from milo.geometry import (
    GO2,
    LIMITS,
    RobotGeometry,
    VelocityLimits,
    action_to_twist,
    distance_to_occupied_px,
    integrate_twist,
)
from milo.rates import RATES
from milo.spec import DEFAULT_VIEWPORT_M, FRAME_STACK, Label, body_to_pixel, check_viewport, decode, metres_per_px


@dataclass(frozen=True, kw_only=True)
class RolloutConfig:
    """Candidate commands and the costs every rollout planner shares."""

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

    def command_costs(self, candidates: np.ndarray, prev_actions: np.ndarray) -> np.ndarray:
        """(N, C) cost of the commands themselves, (C, 3) shared or (N, C, 3) per env: slowing,
        turning, changing from ``prev_actions`` (N, 3)."""
        turning = candidates[..., 1] ** 2 + candidates[..., 2] ** 2
        own = self.slow_cost * np.abs(candidates[..., 0]) + self.turn_cost * turning
        return own + self.change_cost * ((candidates - prev_actions[:, None]) ** 2).sum(axis=-1)

    def weights(self) -> np.ndarray:
        """(H,) discount weight of every rollout step."""
        return self.discount ** np.arange(self.horizon_steps)


def candidate_poses(start: np.ndarray, twist: np.ndarray, config: RolloutConfig,
                    dt_s: float = RATES.policy_period_s) -> np.ndarray:
    """(N, H, C, 3) predicted poses of candidate twists (N, C, 3) from poses ``start`` (N, 3): each
    held for ``hold_steps``, then straight on at its forward speed."""
    straight = twist.copy()
    straight[..., 1:] = 0.0
    n, c = twist.shape[:2]
    pose = np.broadcast_to(np.asarray(start, dtype=np.float64)[:, None], (n, c, 3))
    out = np.empty((n, config.horizon_steps, c, 3))
    for h in range(config.horizon_steps):
        pose = integrate_twist(pose, twist if h < config.hold_steps else straight, dt_s)
        out[:, h] = pose
    return out


@dataclass(frozen=True, kw_only=True)
class BevMPCConfig(RolloutConfig):
    """``BevMPC``'s settings. Chosen on 200 validation episodes (seed 2000003, 40 px, pedestrians
    giving way; ``policies/README.md``): the cheapest command alone 80.5 %, + the clearance
    term 87 %, + the soft-min average at temperature 1: 91.5 % at 0.67 m/s, with ``slow_cost``
    2.0 instead of 1.5: 90 % at 0.71 m/s; on 500: that 90.4 % at 0.71 m/s, turns held 6 steps
    instead of 4 (the default here) 91.2 % at 0.73 m/s; seven lateral steps instead of five 93.6 %
    at 0.74 m/s (a second validation set, seed 3000003: 91.0 % against 90.2 %)."""

    lateral_actions: tuple[float, ...] = (-1.0, -0.66, -0.33, 0.0, 0.33, 0.66, 1.0)
    """Seven lateral steps (105 commands with the five yaw steps and three speeds): the side-steps
    past a wall or an obstacle in a narrow road come in finer sizes."""
    hold_steps: int = 6
    slow_cost: float = 2.0
    clearance_cost: float = 2.0
    """Per step, times how far (as a share of ``clearance_m``) a body comes within ``clearance_m`` of
    an occupied pixel."""
    clearance_m: float = 0.3
    temperature: float = 1.0
    """Soft-min temperature in cost units; 0 takes the cheapest command alone."""
    viewport_m: float = DEFAULT_VIEWPORT_M

    def __post_init__(self) -> None:
        super().__post_init__()
        check_viewport(self.viewport_m)
        if self.temperature < 0 or self.clearance_m <= 0:
            raise ValueError(f"need temperature >= 0 and clearance_m > 0, "
                             f"got {self.temperature} and {self.clearance_m}")


class BevMPC:
    """Scores candidate commands on BEV stacks; ``act`` returns (N, 3) actions in [-1, 1]."""

    def __init__(self, config: BevMPCConfig | None = None, geometry: RobotGeometry = GO2,
                 limits: VelocityLimits = LIMITS) -> None:
        self.cfg = config or BevMPCConfig()
        self.limits = limits
        self.candidates = self.cfg.candidates()
        # the footprint as three circles along the body that together cover its rectangle
        third = geometry.half_length_m / 3.0
        self._robot_centres = np.array([-2.0 * third, 0.0, 2.0 * third])
        self._robot_radius_m = math.hypot(third, geometry.half_width_m)
        self._handler_radius_m = geometry.handler_radius_m

    def costs(self, obs: np.ndarray, speed_mps: np.ndarray, handler_body_m: np.ndarray,
              prev_actions: np.ndarray, extra_actions: np.ndarray | None = None) -> np.ndarray:
        """(N, C) cost of every candidate from BEV stacks (N, 9, S, S) uint8, walking speeds (N,),
        handler positions in the body frame (N, 2) and the previous actions (N, 3); with
        ``extra_actions`` (N, K, 3) also those commands' costs, in K more columns (scored by the
        same rollouts, e.g. a student's action for ``regret``)."""
        obs = np.asarray(obs)
        if obs.ndim != 4 or obs.shape[1] != 3 * FRAME_STACK or obs.shape[2] != obs.shape[3] or obs.dtype != np.uint8:
            raise ValueError(f"obs must be (N, {3 * FRAME_STACK}, S, S) uint8 BEV stacks, got {obs.shape} {obs.dtype}")
        cfg, n, size = self.cfg, len(obs), obs.shape[-1]
        cands = np.broadcast_to(self.candidates, (n, *self.candidates.shape))
        if extra_actions is not None:
            extra = np.asarray(extra_actions, dtype=np.float32)
            if extra.ndim != 3 or extra.shape[0] != n or extra.shape[2] != 3:
                raise ValueError(f"extra_actions must be (N={n}, K, 3) actions, got {extra.shape}")
            cands = np.concatenate([cands, extra], axis=1)
        res = metres_per_px(cfg.viewport_m, size)
        labels = decode(np.moveaxis(obs[:, -3:], 1, -1))  # the newest frame
        occupied = np.isin(labels, (Label.WALL, Label.OBJECT, Label.PEDESTRIAN))
        free_m = np.stack([distance_to_occupied_px(o) * res for o in occupied])
        offroad = labels == Label.OFFROAD

        twist = action_to_twist(cands, speed_mps, self.limits)
        poses = candidate_poses(np.zeros((n, 3)), twist, cfg)  # body frame of the current pose
        cos, sin = np.cos(poses[..., 2]), np.sin(poses[..., 2])
        env = np.arange(n)[:, None, None]

        def sample(image: np.ndarray, bx: np.ndarray | float, by: np.ndarray | float, outside: float) -> np.ndarray:
            x = poses[..., 0] + cos * bx - sin * by
            y = poses[..., 1] + sin * bx + cos * by
            row, col = body_to_pixel(x, y, cfg.viewport_m, size)
            row, col = np.floor(row).astype(np.intp), np.floor(col).astype(np.intp)
            inside = (row >= 0) & (row < size) & (col >= 0) & (col < size)
            return np.where(inside, image[env, row.clip(0, size - 1), col.clip(0, size - 1)], outside)

        hx, hy = (np.asarray(handler_body_m, dtype=np.float64)[:, i, None, None] for i in (0, 1))
        gaps = [sample(free_m, bx, 0.0, np.inf) - self._robot_radius_m for bx in self._robot_centres]
        gaps.append(sample(free_m, hx, hy, np.inf) - self._handler_radius_m)
        gap = np.min(gaps, axis=0)  # (N, H, C) metres between the nearest body and occupied ground
        step = (cfg.contact_cost * (gap < 0.5 * res)
                + cfg.clearance_cost * np.clip(1.0 - gap / cfg.clearance_m, 0.0, 1.0)
                + cfg.robot_offroad_cost * sample(offroad, 0.0, 0.0, 0.0)
                + cfg.handler_offroad_cost * sample(offroad, hx, hy, 0.0))
        return np.einsum("h,nhc->nc", cfg.weights(), step) + cfg.command_costs(cands, np.asarray(prev_actions))

    def choose(self, costs: np.ndarray) -> np.ndarray:
        """(N, 3) actions from (N, C) costs: the soft-min average, or the cheapest at temperature 0."""
        if self.cfg.temperature == 0:
            return self.candidates[costs.argmin(axis=1)]
        w = np.exp(-(costs - costs.min(axis=1, keepdims=True)) / self.cfg.temperature)
        return ((w @ self.candidates) / w.sum(axis=1, keepdims=True)).astype(np.float32)

    def act(self, obs: np.ndarray, speed_mps: np.ndarray, handler_body_m: np.ndarray,
            prev_actions: np.ndarray) -> np.ndarray:
        """(N, 3) float32 actions in [-1, 1]; arguments as in ``costs``."""
        return self.choose(self.costs(obs, speed_mps, handler_body_m, prev_actions))

    def act_with_regret(self, obs: np.ndarray, speed_mps: np.ndarray, handler_body_m: np.ndarray,
                        prev_actions: np.ndarray, other_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The actions of ``act`` (N, 3) and the regret (N,) of ``other_actions`` (N, 3): how much more
        their rollout costs than the cheapest candidate's (>= 0). It marks the states where
        another driver's command (a student's) would be costly, e.g. a contact it would not foresee."""
        costs = self.costs(obs, speed_mps, handler_body_m, prev_actions, np.asarray(other_actions)[:, None])
        own = costs[:, :-1]
        regret = np.maximum(costs[:, -1] - own.min(axis=1), 0.0)
        return self.choose(own), regret.astype(np.float32)


class MeasuredState(Protocol):
    """What ``SimBevMPC`` reads of the batch it drives each step: what a robot would measure. The
    simulator's ``BatchedGuideDogEnv`` is one."""

    speed_mps: np.ndarray
    """(N,) the walking speed requested of each env, m/s."""
    handler_body: np.ndarray
    """(N, 2) each handler's body-frame position (what the handle's encoders give)."""
    prev_actions: np.ndarray
    """(N, 3) each env's previous normalised action."""


class SimBevMPC:
    """``BevMPC`` driving a batch of envs: the batch gives what the robot would measure
    (``MeasuredState``: speed request, handle offset, previous command); the evaluation's and
    imitation's actor."""

    def __init__(self, env: MeasuredState | None = None, config: BevMPCConfig | None = None) -> None:
        self.env = env
        self.planner = BevMPC(config)

    def attach(self, env: MeasuredState) -> None:
        """Drive ``env`` from now on (``milo.learn.evaluate`` attaches the env it builds)."""
        self.env = env

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(N, 3) actions for the env's BEV stacks ``obs``, from its speeds, handle offsets and last actions."""
        return self.planner.act(obs, *self._measured())

    def act_with_regret(self, obs: np.ndarray, other_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``act``'s actions and the regret of ``other_actions`` (``BevMPC.act_with_regret``)."""
        return self.planner.act_with_regret(obs, *self._measured(), other_actions)

    def _measured(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The env's speed requests, handle offsets and previous commands."""
        if self.env is None:
            raise RuntimeError("SimBevMPC has no env: pass one or call attach(env) first")
        return self.env.speed_mps, self.env.handler_body, self.env.prev_actions

    def reset(self) -> None:
        """Stateless (the previous action is the env's)."""
