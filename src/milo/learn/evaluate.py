"""Held-out evaluation of a policy on generated episodes (the training-side quality gate).

The full scenario evaluation is ``milo eval``; this is the quick check training needs: N
generated episodes from a seed training never uses, rendered at the contract's 200 px, the
policy's deterministic action, the default walking speed, pedestrians giving way (the
simulator's default; ``pedestrians_give_way=False`` is the harder variant where everyone walks
blind), the handler who follows (``handler_model="follow"``, the simulator's default, in worlds
whose generator leaves the pair a passage; ``"rigid"`` is the paper's fixed handler in the paper's
worlds, the benchmark every shipped policy's figures up to v10 were measured on). An episode
*succeeds* when neither robot nor handler touches a wall, an obstacle or a pedestrian at any step
(off-road is not a collision: the paper scores it as a soft -0.1 penalty, and it is reported on its
own). Episodes run their full 100 steps: evaluation never ends an episode at a contact.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from milo.sim.env import handler_overrides, make_vec_env
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS

HELDOUT_SEED = 1_000_003
"""Root seed of the held-out worlds; training seeds envs with the run's ``seed`` (small
integers), and ``numpy.random.SeedSequence`` gives unrelated streams for different roots."""

VALIDATION_SEEDS: tuple[int, ...] = (2_000_003, 3_000_003, 4_000_003, 5_000_003)
"""Root seeds of the validation worlds that checkpoints are chosen on (``milo train --validate``),
so that the held-out figure of the chosen one stays unbiased. Four sets of 500: at ~88 % one set's
standard error is ~1.5 points and the four sets of one policy spread over up to 5 points."""


class Actor(Protocol):
    """What evaluation needs of a policy (``milo.nav.policy.Policy`` is one). An actor with an
    ``attach(env)`` method is handed the evaluation's env before the first step."""

    def act(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


@dataclass(frozen=True, kw_only=True)
class EvalResult:
    """Episode-level figures of one evaluation."""

    episodes: int
    collision_free_rate: float
    """Share of episodes with no wall, obstacle or pedestrian collision of robot or handler (the
    held-out quality; ``milo eval``'s ``success_rate`` also asks for the goal, on scenarios)."""
    success_incl_handler_offroad_rate: float
    """Stricter: also no handler off-road step."""
    collision_rates: dict[str, float]
    """Per ``COLLISION_TERMS`` name: share of episodes with at least one such step."""
    collision_step_rates: dict[str, float]
    """Per name: share of all steps with that collision."""
    mean_forward_mps: float
    """Mean commanded forward speed over all steps."""
    mean_steps: float
    seed: int
    obs_size_px: int
    pedestrians_give_way: bool = True
    handler_model: str = "follow"
    """``follow`` or ``rigid`` (``SimConfig.handler_model``)."""
    failed_episodes: tuple[int, ...] = ()
    """Indices, in the fixed episode order, of the episodes with a wall, obstacle or pedestrian
    collision (those ``collision_free_rate`` counts against): the same index is the same world for every
    actor evaluated with this seed and ``num_envs``, so two controllers can be compared episode by
    episode (which failures they share)."""

    @property
    def success_rate(self) -> float:
        """The old name of ``collision_free_rate``, kept while the docs and callers move."""
        return self.collision_free_rate

    def to_dict(self) -> dict[str, Any]:
        """The fields, and ``success_rate`` under its old name."""
        return {**asdict(self), "success_rate": self.collision_free_rate}


def evaluate(
    policy: Actor, *, num_episodes: int = 500, seed: int = HELDOUT_SEED, num_envs: int = 50,
    obs_size_px: int = 200, viewport_m: float = 4.0, pedestrians_give_way: bool = True,
    handler_model: str = "follow",
) -> EvalResult:
    """Run ``num_episodes`` generated episodes (the first ones of each env slot, in a fixed order)."""
    if num_episodes < 1 or num_envs < 1:
        raise ValueError("num_episodes and num_envs must be positive")
    num_envs = min(num_envs, num_episodes)
    per_env = -(-num_episodes // num_envs)
    overrides: dict[str, Any] = {} if pedestrians_give_way else {"pedestrian_avoidance": None}
    overrides.update(handler_overrides(handler_model))
    env = make_vec_env(num_envs, seed=seed, viewport_m=viewport_m, obs_size_px=obs_size_px, **overrides)
    obs, _ = env.reset()
    attach = getattr(policy, "attach", None)
    if attach is not None:  # a privileged actor (milo.learn.expert) reads the env's state
        attach(env)
    policy.reset()
    n_terms = len(COLLISION_TERMS)
    hit = np.zeros((num_envs, per_env, n_terms), dtype=bool)
    steps = np.zeros((num_envs, per_env), dtype=np.int64)
    coll_steps = np.zeros((num_envs, per_env, n_terms), dtype=np.int64)
    fwd_sum = np.zeros((num_envs, per_env))
    episode = np.zeros(num_envs, dtype=np.int64)
    rows = np.arange(num_envs)
    while (episode < per_env).any():
        actions = policy.act(obs)
        obs, _, terminated, truncated, info = env.step(actions)
        live = episode < per_env
        r, k = rows[live], episode[live]
        coll = info["collisions"][live]
        hit[r, k] |= coll
        coll_steps[r, k] += coll
        steps[r, k] += 1
        fwd_sum[r, k] += info["twist"][live, 0]
        episode += terminated | truncated
    # fixed order: every slot's first episode, then every slot's second, ...
    hit_f, steps_f, cs_f, fwd_f = (np.swapaxes(a, 0, 1).reshape(-1, *a.shape[2:])[:num_episodes]
                                   for a in (hit, steps, coll_steps, fwd_sum))
    serious = hit_f[:, list(SERIOUS_COLLISIONS)].any(axis=1)
    handler_off = hit_f[:, COLLISION_TERMS.index("coll_off_handler")]
    total_steps = steps_f.sum()
    return EvalResult(
        episodes=num_episodes,
        collision_free_rate=float(1.0 - serious.mean()),
        success_incl_handler_offroad_rate=float(1.0 - (serious | handler_off).mean()),
        collision_rates={n: float(hit_f[:, j].mean()) for j, n in enumerate(COLLISION_TERMS)},
        collision_step_rates={n: float(cs_f[:, j].sum() / total_steps) for j, n in enumerate(COLLISION_TERMS)},
        mean_forward_mps=float(fwd_f.sum() / total_steps),
        mean_steps=float(steps_f.mean()),
        seed=seed,
        obs_size_px=obs_size_px,
        pedestrians_give_way=pedestrians_give_way,
        handler_model=handler_model,
        failed_episodes=tuple(int(i) for i in np.flatnonzero(serious)),
    )


class ZeroPolicy:
    """Walks straight at the default speed: the reference every trained policy must beat."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((len(obs), 3), dtype=np.float32)

    def reset(self) -> None:
        """Stateless."""
