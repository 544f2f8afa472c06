"""The 14 reward terms of the paper (appendix "Reinforcement Learning") and one of milo's
(``ahead_contact``, off by default), each reported on its own.

Choices where the paper leaves room (also in the README):
- ``vel`` compares the *summed* forward speed (default speed + scaled forward action) with the
  0.9 m/s target. Read literally ("the forward velocity component of the policy's action
  output") the raw action would be pushed to 0.9 m/s on top of the default, i.e. 1.8 m/s,
  which contradicts the stated purpose of keeping a comfortable 0.9 m/s walk.
- ``lat``, ``yaw`` and ``jerk`` use the normalised actions in [-1, 1]: the lateral and yaw
  actions are already v/v_max, and ``jerk`` is then independent of the action scaling.
  The first step of an episode has no previous action and no jerk.
- Collision terms are binary per step (1 while overlapping); off-road is measured against
  the true path, not the noise-gapped walkable layer the policy sees.
- ``ahead_contact`` (not in the paper; coefficient 0, so the paper's reward is unchanged unless
  a run sets it): the share of the look-ahead times ``ahead_horizons_s`` at which robot or
  handler would touch a wall, obstacle or pedestrian if the robot went on straight at this
  step's forward speed. The collision terms only speak at the contact; this one speaks while a
  contact can still be avoided, by stepping aside or slowing down (see ``policies/README.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COLLISION_TERMS: tuple[str, ...] = (
    "coll_off_robot", "coll_wall_robot", "coll_obst_robot", "coll_ped_robot",
    "coll_off_handler", "coll_wall_handler", "coll_obst_handler", "coll_ped_handler",
)
"""Names of the 8 binary collision terms, in the column order of the collision flags."""

SERIOUS_COLLISIONS: tuple[int, ...] = tuple(k for k, n in enumerate(COLLISION_TERMS) if not n.startswith("coll_off"))
"""Columns of the wall, obstacle and pedestrian collisions of robot and handler: the contacts
that make an episode fail ("collision-free" excludes off-road, which the paper scores as a soft
-0.1 penalty)."""

PAPER_TERMS: tuple[str, ...] = (*COLLISION_TERMS, "vel", "lat", "yaw", "jerk", "inner_danger", "outer_danger")
"""The paper's 14 reward terms."""

TERMS: tuple[str, ...] = (*PAPER_TERMS, "ahead_contact")
"""All reward terms: the paper's 14 and milo's look-ahead term."""

_PAPER_COEFFS = {
    "coll_off": -0.1, "coll_wall": -4.0, "coll_obst": -2.0, "coll_ped": -3.0,
    "vel": 2.0, "lat": -0.1, "yaw": -0.1, "jerk": -0.1, "inner_danger": -2.0, "outer_danger": 1.0,
    "ahead_contact": 0.0,
}


def _default_coeffs() -> dict[str, float]:
    out = {}
    for name in TERMS:
        key = name.rsplit("_", 1)[0] if name.startswith("coll_") else name
        out[name] = _PAPER_COEFFS[key]
    return out


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Reward coefficients and shape parameters (paper defaults)."""

    coeffs: dict[str, float] = field(default_factory=_default_coeffs)
    """Coefficient per term name in ``TERMS``."""
    vel_target_mps: float = 0.9
    vel_sigma_mps: float = 0.3
    inner_radius_m: float = 0.6
    outer_radius_m: float = 1.2
    ahead_horizons_s: tuple[float, ...] = (0.5, 1.0, 1.5)
    """Look-ahead times of ``ahead_contact`` (0.45-1.35 m at 0.9 m/s, inside the BEV's 2 m ahead)."""

    def __post_init__(self) -> None:
        missing = set(TERMS) - set(self.coeffs)
        unknown = set(self.coeffs) - set(TERMS)
        if missing or unknown:
            raise ValueError(f"reward coeffs: missing {sorted(missing)}, unknown {sorted(unknown)}")
        if not self.ahead_horizons_s or any(not t > 0 for t in self.ahead_horizons_s):
            raise ValueError(f"ahead_horizons_s must be positive times, got {self.ahead_horizons_s}")


def reward_terms(
    cfg: RewardConfig,
    actions: np.ndarray,
    prev_actions: np.ndarray,
    has_prev: np.ndarray,
    forward_mps: np.ndarray,
    vel_target_mps: np.ndarray,
    collisions: np.ndarray,
    occupancy: np.ndarray,
    ahead_contact: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Raw (unweighted) value of every term, each (N,) float32.

    ``collisions`` (N, 8) flags in ``COLLISION_TERMS`` order; ``occupancy`` (N, 2) the inner and
    outer danger-zone occupancies in [0, 1]; ``vel_target_mps`` the per-env target speed;
    ``ahead_contact`` (N,) the look-ahead contact share in [0, 1], None when not computed (zeros).
    """
    raw: dict[str, np.ndarray] = {}
    for k, name in enumerate(COLLISION_TERMS):
        raw[name] = collisions[:, k].astype(np.float32)
    raw["vel"] = np.exp(-((forward_mps - vel_target_mps) ** 2) / cfg.vel_sigma_mps**2).astype(np.float32)
    raw["lat"] = (actions[:, 1] ** 2).astype(np.float32)
    raw["yaw"] = (actions[:, 2] ** 2).astype(np.float32)
    raw["jerk"] = np.where(has_prev, ((actions - prev_actions) ** 2).sum(axis=1), 0.0).astype(np.float32)
    raw["inner_danger"] = occupancy[:, 0].astype(np.float32)
    raw["outer_danger"] = (1.0 - occupancy[:, 1]).astype(np.float32)
    raw["ahead_contact"] = (np.zeros(len(actions)) if ahead_contact is None else ahead_contact).astype(np.float32)
    return raw


def weigh(cfg: RewardConfig, raw: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(total reward, weighted terms); the weighted terms sum exactly to the total."""
    weighted = {name: (cfg.coeffs[name] * raw[name]).astype(np.float32) for name in TERMS}
    total = np.zeros_like(raw["vel"])
    for name in TERMS:
        total += weighted[name]
    return total, weighted
