"""Closed-loop evaluation: controller -> safety filter -> simulator, the episodes of a scenario
stepped together as one batch of envs (one policy call per step for all of them).

A scenario's ``episodes`` run as envs of one batched simulator seeded with ``seed`` (batches of
at most ``max_batch``, the k-th seeded ``seed + k * max_batch``); the simulator's
``ScenarioVariation`` jitters start pose and pedestrian timing and the handle angles are sampled
per env, so two controllers evaluated with the same seed and episode count meet the same
situations. An episode whose controller fails (a NaN command, an exception) is recorded as a
failed episode with its error; the others run on and keep their results.

The handler's commands: each episode feeds its scenario's ``dpad`` presses, at their times from the
episode's start, through the runtime's ``DpadStateMachine`` (the one ``milo guide`` uses), so the
controller gets the walking speed and pending turn the handler asked for, a pause stands the
robot still, a controller that takes the turn clears the request and one that cannot take turn
requests has it cancelled, as on the robot; the machine's transitions are in the episode record.

The actuator: the simulator's training action space keeps the robot walking (forward speed
0.4-1.4 m/s at 0.9 m/s), which would make the safety filter's stop unreachable. The evaluation
runs the simulator with ``EVAL_ACTUATOR``, whose forward range is 0-1.8 m/s, and converts each
filtered twist to that action space; the policy's own twist is computed with the scaling it was
trained with (``PolicyController``), so it commands exactly what it did in training.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from milo.eval.controllers import Controller, StepContext
from milo.eval.metrics import EpisodeTrace, episode_metrics, summarize
from milo.eval.scene import LidarConfig, SceneGeometry
from milo.geometry import VelocityLimits
from milo.nav.safety import SafetyConfig, SafetyFilter
from milo.rates import RATES
from milo.runtime.dpad import DpadStateMachine, Transition
from milo.sim.env import BatchedGuideDogEnv, make_vec_env
from milo.sim.rewards import COLLISION_TERMS
from milo.sim.truth import ground_truth_map
from milo.world.model import World

if TYPE_CHECKING:
    from milo.scale.executor import Executor, Shared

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
    """Seed of each scenario's batch of episodes (see the module docstring)."""
    max_batch: int = 16
    """Episodes stepped together at most (memory: two 9 x 200 x 200 frames stacks per episode)."""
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
    handler_model: str = "follow"
    """The simulated handler (``SimConfig.handler_model``): ``follow`` (default) or the paper's ``rigid``
    one, the handler the scenario suite's figures up to v10 were measured with."""


def twist_to_action(twist: np.ndarray, env: BatchedGuideDogEnv, index: int = 0) -> np.ndarray:
    """Inverse of ``env.action_to_twist`` for env ``index``, clipped to [-1, 1]: (3,) float32."""
    lim = env.cfg.limits
    scale = float(env.speed_mps[index]) / lim.target_forward_mps
    t = np.asarray(twist, dtype=np.float64) / scale
    a = np.array([(t[0] - lim.target_forward_mps) / lim.forward_action_scale_mps,
                  t[1] / lim.max_lateral_mps, t[2] / lim.max_yaw_radps])
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def _time_limit_s(world: World | None, cfg: EvalConfig) -> float:
    """An episode's time limit: the scenario's, or for a generated world ``generated_time_factor``
    times the goal distance's walking time."""
    if world is not None:
        return world.time_limit_s
    from milo.sim.generate import WorldGenConfig

    walk_s = WorldGenConfig().goal_distance_m / (cfg.speed_mps or EVAL_ACTUATOR.target_forward_mps)
    return cfg.generated_time_factor * walk_s


def _make_env(world: World | None, count: int, cfg: EvalConfig) -> BatchedGuideDogEnv:
    from milo.sim.env import handler_overrides

    overrides: dict = handler_overrides(cfg.handler_model)
    if world is None:
        overrides["episode_steps"] = int(math.ceil(_time_limit_s(None, cfg) / RATES.policy_period_s))
    # autoreset: an episode that ends is reset and ignored while the others run on
    return make_vec_env(count, seed=cfg.seed, scenario=world, viewport_m=cfg.viewport_m, autoreset=True,
                        end_at_goal=True, limits=cfg.actuator, **overrides)


def _record(trace: EpisodeTrace, end: str, speed_mps: float, cfg: EvalConfig,
            transitions: list[Transition] | None = None) -> dict:
    record = {"status": "ok", "error": None, "end": end, "speed_mps": speed_mps, **episode_metrics(trace),
              "dpad": [[round(t.t_s, 2), t.kind, t.text] for t in transitions or []]}
    if cfg.keep_trajectories:
        record["trajectory"] = {
            "dt_s": trace.dt_s,
            "robot": np.round(np.array(trace.robot_pose), 3).tolist(),
            "handler": np.round(np.array(trace.handler_xy), 3).tolist(),
            "collisions": [[int(i), COLLISION_TERMS[k]] for i, k in np.argwhere(np.array(trace.collisions))],
            "pedestrians": np.round(np.array(trace.pedestrians), 3).tolist(),
        }
    return record


def _commands(controller: Controller, obs: np.ndarray, ctxs: list[StepContext]) -> tuple[np.ndarray, dict]:
    """Twists for the running episodes, and {position: error} for those whose controller failed
    (non-finite output or an exception); a failing batch is retried episode by episode so that
    only the bad episodes fail."""
    def check(twist: np.ndarray, ctx: StepContext) -> None:
        if twist.shape != (3,) or not np.isfinite(twist).all():
            raise FloatingPointError(f"controller {controller.name!r} returned {twist!r} at t = {ctx.t_s:.2f} s: "
                                     "expected 3 finite numbers (forward_mps, lateral_mps, yaw_radps)")

    try:
        twists = np.asarray(controller.command(obs, ctxs), dtype=np.float64)
        for t, c in zip(twists, ctxs, strict=True):
            check(t, c)
        return twists, {}
    except Exception:  # find the bad episodes below
        pass
    twists, errors = np.zeros((len(ctxs), 3)), {}
    for j, ctx in enumerate(ctxs):
        try:
            twist = np.asarray(controller.command(obs[j: j + 1], [ctx]), dtype=np.float64).reshape(-1)
            check(twist, ctx)
            twists[j] = twist
        except Exception as e:  # recorded as this episode's failure
            errors[j] = e
    return twists, errors


def run_batch(controller: Controller, env: BatchedGuideDogEnv, cfg: EvalConfig, safety: SafetyFilter,
              on_done: Callable[[], object] | None = None) -> list[dict]:
    """One episode per env of ``env``, stepped together; returns one record per episode (and calls
    ``on_done`` as each ends). An episode whose controller fails is recorded with its error; the
    others run to their end."""
    n = env.num_envs
    obs, _ = env.reset(seed=cfg.seed)
    if cfg.speed_mps is not None:
        env.set_speed(cfg.speed_mps)
    controller.reset(n)
    truths = [ground_truth_map(env, e) for e in range(n)]
    scenes = [SceneGeometry(t.grid, t.origin_xy_m, t.res_m, t.obstacles, env.cfg.geometry, cfg.lidar) for t in truths]
    traces = [EpisodeTrace(dt_s=env.cfg.dt_s) for _ in range(n)]
    records: list[dict | None] = [None] * n
    flags = env.reward_features()[0].astype(bool)
    for e in range(n):
        _sample(traces[e], scenes[e], env.poses[e], env.handlers[e, :2], env.peds[e], flags[e], False)
    steps = env.max_steps if cfg.max_steps is None else min(env.max_steps, cfg.max_steps)
    speeds = env.speed_mps.copy()
    machines = [DpadStateMachine(float(speeds[e]), paused=False) for e in range(n)]
    presses = [sorted(env.worlds[e].dpad, key=lambda p: p.t_s) for e in range(n)]
    said: list[list[Transition]] = [[] for _ in range(n)]
    waiting: dict[int, str] = {}
    for _ in range(steps):
        running = [e for e in range(n) if records[e] is None]
        if not running:
            break
        for e in running:
            _handler_commands(float(env.t_s[e]), machines[e], presses[e], said[e], controller)
            speeds[e] = machines[e].speed_mps
        if (env.speed_mps != speeds).any():
            env.set_speed(speeds)
        ctxs = [StepContext(env=e, pose=env.poses[e].copy(), t_s=float(env.t_s[e]), speed_mps=float(speeds[e]),
                            scene=scenes[e], peds=env.peds[e].copy(), turn=machines[e].turn) for e in running]
        twists, errors = _commands(controller, obs[running], ctxs)
        for j, e in enumerate(running):
            t_s = float(env.t_s[e])
            if e in getattr(controller, "taken", ()):
                said[e] += machines[e].turn_taken(t_s)
            why = getattr(controller, "waiting", {}).get(e)
            if why is not None and waiting.get(e) != why:
                said[e].append(Transition(t_s=t_s, kind="turn", text=f"waiting: {why}"))
            if why is None:
                waiting.pop(e, None)
            else:
                waiting[e] = why
            if not machines[e].moving:
                twists[j] = 0.0
        actions = np.zeros((n, 3), dtype=np.float32)
        decisions = {}
        for j, e in enumerate(running):
            if j in errors:
                records[e] = _failed(errors[j])
                if on_done:
                    on_done()
                continue
            decisions[e] = safety.filter_verbose(twists[j], scenes[e].lidar_points(ctxs[j].pose, ctxs[j].peds))
            actions[e] = twist_to_action(decisions[e].command, env, e)
        obs, _, terminated, truncated, info = env.step(actions)
        for e, decision in decisions.items():
            trace = traces[e]
            trace.command.append(info["twist"][e].copy())
            trace.interventions.append(decision.interventions)
            goal = bool(info["goal_reached"][e])
            done = bool(terminated[e] or truncated[e])
            _sample(trace, scenes[e], info["pose"][e], info["handler_xy"][e], info["pedestrians"][e],
                    info["collisions"][e], goal)
            if done:
                end = "goal" if goal else "left_map" if info["left_map"][e] else "time_limit"
                records[e] = _record(trace, end, float(speeds[e]), cfg, said[e])
                if on_done:
                    on_done()
    for _ in range(sum(r is None for r in records)):
        if on_done:
            on_done()
    return [r if r is not None else _record(traces[e], "step_cap", float(speeds[e]), cfg, said[e])
            for e, r in enumerate(records)]


def _handler_commands(t_s: float, machine: DpadStateMachine, presses: list, said: list[Transition],
                      controller: Controller) -> None:
    """Feed an episode's D-pad presses due by ``t_s`` through its state machine (popping them from
    ``presses``, adding its transitions to ``said``); a pending turn that ``controller`` cannot take is
    cancelled, saying why."""
    while presses and presses[0].t_s <= t_s + 1e-9:
        said += machine.press(presses.pop(0).button, t_s)
    if machine.turn != "none" and not getattr(controller, "takes_turn_requests", False):
        said += machine.cancel_turn(t_s, f"the {controller.name} controller cannot take turn requests")


def _sample(trace: EpisodeTrace, scene: SceneGeometry, pose: np.ndarray, handler: np.ndarray, peds: np.ndarray,
            collisions: np.ndarray, goal: bool) -> None:
    trace.add_sample(pose, handler, scene.clearances(pose, handler, peds), collisions,
                     scene.on_walkable(np.stack([pose[:2], handler])), goal, peds)


def _failed(error: BaseException) -> dict:
    return _failed_text(f"{type(error).__name__}: {error}")


def _failed_text(error: str) -> dict:
    return {"status": "error", "error": error, "success": False, "goal_reached": False}


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


@dataclass(frozen=True, kw_only=True)
class BatchJob:
    """One batch of one scenario's episodes: the unit an evaluation runs, in this process or as a
    Ray task, through ``run_job`` either way."""

    world: World | None
    """The scenario; None = generated worlds."""
    first: int
    """Index of the batch's first episode among its scenario's."""
    size: int
    cfg: EvalConfig
    """The run's configuration with the batch's seed."""
    controller: Shared[Controller]


def run_job(job: BatchJob, on_done: Callable[[], object] | None = None) -> list[dict]:
    """The records of a batch's episodes (``on_done`` called as each ends); a world the simulator
    refuses fails its episodes, not the run."""
    safety = SafetyFilter(job.cfg.safety)
    try:
        env = _make_env(job.world, job.size, job.cfg)
        records = run_batch(job.controller.get(), env, job.cfg, safety, on_done=on_done)
    except Exception as e:  # recorded as the batch's failure
        records = [_failed(e) for _ in range(job.size)]
    return [{"episode": job.first + i, "batch_seed": job.cfg.seed, **r} for i, r in enumerate(records)]


def run_eval(
    controller: Controller,
    scenarios: list[tuple[str, World]],
    cfg: EvalConfig,
    generated: int = 0,
    progress: bool = True,
    meta: dict | None = None,
    executor: Executor | None = None,
) -> dict:
    """Run every scenario ``cfg.episodes`` times and ``generated`` generated episodes; the result
    dict (JSON-ready) holds per-episode records, per-scenario summaries and the overall summary.
    The batches run on ``executor`` (default: this process); the records do not depend on which.
    A batch whose task fails (its Ray worker died twice) is recorded as failed episodes."""
    from tqdm import tqdm

    from milo.scale.executor import LocalExecutor, TaskFailure

    executor = executor or LocalExecutor()
    named: list[tuple[str, World | None, int]] = [(n, w, cfg.episodes) for n, w in scenarios]
    if generated:
        named.append((GENERATED, None, generated))
    shared = executor.share(controller)
    keys: list[str] = []
    jobs: list[BatchJob] = []
    for name, world, count in named:
        key = name if name not in keys else f"{name}#{len(set(keys))}"
        for first in range(0, count, cfg.max_batch):
            jobs.append(BatchJob(world=world, first=first, size=min(cfg.max_batch, count - first),
                                 cfg=dataclasses.replace(cfg, seed=cfg.seed + first), controller=shared))
            keys.append(key)
    bar = tqdm(total=sum(j.size for j in jobs), desc=f"eval {controller.name}", unit="ep", disable=not progress)
    if isinstance(executor, LocalExecutor):  # episode by episode; a remote batch reports when it ends
        outputs = executor.map(functools.partial(run_job, on_done=lambda: bar.update(1)), jobs)
    else:  # the longest batches first, so that the last to end are short ones; results keep their order
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].size * _time_limit_s(jobs[i].world, jobs[i].cfg))
        done = executor.map(run_job, [jobs[i] for i in order], on_result=lambda k, _: bar.update(jobs[order[k]].size))
        outputs = [done[order.index(i)] for i in range(len(jobs))]
    bar.close()
    results: dict[str, dict] = {}
    for key, job, out in zip(keys, jobs, outputs, strict=True):
        if isinstance(out, TaskFailure):
            out = [{"episode": job.first + i, "batch_seed": job.cfg.seed, **_failed_text(out.error)}
                   for i in range(job.size)]
        results.setdefault(key, {"episodes": []})["episodes"] += out
    for r in results.values():
        r["summary"] = summarize(r["episodes"])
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
                   "lidar": dataclasses.asdict(cfg.lidar), "max_steps": cfg.max_steps,
                   "handler_model": cfg.handler_model},
        **executor.describe(),
        **(meta or {}),
        "scenarios": {k: {"summary": r["summary"], "episodes": r["episodes"]} for k, r in results.items()},
        "overall": summarize(everything),
    }
