"""The ``sim`` backend: a simulated Go2 with synthetic sensors, the whole onboard stack without hardware.

The world is the BEV simulator's (``milo.sim``, one env): a scenario file or a generated world,
pedestrians who walk their routes (and step aside where they give way), a handler on the handle.
The robot follows the commanded twist through the Go2's acceleration limits (``Go2Dynamics``:
not teleported) and, as the real robot does, stops on its own when no command has come for
``command_hold_s``. Its sensors (``robot/sim_sensors.py``) see the simulator's state: a LiDAR
sweep at 5 Hz, the front camera at 4 Hz, odometry and the handle encoders at 18 Hz, and the
scenario's D-pad presses at their times from the episode's start.

With a ``SimClock`` the runtime moves time (``advance_to``: deterministic under the seed, as fast
as the machine allows); with a ``RealClock`` ``start`` runs the physics in a thread of its own.
Episode ``e`` with seed ``S`` meets the situation of ``milo eval``'s episode ``e`` with seed ``S``
(start jitter, handle set-up, pedestrian timing), so the two can be compared episode by episode.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.geometry import GO2_DYNAMICS, Go2Dynamics, VelocityLimits, handler_to_handle_angles
from milo.perception.camera import PinholeCamera
from milo.perception.types import DpadPress, Odometry
from milo.rates import RATES
from milo.robot.base import BackendError, BackendHealth, RealClock, RobotBackend, SimClock
from milo.robot.sim_sensors import LidarConfig, SceneConfig, SimSensors
from milo.sim.truth import GroundTruthMap, ground_truth_map, true_labels
from milo.spec import BEV_SIZE_PX
from milo.world.model import DpadButton, World

SIM_ACTUATOR = VelocityLimits(forward_action_scale_mps=2.0, max_lateral_mps=2.5, max_yaw_radps=1.0)
"""The simulated robot's envelope (forward 0-2.9 m/s, lateral 2.5 m/s, yaw 1 rad/s): wide enough for
every command the policy can give at the fastest walking speed (1.5 m/s scales its 1.4 m/s forward,
1.5 m/s lateral and 0.5 rad/s yaw by 1.67), so the simulator clips none of them."""

EVAL_MAX_BATCH = 16
"""``milo eval`` seeds its k-th batch of 16 episodes with ``seed + 16 k`` (``EvalConfig.max_batch``)."""


@dataclass(frozen=True, kw_only=True)
class SimBackendConfig:
    """Physics step, sensor rates and sensor models of the simulated robot."""

    physics_dt_s: float = 0.025
    """Physics step (40 Hz); every sensor rate's period is a multiple of it but odometry's."""
    dynamics: Go2Dynamics = GO2_DYNAMICS
    """Acceleration limits and command hold."""
    lidar_hz: float = RATES.lidar_hz
    camera_hz: float = RATES.camera_hz
    """The real camera streams 1280 x 720 at 30 Hz; the runtime uses 4 frames a second, so only those
    are rendered."""
    odometry_hz: float = RATES.odometry_hz
    handle_hz: float = RATES.odometry_hz
    pedestrians_give_way: bool = True
    """Pedestrians with ``gives_way`` step aside (the simulator's default); False makes everyone blind."""
    generated_time_factor: float = 2.0
    """A generated episode lasts this many times the goal distance's walking time (as in ``milo eval``)."""
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    """The rectified front camera (the paper's ~900 x 400)."""
    scene: SceneConfig = field(default_factory=SceneConfig)

    def __post_init__(self) -> None:
        for name in ("physics_dt_s", "lidar_hz", "camera_hz", "odometry_hz", "handle_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SimBackendConfig.{name} must be a positive number, got {v!r}")


def small_sensors() -> SimBackendConfig:
    """A coarse LiDAR (360 x 24 rays) and a 300 x 134 camera: a simulated second costs a few times less,
    for quick checks, tests and slow machines (perception is coarser too)."""
    from milo.perception.camera import CameraIntrinsics

    return SimBackendConfig(
        lidar=LidarConfig(azimuth_steps=360, rings=24),
        camera=PinholeCamera(intrinsics=CameraIntrinsics(width_px=300, height_px=134, fx_px=150.0, fy_px=150.0,
                                                         cx_px=150.0, cy_px=67.0)))


SENSOR_SETS = {"full": SimBackendConfig, "small": small_sensors}
"""``milo guide --sensors`` choices."""


@dataclass(frozen=True, kw_only=True)
class TruthSample:
    """The simulator's state after one physics step: what evaluation scores the run on."""

    t_s: float
    pose: np.ndarray
    """(3,) robot x, y, yaw (world = odom)."""
    handler_xy: np.ndarray
    peds: np.ndarray
    """(P, 3) pedestrians x, y, radius (radius 0 = absent)."""
    collisions: np.ndarray
    """(8,) bool in ``milo.sim.COLLISION_TERMS`` order."""
    goal_reached: bool
    twist: np.ndarray
    """(3,) the body twist the robot actually moved with."""


def _approach(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """``current`` moved toward ``target`` by at most the acceleration (speeding up) or deceleration
    (slowing toward zero or reversing) limit over ``dt``."""
    slowing = abs(target) < abs(current) or current * target < 0
    step = (decel if slowing else accel) * dt
    return current + max(-step, min(step, target - current))


class SimBackend(RobotBackend):
    """A simulated Go2 in a scenario or generated world; see the module docstring."""

    name = "sim"
    starts_paused = False

    def __init__(self, world: World | None = None, *, seed: int = 0, episode: int = 0,
                 clock: SimClock | RealClock | None = None, config: SimBackendConfig | None = None) -> None:
        from milo.sim import make_vec_env

        super().__init__(clock if clock is not None else SimClock())
        self.config = cfg = config or SimBackendConfig()
        self.seed, self.episode = int(seed), int(episode)
        overrides: dict[str, Any] = {}
        if world is None:
            from milo.sim.generate import WorldGenConfig

            walk_s = WorldGenConfig().goal_distance_m / SIM_ACTUATOR.target_forward_mps
            overrides["episode_steps"] = int(math.ceil(cfg.generated_time_factor * walk_s / cfg.physics_dt_s))
        if not cfg.pedestrians_give_way:
            overrides["pedestrian_avoidance"] = None
        self.env = make_vec_env(1, seed=0, scenario=world, autoreset=False, end_at_goal=True, limits=SIM_ACTUATOR,
                                dt_s=cfg.physics_dt_s, obs_size_px=8, gap_prob=0.0, **overrides)
        batch = self.episode // EVAL_MAX_BATCH
        children = np.random.SeedSequence(self.seed + batch * EVAL_MAX_BATCH).spawn(self.episode % EVAL_MAX_BATCH + 1)
        self.env.seed_envs(children[-1:])
        self.env.reset()
        self.env.set_speed(SIM_ACTUATOR.target_forward_mps)
        self.world: World = self.env.worlds[0]
        self.sensors = SimSensors(world=self.world, seed=self.seed * 1000 + self.episode, lidar_config=cfg.lidar,
                                  camera=cfg.camera, scene=cfg.scene)
        self._lock = threading.Lock()
        self._t = 0.0
        self._steps = 0
        self._command = np.zeros(3)
        self._command_t = -math.inf
        self._twist = np.zeros(3)
        self._stopped = True
        self._finished = False
        self.end: str | None = None
        """How the episode ended: goal, left_map or time_limit (None while it runs)."""
        self._dpad = sorted(self.world.dpad, key=lambda e: e.t_s)
        self._next_dpad = 0
        self._due = {"odometry": 0.0, "handle": 0.0, "lidar": 0.0, "camera": 0.0}
        self._period = {"odometry": 1.0 / cfg.odometry_hz, "handle": 1.0 / cfg.handle_hz,
                        "lidar": 1.0 / cfg.lidar_hz, "camera": 1.0 / cfg.camera_hz}
        self.truth: list[TruthSample] = []
        """One sample per physics step, from the start."""
        self._thread: threading.Thread | None = None
        self._stop_thread = threading.Event()
        self._record_truth(goal=False, collisions=self.env.reward_features()[0][0].astype(bool))
        self._emit_due()

    # -- time ----------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Simulated time of the physics state."""
        return self._t

    def next_event_s(self) -> float:
        if self._finished:
            return math.inf
        return self._t + self.config.physics_dt_s

    def advance_to(self, t_s: float) -> None:
        """Step the physics (and emit every sensor message due) up to ``t_s``."""
        dt = self.config.physics_dt_s
        while not self._finished and self._t + dt <= t_s + 1e-9:
            self._step(dt)
            self._emit_due()

    def start(self) -> None:
        if isinstance(self.clock, RealClock) and self._thread is None:
            self.clock.restart()  # the world's time 0 is now, not when it was built
            self._thread = threading.Thread(target=self._pump, name="sim-physics", daemon=True)
            self._thread.start()

    def _pump(self) -> None:
        import numba

        numba.set_num_threads(1)
        clock = self.clock
        assert isinstance(clock, RealClock)
        while not self._stop_thread.is_set() and not self._finished:
            self.advance_to(clock.now())
            clock.sleep_until(self._t + self.config.physics_dt_s, self._stop_thread)

    def close(self) -> None:
        self.stop()
        self._stop_thread.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    # -- physics -------------------------------------------------------------------------

    def _step(self, dt: float) -> None:
        dyn = self.config.dynamics
        with self._lock:
            held = not self._stopped and self._t - self._command_t <= dyn.command_hold_s
            target = self._command if held else np.zeros(3)
        tw = self._twist
        tw = np.array([_approach(tw[0], target[0], dyn.max_accel_mps2, dyn.max_decel_mps2, dt),
                       _approach(tw[1], target[1], dyn.max_accel_mps2, dyn.max_decel_mps2, dt),
                       _approach(tw[2], target[2], dyn.max_yaw_accel_radps2, dyn.max_yaw_accel_radps2, dt)])
        lim = SIM_ACTUATOR
        action = np.clip([(tw[0] - lim.target_forward_mps) / lim.forward_action_scale_mps,
                          tw[1] / lim.max_lateral_mps, tw[2] / lim.max_yaw_radps], -1.0, 1.0)
        self._twist = self.env.action_to_twist(action[None].astype(np.float32))[0]
        _, _, terminated, truncated, info = self.env.step(action[None].astype(np.float32))
        self._steps += 1
        self._t = round(self._steps * dt, 9)
        goal = bool(info["goal_reached"][0])
        self._record_truth(goal=goal, collisions=info["collisions"][0])
        if terminated[0] or truncated[0]:
            self._finished = True
            self.end = "goal" if goal else "left_map" if info["left_map"][0] else "time_limit"

    def _record_truth(self, *, goal: bool, collisions: np.ndarray) -> None:
        env = self.env
        self.truth.append(TruthSample(t_s=self._t, pose=env.poses[0].copy(), handler_xy=env.handlers[0, :2].copy(),
                                      peds=self._pedestrians(), collisions=np.asarray(collisions, dtype=bool).copy(),
                                      goal_reached=goal, twist=self._twist.copy()))

    def _pedestrians(self) -> np.ndarray:
        """(P, 3) the world's pedestrians where the simulator has them now (x, y, radius; 0 = absent)."""
        return self.env.peds[0, : len(self.world.pedestrians)].copy()

    # -- sensors -------------------------------------------------------------------------

    def _emit_due(self) -> None:
        t = self._t
        eps = 1e-9
        pose = self.env.poses[0].copy()
        for stream, due in self._due.items():
            if t + eps < due:
                continue
            self._due[stream] = due + self._period[stream] * max(1, math.floor((t - due) / self._period[stream]) + 1)
            if stream == "odometry":
                msg = Odometry(pose=(float(pose[0]), float(pose[1]), float(pose[2])),
                               twist=tuple(float(v) for v in self._twist), stamp_s=t)
            elif stream == "handle":
                az, el = handler_to_handle_angles(self.env.handler_body[0], float(self.env.handle_length_m[0]))
                msg = self.sensors.handle(t, (az, el, float(self.env.handle_length_m[0])))
            elif stream == "lidar":
                msg = self.sensors.lidar(pose, t, self._twist, pedestrians=self._pedestrians())
            else:
                msg = self.sensors.camera_frame(pose, t, pedestrians=self._pedestrians())
            self.values.put(stream, msg)
        while self._next_dpad < len(self._dpad) and self._dpad[self._next_dpad].t_s <= t + eps:
            self.values.press(DpadPress(button=self._dpad[self._next_dpad].button, stamp_s=t))
            self._next_dpad += 1

    def press(self, button: DpadButton) -> None:
        """A D-pad press now (a simulated handler, a test)."""
        self.values.press(DpadPress(button=button, stamp_s=self.clock.now()))

    # -- commands ------------------------------------------------------------------------

    def send_velocity(self, vx_mps: float, vy_mps: float, wz_radps: float) -> None:
        cmd = np.array([vx_mps, vy_mps, wz_radps], dtype=np.float64)
        if cmd.shape != (3,) or not np.isfinite(cmd).all():
            with self._lock:
                self._stopped = True
            raise BackendError(f"sim: refused velocity command {cmd.tolist()}: expected 3 finite numbers")
        with self._lock:
            self._command = cmd
            self._command_t = self.clock.now()
            self._stopped = False

    def stop(self) -> None:
        with self._lock:
            self._command = np.zeros(3)
            self._stopped = True

    def health(self) -> BackendHealth:
        return BackendHealth(connected=True, finished=self._finished)

    # -- ground truth --------------------------------------------------------------------

    def ground_truth_map(self) -> GroundTruthMap:
        """The static world (walls, walkable ground, obstacles) for scoring the run."""
        return ground_truth_map(self.env, 0)

    def true_bev(self, pose: np.ndarray, viewport_m: float, size_px: int = BEV_SIZE_PX) -> np.ndarray:
        """(size_px, size_px) BEV labels of the simulator's state now (true ground, no segmentation gaps)
        for a robot at ``pose``: what perfect perception would give (diagnostics, ``milo guide --perception
        oracle``)."""
        return true_labels(ground_truth_map(self.env, 0), pose, pedestrians=self._pedestrians(),
                           handler=self.env.handlers[0].copy(), viewport_m=viewport_m, size_px=size_px,
                           geometry=self.env.cfg.geometry)

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "world": self.world.name, "seed": self.seed, "episode": self.episode,
                "physics_dt_s": self.config.physics_dt_s, "starts_paused": self.starts_paused,
                "goal": None if self.world.goal is None else [*self.world.goal.center, self.world.goal.radius_m]}
