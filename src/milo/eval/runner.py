"""Closed-loop evaluation: controller -> safety filter -> simulator, episode by episode.

Each scenario runs ``episodes`` times with seeds ``seed, seed + 1, ...`` (the simulator's
``ScenarioVariation`` jitters start pose and pedestrian timing, the handle angles are sampled),
so two controllers evaluated with the same seed meet the same situations. An episode that
raises (a NaN command, a broken policy) is recorded as a failed episode with its error; the
others keep their results.

The actuator: the simulator's training action space keeps the robot walking (forward speed
0.4-1.4 m/s at 0.9 m/s), which would make the safety filter's stop unreachable. The evaluation
runs the simulator with ``EVAL_ACTUATOR``, whose forward range is 0-1.8 m/s, and converts each
filtered twist to that action space; the policy's own twist is computed with the scaling it was
trained with (``PolicyController``), so it commands exactly what it did in training.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from milo.eval.controllers import Controller, StepContext
from milo.eval.metrics import EpisodeTrace, episode_metrics, summarize
from milo.eval.scene import LidarConfig, SceneGeometry
from milo.geometry import VelocityLimits
from milo.nav.safety import SafetyConfig, SafetyFilter
from milo.rates import RATES
from milo.sim.env import BatchedGuideDogEnv, make_vec_env
from milo.sim.rewards import COLLISION_TERMS
from milo.world.model import World

EVAL_ACTUATOR = VelocityLimits(forward_action_scale_mps=0.9)
"""Training limits except the forward range, 0-1.8 m/s at 0.9 m/s, so the robot can stop."""

SCHEMA = "milo.eval/1"
GENERATED = "generated"
"""Scenario name of procedurally generated episodes (``--generated K``)."""


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """How the evaluation runs."""

    episodes: int = 3
    """Runs per scenario."""
    seed: int = 0
    """Episode i of every scenario uses seed ``seed + i``."""
    speed_mps: float | None = None
    """Walking speed; None = each scenario's ``speed_mps`` (0.9 m/s for generated worlds)."""
    max_steps: int | None = None
    """Cap on steps per episode (smoke tests); None = the scenario's time limit."""
    viewport_m: float = 4.0
    generated_time_factor: float = 2.0
    """Generated episodes last this many times the goal distance's walking time."""
    keep_trajectories: bool = True
    """Store robot and handler trajectories in each episode record (for the report's pictures)."""
    actuator: VelocityLimits = EVAL_ACTUATOR
    safety: SafetyConfig = field(default_factory=lambda: SafetyConfig(control_period_s=RATES.policy_period_s))
    """The onboard filter's defaults, except that its yaw look-ahead covers the simulator's step:
    the sim holds each command for one policy period (0.25 s), not one 10 Hz control period."""
    lidar: LidarConfig = field(default_factory=LidarConfig)


def twist_to_action(twist: np.ndarray, env: BatchedGuideDogEnv) -> np.ndarray:
    """Inverse of ``env.action_to_twist`` for env 0, clipped to [-1, 1]: (3,) float32."""
    lim = env.cfg.limits
    scale = float(env.speed_mps[0]) / lim.target_forward_mps
    t = np.asarray(twist, dtype=np.float64) / scale
    a = np.array([(t[0] - lim.target_forward_mps) / lim.forward_action_scale_mps,
                  t[1] / lim.max_lateral_mps, t[2] / lim.max_yaw_radps])
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def _make_env(world: World | None, cfg: EvalConfig) -> BatchedGuideDogEnv:
    overrides: dict = {}
    if world is None:
        from milo.sim.generate import WorldGenConfig

        speed = cfg.speed_mps or EVAL_ACTUATOR.target_forward_mps
        walk_s = WorldGenConfig().goal_distance_m / speed
        overrides["episode_steps"] = int(math.ceil(cfg.generated_time_factor * walk_s / RATES.policy_period_s))
    return make_vec_env(1, seed=cfg.seed, scenario=world, viewport_m=cfg.viewport_m, autoreset=False,
                        end_at_goal=True, limits=cfg.actuator, **overrides)


def _scene(env: BatchedGuideDogEnv, cfg: EvalConfig) -> SceneGeometry:
    return SceneGeometry(env.grids[0], env.grid_origins[0], env.cfg.map_res_m,
                         env.obstacles[0, : env.n_obstacles[0]], env.cfg.geometry, cfg.lidar)


def _sample(trace: EpisodeTrace, env: BatchedGuideDogEnv, scene: SceneGeometry, collisions: np.ndarray,
            goal: bool) -> None:
    pose, handler = env.poses[0], env.handlers[0, :2]
    trace.add_sample(pose, handler, scene.clearances(pose, handler, env.peds[0]), collisions,
                     scene.on_walkable(np.stack([pose[:2], handler])), goal)


def run_episode(controller: Controller, env: BatchedGuideDogEnv, seed: int, cfg: EvalConfig,
                safety: SafetyFilter) -> dict:
    """One episode; returns its metrics record (raises on a controller or simulator failure)."""
    obs, _ = env.reset(seed=seed)
    if cfg.speed_mps is not None:
        env.set_speed(cfg.speed_mps)
    controller.reset()
    scene = _scene(env, cfg)
    trace = EpisodeTrace(dt_s=env.cfg.dt_s)
    _sample(trace, env, scene, env.reward_features()[0][0].astype(bool), False)
    steps = env.max_steps if cfg.max_steps is None else min(env.max_steps, cfg.max_steps)
    end, clipped = "step_cap", 0
    for _ in range(steps):
        pose = env.poses[0].copy()
        ctx = StepContext(pose=pose, t_s=float(env.t_s[0]), speed_mps=float(env.speed_mps[0]), scene=scene,
                          peds=env.peds[0].copy())
        twist = np.asarray(controller.command(obs[0], ctx), dtype=np.float64)
        if twist.shape != (3,) or not np.isfinite(twist).all():
            raise FloatingPointError(f"controller {controller.name!r} returned {twist!r} at t = {ctx.t_s:.2f} s: "
                                     "expected 3 finite numbers (forward_mps, lateral_mps, yaw_radps)")
        decision = safety.filter_verbose(twist, scene.lidar_points(pose, env.peds[0]))
        action = twist_to_action(decision.command, env)
        obs, _, terminated, truncated, info = env.step(action[None])
        executed = info["twist"][0]
        clipped += int(not np.allclose(executed, decision.command, atol=1e-6))
        trace.command.append(executed.copy())
        trace.interventions.append(decision.interventions)
        goal = bool(info["goal_reached"][0])
        _sample(trace, env, scene, info["collisions"][0], goal)
        if terminated[0] or truncated[0]:
            end = "goal" if goal else "left_map" if info["left_map"][0] else "time_limit"
            break
    record = {"status": "ok", "error": None, "end": end, "actuator_clipped_steps": clipped,
              "speed_mps": float(env.speed_mps[0]), **episode_metrics(trace)}
    if cfg.keep_trajectories:
        record["trajectory"] = {
            "dt_s": trace.dt_s,
            "robot": np.round(np.array(trace.robot_pose), 3).tolist(),
            "handler": np.round(np.array(trace.handler_xy), 3).tolist(),
            "collisions": [[int(i), COLLISION_TERMS[k]] for i, k in np.argwhere(np.array(trace.collisions))],
        }
    return record


def _failed(error: BaseException, **extra: object) -> dict:
    return {"status": "error", "error": f"{type(error).__name__}: {error}", "success": False,
            "goal_reached": False, **extra}


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def run_eval(
    controller: Controller,
    scenarios: list[tuple[str, World]],
    cfg: EvalConfig,
    generated: int = 0,
    progress: bool = True,
    meta: dict | None = None,
) -> dict:
    """Run every scenario ``cfg.episodes`` times and ``generated`` generated episodes; the result
    dict (JSON-ready) holds per-episode records, per-scenario summaries and the overall summary."""
    from tqdm import tqdm

    jobs: list[tuple[str, World | None, int]] = [(n, w, cfg.episodes) for n, w in scenarios]
    if generated:
        jobs.append((GENERATED, None, generated))
    safety = SafetyFilter(cfg.safety)
    results: dict[str, dict] = {}
    bar = tqdm(total=sum(j[2] for j in jobs), desc=f"eval {controller.name}", unit="ep", disable=not progress)
    for name, world, count in jobs:
        key = name if name not in results else f"{name}#{len(results)}"
        episodes: list[dict] = []
        try:
            env = _make_env(world, cfg)
        except Exception as e:  # a world the simulator refuses fails its episodes, not the run
            env, env_error = None, e
        for i in range(count):
            seed = cfg.seed + i
            if env is None:
                record = _failed(env_error, episode=i, seed=seed)
            else:
                try:
                    record = {"episode": i, "seed": seed, **run_episode(controller, env, seed, cfg, safety)}
                except Exception as e:  # one bad episode is a recorded failure, never a lost run
                    record = _failed(e, episode=i, seed=seed)
            episodes.append(record)
            bar.update(1)
        results[key] = {"summary": summarize(episodes), "episodes": episodes}
    bar.close()
    everything = [e for r in results.values() for e in r["episodes"]]
    return {
        "schema": SCHEMA,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "commit": _commit(),
        "controller": controller.name,
        "speed_mps": cfg.speed_mps,
        "episodes_per_scenario": cfg.episodes,
        "generated": generated,
        "seed": cfg.seed,
        "config": {"safety": dataclasses.asdict(cfg.safety), "actuator": dataclasses.asdict(cfg.actuator),
                   "lidar": dataclasses.asdict(cfg.lidar), "max_steps": cfg.max_steps},
        **(meta or {}),
        "scenarios": results,
        "overall": summarize(everything),
    }
