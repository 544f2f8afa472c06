"""The batched BEV guide-dog environment.

Contract (see also ``milo.spec``):
- observations (N, 9, H, W) uint8: the last 3 RGB BEV frames, oldest first; H = W =
  ``obs_size_px`` (200 per the contract; training may render smaller, see ``SimConfig``);
- actions (N, 3) float32 in [-1, 1]: forward (added to the default speed), lateral and yaw,
  scaled by ``VelocityLimits``; anything outside [-1, 1] or non-finite is rejected;
- one step = one policy period (0.25 s); an episode is ``episode_steps`` steps; ``terminated``
  when the robot leaves the map (or reaches the goal with ``end_at_goal``, or makes a contact
  named in ``terminate_on``), ``truncated`` at the step limit;
- autoreset (``autoreset=True``) is same-step: an env that ends is reset inside ``step`` and
  the returned observation is the first of its next episode (rsl-rl's convention);
- returned observation arrays stay valid for one further ``step`` (double buffering), which
  is what rsl-rl's rollout storage needs; copy them to keep them longer.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Literal

import numpy as np
from numba import njit

from milo.geometry import (
    GO2,
    LIMITS,
    RobotGeometry,
    VelocityLimits,
    action_to_twist,
    body_to_world,
    handle_to_handler_body,
    integrate_twist,
    world_to_body,
)
from milo.rates import RATES
from milo.sim.backends import get_backend
from milo.sim.generate import WorldGenConfig, generate_world
from milo.sim.handler import HandlerFollowConfig, follow_handlers, settle_handlers
from milo.sim.noise import gap_bank
from milo.sim.rewards import COLLISION_TERMS, SERIOUS_COLLISIONS, RewardConfig, reward_terms, weigh
from milo.sim.truth import GroundTruthMap, true_labels
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, FRAME_STACK, check_viewport, metres_per_px
from milo.world.model import Obstacle, PedestrianTrack, World
from milo.world.raster import MAP_RES_M, draw_paths, rasterize
from milo.world.scenario import check_world, load_scenario
from milo.world.tracks import track_positions

ACTION_DIM = 3


@dataclass(frozen=True, kw_only=True)
class ScenarioVariation:
    """Seeded per-episode variation of a scenario world (so N runs are N different runs)."""

    start_xy_m: float = 0.15
    """Uniform start position jitter (each axis)."""
    start_yaw_rad: float = 0.1
    pedestrian_time_s: float = 1.0
    """Uniform shift of every pedestrian's timing."""


@dataclass(frozen=True, kw_only=True)
class PedestrianAvoidance:
    """How generated pedestrians give way to the robot and its handler.

    People on a pavement see a guide dog and its handler from metres away and step aside. A
    pedestrian keeps to its route but shifts sideways, perpendicular to its walking direction,
    while robot or handler is within ``look_ahead_m`` ahead of it and inside its passing band
    (both radii plus ``margin_m``), toward the nearer edge of that band; once clear it drifts
    back to its route. It neither slows down nor stops, and it does not see walls (a shifted
    pedestrian may brush one). Without it, an oncoming pedestrian at 1.6 m/s appears at the
    4 m viewport's edge 0.8 s before contact, which no policy at 1.5 m/s lateral can escape on
    a narrow path: 41 % of a trained policy's held-out episodes first failed on a pedestrian
    contact (milo_cnn_v1), and most of those looked at were oncoming people. Applies to tracks
    with ``gives_way`` (all generated pedestrians; scenario files choose per pedestrian, default
    no).
    """

    look_ahead_m: float = 4.0
    margin_m: float = 0.3
    """Clearance a pedestrian keeps beyond both bodies' radii."""
    lateral_speed_mps: float = 0.6
    return_speed_mps: float = 0.3
    max_offset_m: float = 1.2
    """Largest sideways shift from the route."""


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Everything that defines the simulated task."""

    viewport_m: float = DEFAULT_VIEWPORT_M
    """Side of the BEV viewport: 4 m or 8 m."""
    obs_size_px: int = BEV_SIZE_PX
    """Rendered image side. The contract is 200; a divisor of 200 (100, 50, 40, ...) renders the
    same viewport coarser at the centres of the pixels ``x[..., k//2::k, k//2::k]`` (k = 200 /
    size) of the 200 px render (measured: >= 99.8 % identical pixels, the rest fixed-point
    rounding at edges), so a network trained on it runs on 200 px input behind that slicing."""
    dt_s: float = RATES.policy_period_s
    episode_steps: int = 100
    """Steps per episode for generated worlds (scenarios use their ``time_limit_s``)."""
    end_at_goal: bool = False
    """Terminate when the robot reaches the world's goal (evaluation); training ignores goals."""
    map_res_m: float = MAP_RES_M
    reward_patch_res_m: float = 0.04
    """Resolution of the label patch the collision and danger-zone terms are counted on;
    independent of ``obs_size_px`` so rewards do not change with the render size."""
    gap_prob: float = 0.75
    """Share of episodes with Perlin gaps in the walkable layer."""
    handler_offset_range_rad: tuple[float, float] = (0.35, 1.2)
    """Handle angle away from straight back, toward the handler's side."""
    handler_elevation_range_rad: tuple[float, float] = (0.35, 0.8)
    handler_clearance_m: float = 0.05
    """Minimum gap between the handler's circle and the robot's footprint when sampling."""
    handler_model: Literal["follow", "rigid"] = "follow"
    """``follow``: the handler walks toward the sampled handle set-up, pulled by the handle and kept
    out of walls and obstacles, falling in behind in narrow places (``milo.sim.handler``); ``rigid``:
    the paper's handler, fixed at the sampled offset (the paper's benchmark and the shipped
    policies' training)."""
    handler_follow: HandlerFollowConfig = field(default_factory=HandlerFollowConfig)
    """How the following handler walks."""
    spawn_tries: int = 30
    """Handle set-ups tried per generated world for a spawn where neither robot nor handler
    touches a wall, an obstacle or a pedestrian; when none fits, the world is redrawn (a handler
    standing inside a wall at step 0 is a collision no policy can avoid; before this check it
    was 12 % of generated episodes)."""
    spawn_world_draws: int = 50
    """Generated worlds drawn for one reset before ``SpawnError``. Under the defaults 7.7 % of
    resets redraw (1,500 resets: at most 4 draws), and even a world set-up that redraws half of
    its worlds fails one reset in 1e15, so only one where robot and handler never fit (roads
    narrower than both) ends here, after ~5-10 s of tries on 2 cores instead of never."""
    spawn_clearance_m: float = 0.15
    """The spawn check grows the robot's footprint and the handler's circle by this much, so the
    first step (0.23 m at the default speed) does not start inside a contact either (with 0 m,
    2.8 % of episodes still collided at step 1)."""
    pedestrian_avoidance: PedestrianAvoidance | None = field(default_factory=PedestrianAvoidance)
    """How pedestrians with ``gives_way`` step aside; None: every pedestrian walks its track blind
    (the harder variant, reported beside the default in evaluation)."""
    terminate_on: tuple[str, ...] = ()
    """Collision terms (names in ``milo.sim.COLLISION_TERMS``) that end an episode
    (``terminated``). Empty by default, as in the paper: contacts are penalties and the episode
    goes on. Training ends episodes at serious contacts (``milo.learn.TrainConfig``)."""
    world: WorldGenConfig = field(default_factory=WorldGenConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    limits: VelocityLimits = LIMITS
    geometry: RobotGeometry = GO2
    variation: ScenarioVariation = field(default_factory=ScenarioVariation)
    backend: str = "numba-cpu"
    """Kernel backend (``milo.sim.backends``)."""

    def __post_init__(self) -> None:
        if self.handler_model not in ("follow", "rigid"):
            raise ValueError(f"SimConfig.handler_model: expected 'follow' or 'rigid', got {self.handler_model!r}")
        unknown = sorted(set(self.terminate_on) - set(COLLISION_TERMS))
        if unknown:
            raise ValueError(f"terminate_on: unknown collision terms {unknown}; expected names in {COLLISION_TERMS}")
        for name in ("spawn_tries", "spawn_world_draws", "episode_steps", "obs_size_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"SimConfig.{name}: expected a whole number >= 1, got {value!r}")
        checks = {"dt_s": (1e-3, 10.0), "map_res_m": (0.005, 0.2), "reward_patch_res_m": (0.005, 0.2),
                  "gap_prob": (0.0, 1.0), "handler_clearance_m": (0.0, 1.0), "spawn_clearance_m": (0.0, 1.0)}
        for name, (lo, hi) in checks.items():
            _check_number(f"SimConfig.{name}", getattr(self, name), lo, hi)
        for name in ("handler_offset_range_rad", "handler_elevation_range_rad"):
            value = getattr(self, name)
            pair = isinstance(value, tuple | list) and len(value) == 2
            if not pair or _check_number(f"SimConfig.{name}", value[0], 0.0, 0.5 * math.pi) > \
                    _check_number(f"SimConfig.{name}", value[1], 0.0, 0.5 * math.pi):
                raise ValueError(f"SimConfig.{name}: expected a (low, high) pair within [0, pi/2] rad, got {value!r}")


class SpawnError(ValueError):
    """No generated world under a ``SimConfig`` has a spawn where robot and handler touch nothing."""


def _check_number(name: str, value: object, lo: float, hi: float) -> float:
    """``value`` as a float within [lo, hi], or ``ValueError`` naming the field."""
    ok = not isinstance(value, bool) and isinstance(value, int | float | np.number) and lo <= float(value) <= hi
    if not ok:
        raise ValueError(f"{name}: expected a number within [{lo:g}, {hi:g}], got {value!r}")
    return float(value)  # type: ignore[arg-type]


@njit(cache=True)
def _pedestrian_avoidance(peds, heading, lateral, gives_way, poses, handlers, robot_radius, look, margin, step_m,
                          return_m, max_m):
    """One step of ``PedestrianAvoidance`` on the lateral offsets (N, P) of the pedestrians that
    give way, in place."""
    n, p = lateral.shape
    for e in range(n):
        for k in range(p):
            r = peds[e, k, 2]
            if r <= 0.0 or not gives_way[e, k]:
                continue
            ux, uy = heading[e, k, 0], heading[e, k, 1]
            lo, hi, ahead = 1e9, -1e9, False
            for agent in range(2):
                ax = poses[e, 0] if agent == 0 else handlers[e, 0]
                ay = poses[e, 1] if agent == 0 else handlers[e, 1]
                band = (robot_radius if agent == 0 else handlers[e, 2]) + r + margin
                rx, ry = ax - peds[e, k, 0], ay - peds[e, k, 1]
                along = rx * ux + ry * uy
                lat = -rx * uy + ry * ux
                lo = min(lo, lat - band)
                hi = max(hi, lat + band)
                ahead |= -band < along < look
            d = lateral[e, k]
            if ahead and lo < 0.0 < hi:
                d += -min(step_m, -lo) if -lo < hi else min(step_m, hi)
            elif d != 0.0:
                back = -min(return_m, d) if d > 0.0 else min(return_m, -d)
                if not (ahead and lo < back < hi):
                    d += back
            lateral[e, k] = min(max(d, -max_m), max_m)


def obstacle_rows(obstacles: tuple[Obstacle, ...]) -> np.ndarray:
    """(O, 6) kernel rows (kind, cx, cy, yaw, a, b) of obstacles; see ``milo.sim.kernels``."""
    rows = np.zeros((len(obstacles), 6))
    for k, o in enumerate(obstacles):
        if o.shape == "box":
            rows[k] = (0.0, o.center[0], o.center[1], o.yaw_rad, 0.5 * o.size_m[0], 0.5 * o.size_m[1])
        else:
            rows[k] = (1.0, o.center[0], o.center[1], 0.0, o.radius_m, o.radius_m)
    return rows


def _grow(a: np.ndarray, axis: int, size: int) -> np.ndarray:
    if a.shape[axis] >= size:
        return a
    shape = list(a.shape)
    shape[axis] = size
    out = np.zeros(shape, dtype=a.dtype)
    out[tuple(slice(0, s) for s in a.shape)] = a
    return out


class BatchedGuideDogEnv:
    """``num_envs`` guide-dog episodes stepped together; see the module docstring for the contract."""

    def __init__(
        self,
        num_envs: int,
        *,
        seed: int | None = None,
        scenario: World | str | FsPath | None = None,
        config: SimConfig | None = None,
        autoreset: bool = True,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.cfg = config or SimConfig()
        check_viewport(self.cfg.viewport_m)
        size = self.cfg.obs_size_px
        if size < 8 or size > BEV_SIZE_PX or BEV_SIZE_PX % size:
            raise ValueError(f"obs_size_px must be a divisor of {BEV_SIZE_PX} of at least 8, got {size}")
        self.num_envs = num_envs
        self.autoreset = autoreset
        self._kernels = get_backend(self.cfg.backend)
        self.res_m = metres_per_px(self.cfg.viewport_m, size)
        k = BEV_SIZE_PX // size
        # coarse pixel r samples fine pixel r*k + k//2; for even k that centre is half a fine
        # pixel behind and right of the coarse pixel's own centre
        self._view_offset_m = -0.5 * metres_per_px(self.cfg.viewport_m) if k % 2 == 0 else 0.0
        self.scenario = load_scenario(scenario) if isinstance(scenario, str | FsPath) else scenario
        g = self.cfg.geometry
        self._half = (g.half_length_m, g.half_width_m)
        # one map per env: gaps are baked into each env's copy at reset
        if self.scenario is not None:
            raster = check_world(self.scenario, self.scenario.name, rasterize(self.scenario, self.cfg.map_res_m))
            self._base_grid = raster.labels
            self.grids = np.repeat(raster.labels[None], num_envs, axis=0)
            self.grid_origins = np.repeat(np.array([raster.origin_xy_m], dtype=np.float64), num_envs, axis=0)
            self.max_steps = int(math.ceil(self.scenario.time_limit_s / self.cfg.dt_s))
            ex = self.scenario.extent()
        else:
            side = int(math.ceil(self.cfg.world.size_m / self.cfg.map_res_m))
            self.grids = np.zeros((num_envs, side, side), dtype=np.uint8)
            self.grid_origins = np.zeros((num_envs, 2), dtype=np.float64)
            self.max_steps = self.cfg.episode_steps
            ex = (0.0, 0.0, self.cfg.world.size_m, self.cfg.world.size_m)
        self.env_grid = np.arange(num_envs, dtype=np.int64)
        self._terminate_cols = [COLLISION_TERMS.index(name) for name in self.cfg.terminate_on]
        self._extent = np.array(ex, dtype=np.float64)
        self._gaps = gap_bank()
        n = num_envs
        self.worlds: list[World] = [self.scenario] * n if self.scenario is not None else []
        self.poses = np.zeros((n, 3))
        """(N, 3) each robot's pose now (x, y, yaw); read it, the env alone writes it."""
        self.t_s = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.prev_actions = np.zeros((n, ACTION_DIM), dtype=np.float32)
        self.has_prev = np.zeros(n, dtype=bool)
        self.speed_mps = np.full(n, self.cfg.limits.target_forward_mps)
        self.handler_body = np.zeros((n, 2))
        """Where each handler is, in the robot's body frame (what the encoders read, with the length)."""
        self.handler_pref_body = np.zeros((n, 2))
        """The episode's handle set-up as a body-frame offset: where the handler prefers to walk."""
        self.handle_length_m = np.ones(n)
        """Length of each env's telescopic handle (with ``handler_body``, what the encoders read)."""
        self._handler_vel = np.zeros((n, 2))
        self._handler_goal = np.zeros((n, 2))
        self._follow = self.cfg.handler_model == "follow"
        self.handlers = np.zeros((n, 3))
        """(N, 3) each handler's circle now: x, y, radius."""
        self.goals = np.full((n, 3), np.nan)
        self.obstacles = np.zeros((n, 1, 6))
        self.n_obstacles = np.zeros(n, dtype=np.int64)
        self.ped_times = np.zeros((n, 1, 2))
        self.ped_xy = np.zeros((n, 1, 2, 2))
        self.ped_len = np.zeros((n, 1), dtype=np.int64)
        self.ped_radius = np.zeros((n, 1))
        self.peds = np.zeros((n, 1, 3))
        """(N, P, 3) every pedestrian now, where the simulator has it (``milo.world.tracks``, with the
        episode's timing shift and give-way offsets): x, y, radius (0: absent)."""
        self.ped_heading = np.zeros((n, 1, 2))
        self.ped_lateral = np.zeros((n, 1))
        """Sideways shift of each pedestrian from its route (``PedestrianAvoidance``), metres."""
        self.ped_gives_way = np.zeros((n, 1), dtype=bool)
        size = self.cfg.obs_size_px
        self._obs = [np.zeros((n, 3 * FRAME_STACK, size, size), dtype=np.uint8) for _ in range(2)]
        self._buf = 0
        self._rngs: list[np.random.Generator] = []
        self._seed(seed)
        self._needs_reset = True

    # -- seeding and resets -------------------------------------------------------------

    def _seed(self, seed: int | None) -> None:
        self.seed_envs(np.random.SeedSequence(seed).spawn(self.num_envs))

    def seed_envs(self, sequences: Sequence[np.random.SeedSequence]) -> None:
        """Give env k the random stream of ``sequences[k]``, e.g. the k-th child of another batch's seed,
        so that one env replays the k-th episode of that batch; takes effect at the next reset."""
        if len(sequences) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seed sequences, got {len(sequences)}")
        self._rngs = [np.random.default_rng(c) for c in sequences]

    def _sample_handler(self, e: int, rng: np.random.Generator, world: World) -> None:
        """Place env ``e``'s handler (``handler_body``, ``handle_length_m``): the world's handle
        set-up, with the angles the world leaves open drawn at random, clear of the robot's footprint."""
        g, spec, cfg = self.cfg.geometry, world.handler, self.cfg
        length = spec.handle_length_m if self.scenario is not None else rng.uniform(*g.handle_length_range_m)
        sign = -1.0 if spec.side == "right" else 1.0
        for _ in range(100):
            offset = spec.azimuth_offset_rad if spec.azimuth_offset_rad is not None \
                else rng.uniform(*cfg.handler_offset_range_rad)
            elev = spec.elevation_rad if spec.elevation_rad is not None \
                else rng.uniform(*cfg.handler_elevation_range_rad)
            xy = handle_to_handler_body(sign * (math.pi - offset), elev, length, g)
            gap = math.hypot(max(abs(xy[0]) - g.half_length_m, 0.0), max(abs(xy[1]) - g.half_width_m, 0.0))
            if gap >= g.handler_radius_m + cfg.handler_clearance_m:
                self.handler_body[e] = xy
                self.handler_pref_body[e] = xy
                self.handle_length_m[e] = length
                return
        raise ValueError(f"world {world.name!r}: the handle set-up puts the handler on the robot "
                         f"(side {spec.side}, length {length} m)")

    def _load_world(self, e: int, world: World, rng: np.random.Generator) -> None:
        rows = obstacle_rows(world.obstacles)
        self.obstacles = _grow(self.obstacles, 1, len(rows))
        self.obstacles[e, : len(rows)] = rows
        self.n_obstacles[e] = len(rows)
        self._load_pedestrians(e, world.pedestrians, rng)
        self.goals[e] = np.nan if world.goal is None else (*world.goal.center, world.goal.radius_m)

    def _load_pedestrians(self, e: int, tracks: tuple[PedestrianTrack, ...], rng: np.random.Generator) -> None:
        shift = 0.0
        if self.scenario is not None and tracks:
            v = self.cfg.variation.pedestrian_time_s
            shift = rng.uniform(-v, v)
        p = len(tracks)
        k = max((len(tr.times_s) for tr in tracks), default=2)
        self.ped_times = _grow(_grow(self.ped_times, 1, p), 2, k)
        self.ped_xy = _grow(_grow(self.ped_xy, 1, p), 2, k)
        self.ped_len = _grow(self.ped_len, 1, p)
        self.ped_radius = _grow(self.ped_radius, 1, p)
        self.peds = _grow(self.peds, 1, p)
        self.ped_heading = _grow(self.ped_heading, 1, p)
        self.ped_lateral = _grow(self.ped_lateral, 1, p)
        self.ped_gives_way = _grow(self.ped_gives_way, 1, p)
        self.ped_len[e] = 0
        self.ped_lateral[e] = 0.0
        self.ped_gives_way[e] = False
        for j, tr in enumerate(tracks):
            m = len(tr.times_s)
            self.ped_times[e, j, :m] = tr.times_s + shift
            self.ped_xy[e, j, :m] = tr.xy
            self.ped_len[e, j] = m
            self.ped_radius[e, j] = tr.radius_m
            self.ped_gives_way[e, j] = tr.gives_way

    def _spawn_collides(self, e: int) -> bool:
        """Whether robot or handler of env ``e`` touches a wall, obstacle or pedestrian now."""
        s = slice(e, e + 1)
        hx, hy = self.handler_body[e]
        grow = self.cfg.spawn_clearance_m
        handler = np.array([[*body_to_world(self.poses[e], self.handler_body[e]),
                             self.cfg.geometry.handler_radius_m + grow]])
        peds = np.zeros_like(self.peds[s])
        track_positions(self.t_s[s], self.ped_times[s], self.ped_xy[s], self.ped_len[s], self.ped_radius[s],
                        self.ped_lateral[s], peds, np.zeros_like(self.ped_heading[s]))
        flags = np.zeros((1, 8), dtype=np.uint8)
        patch_px = int(math.ceil(2.0 * (0.5 * math.hypot(hx, hy) + math.hypot(*self._half) + grow + 0.1)
                                 / self.cfg.reward_patch_res_m))
        self._kernels.reward_features(
            flags, np.zeros((1, 2)), patch_px, self.cfg.reward_patch_res_m, self.grids, self.grid_origins,
            self.cfg.map_res_m, self.env_grid[s], self.poses[s], self.obstacles[s], self.n_obstacles[s], peds,
            handler, self._half[0] + grow, self._half[1] + grow, self.cfg.rewards.inner_radius_m,
            self.cfg.rewards.outer_radius_m,
        )
        return bool(flags[0, list(SERIOUS_COLLISIONS)].any())

    def _generate_clear_world(self, e: int, rng: np.random.Generator) -> World:
        """Load a new generated world into env ``e`` with a handle set-up whose spawn touches
        nothing (``SimConfig.spawn_tries`` set-ups per world, then the next world, at most
        ``SimConfig.spawn_world_draws`` worlds, then ``SpawnError``)."""
        for _ in range(self.cfg.spawn_world_draws):
            world = generate_world(rng, self.cfg.world)
            self.grids[e].fill(0)
            draw_paths(self.grids[e], world.paths, (0.0, 0.0), self.cfg.map_res_m)
            self._load_world(e, world, rng)
            self.poses[e] = world.start
            for _ in range(self.cfg.spawn_tries):
                self._sample_handler(e, rng, world)
                if not self._spawn_collides(e):
                    return world
        changed = {f.name: getattr(self.cfg.world, f.name) for f in dataclasses.fields(WorldGenConfig)
                   if getattr(self.cfg.world, f.name) != f.default}
        raise SpawnError(
            f"no clear spawn in {self.cfg.spawn_world_draws} generated worlds of "
            f"WorldGenConfig({changed or 'defaults'}) with {self.cfg.spawn_tries} handle set-ups each and "
            f"spawn_clearance_m={self.cfg.spawn_clearance_m}: "
            "robot and handler never fit beside the walls, obstacles and pedestrians; expected roads wide enough "
            "for both (width_range_m) or a smaller spawn_clearance_m")

    def _reset_env(self, e: int) -> None:
        rng = self._rngs[e]
        self.t_s[e] = 0.0
        if self.scenario is None:
            world = self._generate_clear_world(e, rng)
            if len(self.worlds) < self.num_envs:
                self.worlds.append(world)
            else:
                self.worlds[e] = world
            self.speed_mps[e] = self.cfg.limits.target_forward_mps
        else:
            world = self.scenario
            v = self.cfg.variation
            self.poses[e] = np.array(world.start) + np.array([*rng.uniform(-v.start_xy_m, v.start_xy_m, 2),
                                                              rng.uniform(-v.start_yaw_rad, v.start_yaw_rad)])
            self.speed_mps[e] = world.speed_mps
            self.grids[e] = self._base_grid
            self._load_world(e, world, rng)
            self._sample_handler(e, rng, world)
        self.steps[e] = 0
        self.has_prev[e] = False
        self.prev_actions[e] = 0.0
        # the pair was already walking: the handler where they would settle, at the robot's pace
        if self._follow:
            self._handler_goal[e] = self._settle_env(e)
            self.handler_body[e] = world_to_body(self.poses[e], self._handler_goal[e])
        self._handler_vel[e] = self.speed_mps[e] * np.array([math.cos(self.poses[e, 2]), math.sin(self.poses[e, 2])])
        if rng.random() < self.cfg.gap_prob:
            tile = self._gaps[rng.integers(len(self._gaps))]
            row, col = rng.integers(0, tile.shape[0], 2)
            self._kernels.bake_gaps(self.grids[e], tile, int(row), int(col))

    def set_speed(self, speed_mps: float | np.ndarray) -> None:
        """Walking speed of every env (the D-pad's up/down); the whole command scales with it."""
        s = np.broadcast_to(np.asarray(speed_mps, dtype=np.float64), (self.num_envs,))
        if not np.isfinite(s).all() or (s <= 0).any():
            raise ValueError(f"speed_mps must be positive and finite, got {speed_mps!r}")
        self.speed_mps[:] = s

    # -- simulation -----------------------------------------------------------------------

    def _handlers_at(self, poses: np.ndarray, handler_body: np.ndarray) -> np.ndarray:
        """(M, 3) handler circles (x, y, r) for robot poses (M, 3) and handle offsets (M, 2)."""
        radius = np.full(len(poses), self.cfg.geometry.handler_radius_m)
        return np.column_stack([body_to_world(poses, handler_body), radius])

    def _handler_args(self) -> tuple:
        """The follower kernels' arguments after the poses and preferred offsets (``milo.sim.handler``)."""
        g, f = self.cfg.geometry, self.cfg.handler_follow
        return (self.grids, self.grid_origins, self.cfg.map_res_m, self.env_grid, self.obstacles, self.n_obstacles,
                g.handle_mount_xy_m[0], g.handle_mount_xy_m[1], g.handler_radius_m, self._half[0], self._half[1],
                self.handle_length_m * math.cos(f.min_elevation_rad), f.clearance_m, f.arc_steps)

    def _settle_env(self, e: int) -> np.ndarray:
        """(2,) world place env ``e``'s following handler would take beside its robot now."""
        s = slice(e, e + 1)
        args = list(self._handler_args())
        for i in (3, 4, 5, 11):
            args[i] = args[i][s]
        out = np.zeros((1, 2))
        settle_handlers(out, self.poses[s], self.handler_pref_body[s], *args)
        return out[0]

    def _walk_handlers(self) -> None:
        """One step of every following handler toward the robots' new poses; ``handler_body`` then
        holds where each one is."""
        f = self.cfg.handler_follow
        xy = np.ascontiguousarray(self.handlers[:, :2])
        follow_handlers(xy, self._handler_vel, self._handler_goal, self.poses, self.handler_pref_body,
                               *self._handler_args(), self.cfg.dt_s, f.max_speed_mps, f.max_accel_mps2, f.catch_s)
        c, s = np.cos(self.poses[:, 2]), np.sin(self.poses[:, 2])
        d = xy - self.poses[:, :2]
        self.handler_body[:, 0] = c * d[:, 0] + s * d[:, 1]
        self.handler_body[:, 1] = -s * d[:, 0] + c * d[:, 1]

    def settled_handlers(self, poses: np.ndarray) -> np.ndarray:
        """(N, K, 2) world places the following handlers would take beside hypothetical robot poses
        (N, K, 3): the set-up's offset, or where walls and obstacles leave room, nearer behind."""
        n, k = poses.shape[:2]
        flat = np.ascontiguousarray(poses.reshape(n * k, 3), dtype=np.float64)
        out = np.zeros((n * k, 2))
        args = list(self._handler_args())
        args[3] = np.repeat(self.env_grid, k)
        args[4] = np.repeat(self.obstacles, k, axis=0)
        args[5] = np.repeat(self.n_obstacles, k)
        args[11] = np.repeat(args[11], k)
        settle_handlers(out, flat, np.repeat(self.handler_pref_body, k, axis=0), *args)
        return out.reshape(n, k, 2)

    def _update_agents(self) -> None:
        self.handlers[:] = self._handlers_at(self.poses, self.handler_body)
        self._update_pedestrians()

    def _update_pedestrians(self) -> None:
        track_positions(self.t_s, self.ped_times, self.ped_xy, self.ped_len, self.ped_radius, self.ped_lateral,
                        self.peds, self.ped_heading)

    def _give_way(self) -> None:
        """Pedestrians with ``gives_way`` step aside for robot and handler (``PedestrianAvoidance``),
        from the positions of this step; their positions are then recomputed."""
        av = self.cfg.pedestrian_avoidance
        if av is None or not self.ped_gives_way.any():
            return
        dt = self.cfg.dt_s
        _pedestrian_avoidance(self.peds, self.ped_heading, self.ped_lateral, self.ped_gives_way, self.poses,
                              self.handlers, math.hypot(*self._half), av.look_ahead_m, av.margin_m,
                              av.lateral_speed_mps * dt, av.return_speed_mps * dt, av.max_offset_m)
        self._update_pedestrians()

    def _render(self, shift: bool) -> np.ndarray:
        prev = self._obs[self._buf]
        if shift:
            self._buf ^= 1
        out = self._obs[self._buf]
        self._kernels.render_batch(
            out, prev, shift, self.grids, self.grid_origins, self.cfg.map_res_m, self.env_grid,
            self.poses, self.obstacles, self.n_obstacles,
            self.peds, self.handlers, self._half[0], self._half[1], self.res_m, self._view_offset_m,
        )
        return out

    def _render_envs(self, envs: np.ndarray) -> None:
        """Re-render (fresh stack, no shift) the given envs into the current buffer."""
        out = self._obs[self._buf]
        sub = np.ascontiguousarray(out[envs])
        self._kernels.render_batch(
            sub, sub, False, self.grids, self.grid_origins, self.cfg.map_res_m, self.env_grid[envs],
            self.poses[envs], self.obstacles[envs],
            self.n_obstacles[envs], self.peds[envs], self.handlers[envs], self._half[0], self._half[1], self.res_m,
            self._view_offset_m,
        )
        out[envs] = sub

    def _reward_patch_px(self) -> int:
        """Side of the label patch that holds both danger circles and both bodies of every env."""
        reach = float(np.linalg.norm(self.handler_body, axis=1).max()) * 0.5 + math.hypot(*self._half)
        return int(math.ceil(2.0 * (max(reach, self.cfg.rewards.outer_radius_m) + 0.1) / self.cfg.reward_patch_res_m))

    def reward_features(self) -> tuple[np.ndarray, np.ndarray]:
        """Collision flags (N, 8) in ``COLLISION_TERMS`` order and danger occupancies (N, 2), now."""
        collisions = np.zeros((self.num_envs, 8), dtype=np.uint8)
        occupancy = np.zeros((self.num_envs, 2))
        rc = self.cfg.rewards
        self._kernels.reward_features(
            collisions, occupancy, self._reward_patch_px(), self.cfg.reward_patch_res_m, self.grids, self.grid_origins,
            self.cfg.map_res_m, self.env_grid, self.poses, self.obstacles, self.n_obstacles, self.peds,
            self.handlers, self._half[0], self._half[1], rc.inner_radius_m, rc.outer_radius_m,
        )
        return collisions, occupancy

    def probe_contacts(self, poses: np.ndarray, ahead_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What-if check of hypothetical robot poses, with the same kernel ``step`` scores with.

        ``poses`` (N, K, 3): K robot poses per env, the handler at its handle offset from each (the
        following handler where it would settle, ``settled_handlers``); ``ahead_s`` (K,): the
        pedestrians are placed where their routes put them that many seconds from now, keeping their
        current sideways shifts. Returns collision flags (N, K, 8) in ``COLLISION_TERMS`` order and
        danger occupancies (N, K, 2). Nothing in the env changes.
        """
        n = self.num_envs
        poses = np.asarray(poses, dtype=np.float64)
        ahead_s = np.asarray(ahead_s, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[0] != n or poses.shape[2] != 3 or ahead_s.shape != (poses.shape[1],):
            raise ValueError(f"poses must be ({n}, K, 3) and ahead_s (K,), got {poses.shape} and {ahead_s.shape}")
        k = poses.shape[1]
        flat = poses.reshape(n * k, 3)
        if self._follow:
            handlers = np.column_stack([self.settled_handlers(poses).reshape(n * k, 2),
                                        np.full(n * k, self.cfg.geometry.handler_radius_m)])
        else:
            handlers = self._handlers_at(flat, np.repeat(self.handler_body, k, axis=0))
        times, which = np.unique(ahead_s, return_inverse=True)
        placed = np.zeros((n, len(times), *self.peds.shape[1:]))
        heading = np.zeros_like(self.ped_heading)
        for j, dt in enumerate(times):
            track_positions(self.t_s + dt, self.ped_times, self.ped_xy, self.ped_len, self.ped_radius,
                            self.ped_lateral, placed[:, j], heading)
        peds = placed[:, which]
        collisions = np.zeros((n * k, 8), dtype=np.uint8)
        occupancy = np.zeros((n * k, 2))
        rc = self.cfg.rewards
        self._kernels.reward_features(
            collisions, occupancy, self._reward_patch_px(), self.cfg.reward_patch_res_m, self.grids, self.grid_origins,
            self.cfg.map_res_m, np.repeat(self.env_grid, k), flat, np.repeat(self.obstacles, k, axis=0),
            np.repeat(self.n_obstacles, k), peds.reshape(n * k, *self.peds.shape[1:]), handlers,
            self._half[0], self._half[1], rc.inner_radius_m, rc.outer_radius_m,
        )
        return collisions.reshape(n, k, 8).astype(bool), occupancy.reshape(n, k, 2)

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict]:
        """Reset every env (new worlds); ``seed`` reseeds them all."""
        if seed is not None:
            self._seed(seed)
        for e in range(self.num_envs):
            self._reset_env(e)
        self._update_agents()
        obs = self._render(shift=False)
        self._needs_reset = False
        return obs, {"t_s": self.t_s.copy()}

    def validate_actions(self, actions: np.ndarray) -> np.ndarray:
        """(N, 3) float32 actions, or ``ValueError`` naming the first bad env and component."""
        a = np.asarray(actions)
        if a.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_DIM}), got {a.shape}")
        if not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"actions must be numeric, got dtype {a.dtype}")
        a = a.astype(np.float32)
        bad = ~np.isfinite(a) | (np.abs(a) > 1.0 + 1e-6)
        if bad.any():
            e, k = np.argwhere(bad)[0]
            name = ("forward", "lateral", "yaw")[k]
            raise ValueError(f"action of env {e}, component {k} ({name}) is {a[e, k]}: "
                             "actions must be finite and within [-1, 1]")
        return a

    def ahead_contacts(self, forward_mps: np.ndarray) -> np.ndarray:
        """(N,) share of ``RewardConfig.ahead_horizons_s`` at which robot or handler would touch a
        wall, obstacle or pedestrian if the robot went straight on at ``forward_mps`` from now."""
        horizons = self.cfg.rewards.ahead_horizons_s
        return self.look_ahead_contacts(forward_mps, horizons, (0.0,))[:, :, 0].mean(axis=1)

    def look_ahead_contacts(self, forward_mps: np.ndarray, horizons_s: Sequence[float],
                            lateral_offsets_m: Sequence[float]) -> np.ndarray:
        """(N, H, L) bool: would robot or handler touch a wall, obstacle or pedestrian at the pose
        ``forward_mps * horizon`` straight ahead and ``lateral`` to the left (body frame, same
        heading), with the pedestrians where their routes put them by then (``probe_contacts``)."""
        h = np.asarray(horizons_s, dtype=np.float64)
        lat = np.asarray(lateral_offsets_m, dtype=np.float64)
        ahead = np.asarray(forward_mps, dtype=np.float64)[:, None, None] * h[None, :, None]
        left = np.broadcast_to(lat[None, None, :], ahead.shape[:2] + lat.shape)
        yaw = self.poses[:, 2, None, None]
        xy = body_to_world(self.poses[:, None, None, :], np.stack(np.broadcast_arrays(ahead, left), axis=-1))
        poses = np.concatenate([xy, np.broadcast_to(yaw, left.shape)[..., None]], axis=-1)
        flags, _ = self.probe_contacts(poses.reshape(self.num_envs, -1, 3), np.repeat(h, len(lat)))
        return flags[..., list(SERIOUS_COLLISIONS)].any(axis=-1).reshape(self.num_envs, len(h), len(lat))

    def action_to_twist(self, actions: np.ndarray) -> np.ndarray:
        """Normalised actions (N, ..., 3) -> body twists (vx m/s, vy m/s, wz rad/s) at each env's speed."""
        return action_to_twist(actions, self.speed_mps, self.cfg.limits)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Advance every env by one policy period; see the module docstring."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        a = self.validate_actions(actions)
        twist = self.action_to_twist(a)
        self.poses[:] = integrate_twist(self.poses, twist, self.cfg.dt_s)
        self.t_s += self.cfg.dt_s
        self.steps += 1
        if self._follow:
            self._walk_handlers()
        self._update_agents()
        self._give_way()
        collisions, occupancy = self.reward_features()
        rc = self.cfg.rewards
        target = self.speed_mps * (rc.vel_target_mps / self.cfg.limits.target_forward_mps)
        ahead = self.ahead_contacts(twist[:, 0]) if rc.coeffs["ahead_contact"] else None
        raw = reward_terms(rc, a, self.prev_actions, self.has_prev, twist[:, 0], target, collisions, occupancy, ahead)
        reward, weighted = weigh(rc, raw)
        self.prev_actions[:] = a
        self.has_prev[:] = True
        x0, y0, x1, y1 = self._extent
        outside = (self.poses[:, 0] < x0) | (self.poses[:, 0] > x1) | (self.poses[:, 1] < y0) | (self.poses[:, 1] > y1)
        goal_d = np.hypot(self.poses[:, 0] - self.goals[:, 0], self.poses[:, 1] - self.goals[:, 1])
        at_goal = np.nan_to_num(goal_d, nan=np.inf) <= np.nan_to_num(self.goals[:, 2], nan=-1.0)
        crashed = collisions[:, self._terminate_cols].any(axis=1)
        terminated = outside | (at_goal & self.cfg.end_at_goal) | crashed
        truncated = (self.steps >= self.max_steps) & ~terminated
        info = {
            "reward_terms": weighted,
            "reward_raw": raw,
            "collisions": collisions.astype(bool),
            "goal_reached": at_goal,
            "left_map": outside,
            "crashed": crashed,
            "pose": self.poses.copy(),
            "handler_xy": self.handlers[:, :2].copy(),
            "pedestrians": self.peds.copy(),
            "t_s": self.t_s.copy(),
            "twist": twist,
        }
        obs = self._render(shift=True)
        done = terminated | truncated
        if done.any():
            if self.autoreset:
                envs = np.flatnonzero(done)
                for e in envs:
                    self._reset_env(int(e))
                self._update_agents()
                self._render_envs(envs)
            else:
                self._needs_reset = True
        return obs, reward, terminated, truncated, info

    @property
    def collision_names(self) -> tuple[str, ...]:
        return COLLISION_TERMS


HANDLER_MODELS: tuple[str, ...] = ("follow", "rigid")
"""``SimConfig.handler_model`` choices."""


def handler_overrides(handler_model: str, world: WorldGenConfig | None = None) -> dict[str, Any]:
    """``SimConfig`` fields of a handler model for generated worlds: the follower in worlds that
    keep the pair a passage, or the paper's rigid handler in the paper's worlds (no passage check,
    so a seed draws the worlds it drew before the follower existed)."""
    if handler_model not in HANDLER_MODELS:
        raise ValueError(f"handler_model: expected one of {HANDLER_MODELS}, got {handler_model!r}")
    world = world or WorldGenConfig()
    if handler_model == "rigid":
        world = dataclasses.replace(world, min_passage_m=None)
    return {"handler_model": handler_model, "world": world}


def make_vec_env(
    num_envs: int,
    seed: int | None = None,
    scenario: World | str | FsPath | None = None,
    viewport_m: float = DEFAULT_VIEWPORT_M,
    config: SimConfig | None = None,
    autoreset: bool = True,
    **overrides: object,
) -> BatchedGuideDogEnv:
    """A batched env; keyword ``overrides`` replace ``SimConfig`` fields (e.g. ``obs_size_px=64``)."""
    base = config or SimConfig()
    unknown = set(overrides) - {f.name for f in dataclasses.fields(SimConfig)}
    if unknown:
        raise TypeError(f"unknown SimConfig fields: {sorted(unknown)}")
    cfg = dataclasses.replace(base, viewport_m=check_viewport(viewport_m), **overrides)  # type: ignore[arg-type]
    return BatchedGuideDogEnv(num_envs, seed=seed, scenario=scenario, config=cfg, autoreset=autoreset)


def render_world(
    world: World, pose: np.ndarray, handler_xy: np.ndarray | None = None, t_s: float = 0.0,
    viewport_m: float = DEFAULT_VIEWPORT_M, size_px: int = BEV_SIZE_PX, geometry: RobotGeometry = GO2,
) -> np.ndarray:
    """(H, W) BEV labels of one instant of ``world``, without gaps: the ground truth that the
    onboard fusion is compared against. ``handler_xy`` None leaves the handler out."""
    raster = rasterize(world)
    truth = GroundTruthMap(grid=raster.labels, origin_xy_m=np.asarray(raster.origin_xy_m), res_m=raster.res_m,
                           obstacles=obstacle_rows(world.obstacles))
    peds = np.zeros((len(world.pedestrians), 3))
    for k, tr in enumerate(world.pedestrians):
        p = tr.position(t_s)
        if p is not None:
            peds[k] = (p[0], p[1], tr.radius_m)
    handler = None if handler_xy is None else np.array([*handler_xy, geometry.handler_radius_m])
    return true_labels(truth, pose, pedestrians=peds, handler=handler, viewport_m=viewport_m, size_px=size_px,
                       geometry=geometry)
