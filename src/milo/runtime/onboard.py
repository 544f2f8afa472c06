"""The onboard runtime: the paper's five loops, from a robot backend's streams to its velocity commands.

- ``lidar`` (5 Hz, on each new sweep): the voxel map; keeps the sweep's points near the robot for the
  safety filter;
- ``odometry`` (18 Hz): pose history, handle encoders -> handler;
- ``camera`` (4 Hz, on each new frame): segmentation and detection (outside the perception lock),
  then floor projection and linking;
- ``policy`` (4 Hz): the fused BEV stack and the handler's command -> the controller's twist;
- ``control`` (10 Hz): D-pad presses -> state machine; the newest twist through the safety filter on
  the newest raw points -> the backend. It repeats the last twist between policy steps.

Every loop first checks the health of every stream (staleness per ``milo.rates.STALE``, the
backend's connection); any fault (a stale stream, a non-finite value, an exception in a loop, a lost
backend) makes the loop that found it command zero and stop the robot at once, is recorded with its
reason, and leaves the robot stopped until it is healthy again and the handler presses centre.

The loops are plain methods (``tick(loop, now_s)``) so that the same code runs on threads in real time
and on a simulated clock (``milo.runtime.scheduler``).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.geometry import integrate_twist, world_to_body
from milo.nav.controller import NavController, NavInput
from milo.nav.safety import SafetyConfig, SafetyFilter
from milo.perception.errors import PerceptionInputError
from milo.perception.pipeline import PerceptionPipeline, PipelineConfig
from milo.perception.types import CameraFrame, HandleReading, LidarScan, Odometry
from milo.rates import RATES, STALE, Rates, StaleBounds
from milo.robot.base import STREAMS, BackendError, HandleSource, RobotBackend
from milo.runtime.dpad import DpadStateMachine, Mode, SpeedSteps, Transition
from milo.runtime.faults import LOOPS, FaultInjector
from milo.spec import FRAME_STACK, colorize


@dataclass(frozen=True, kw_only=True)
class RuntimeConfig:
    """Rates, bounds and stage settings of the onboard runtime."""

    rates: Rates = RATES
    stale: StaleBounds = STALE
    speed_steps: SpeedSteps = field(default_factory=SpeedSteps)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    safety_range_m: float = 3.0
    """Raw points farther than this from the robot (each axis) are not handed to the safety filter:
    its slowing ramp ends at 1.2 m from the footprint."""
    startup_grace_s: float = 5.0
    """Until every stream has once been fresh, a missing or stale stream is not yet a fault, only a reason
    not to move; after this long it is (loading compiled kernels and the policy takes seconds)."""
    odometry_history_s: float = 2.0
    """Poses kept for placing sweeps and frames at their stamps."""
    extrapolate_max_s: float = 0.3
    """A pose is extrapolated from the newest odometry at most this far ahead."""

    def periods_s(self) -> dict[str, float]:
        r = self.rates
        return {"lidar": 1 / r.lidar_hz, "odometry": 1 / r.odometry_hz, "camera": 1 / r.camera_hz,
                "policy": 1 / r.policy_hz, "control": 1 / r.control_hz}


@dataclass(frozen=True, kw_only=True)
class PlannedCommand:
    """The controller's newest twist."""

    twist: np.ndarray
    t_s: float
    """The policy step it belongs to (its staleness counts from here)."""
    ready_s: float
    """When it was ready (the end of the computation)."""
    lidar_stamp_s: float
    """Newest sweep in the BEV it was computed from."""


@dataclass(frozen=True, kw_only=True)
class StopRecord:
    """One time the runtime commanded zero and called the robot's stop."""

    t_s: float
    why: str
    """The fault key, or ``paused``."""


class Runtime:
    """The onboard stack around one backend and one controller; see the module docstring."""

    def __init__(self, backend: RobotBackend, controller: NavController, *, pipeline: PerceptionPipeline | None = None,
                 handle: HandleSource | None = None, config: RuntimeConfig | None = None,
                 sinks: Sequence[Any] = (), injector: FaultInjector | None = None, speed_mps: float = 0.9) -> None:
        self.config = cfg = config or RuntimeConfig()
        self.backend = backend
        self.handle_source = handle if handle is not None else backend
        self.controller = controller
        self.pipeline = pipeline or PerceptionPipeline(config=cfg.pipeline)
        self.safety = SafetyFilter(cfg.safety)
        self.sinks = list(sinks)
        """Consumers of what the runtime sees and does (the recorder, a movie, a live view): any object
        with some of the methods ``lidar(scan)``, ``odometry(odo)``, ``camera(frame)``, ``handle(reading)``,
        ``dpad(press)``, ``camera_analysis(frame, analysis)``, ``bev(t_s, labels, degraded)``,
        ``scene(t_s, pose, fused, lidar_objects)`` (each policy step: the odom pose, the ``FusedBev`` and
        the pipeline's ``LidarObjects`` or None), ``command(t_s, requested, sent, interventions)``,
        ``state(t_s, data)``, ``transition(tr)`` (each ``Transition`` of the state machine: presses
        acknowledged, mode changes, faults), ``fault(t_s, data)``, ``event(t_s, text, level)``; each call
        must return at once."""
        self.injector = injector
        self.clock = backend.clock
        self.machine = DpadStateMachine(speed_mps, paused=backend.starts_paused, steps=cfg.speed_steps)
        self.start_s = self.clock.now()
        self._lock = threading.RLock()
        self._perception = threading.Lock()
        self._history: deque[Odometry] = deque()
        self._seen: dict[str, float] = {}
        self._fresh = dict.fromkeys(STREAMS, False)
        self._started = False
        self._near_points: np.ndarray = np.zeros((0, 3))
        self._stack: deque[np.ndarray] = deque(maxlen=FRAME_STACK)
        self._command: PlannedCommand | None = None
        self._last_latency_stamp = -math.inf
        self.transitions: list[Transition] = []
        self._waiting: str | None = None
        """Why the controller last stood still for the handler to choose (None: walking)."""
        """Everything the state machine did, in order."""
        self.stops: list[StopRecord] = []
        self.commands: list[tuple[float, float, float, float]] = []
        """(t_s, vx, vy, wz) sent to the backend at every control step (after the filter)."""
        self.interventions: list[list[str]] = []
        """Safety filter interventions at every control step."""
        self.latencies_s: list[float] = []
        """Per new sweep: from its stamp to the first command computed from a BEV containing it."""
        self.command_delays_s: list[float] = []
        """Per new controller command: from when it was ready to the first control step that sent it."""
        self._last_used_command_s = -math.inf
        self.errors: list[str] = []
        """Exceptions caught in the loops (each also a fault)."""
        self.controller.reset()
        self._record("state", self._state_json())

    # -- shared helpers ------------------------------------------------------------------

    def _record(self, kind: str, *args: Any) -> None:
        """Hand a message to every sink that takes ``kind`` (state, fault and event messages are stamped
        now). A sink that fails is dropped with an event; it never stops the robot."""
        if not self.sinks:
            return
        if kind in ("state", "fault", "event"):
            args = (self.clock.now(), *args)
        for sink in list(self.sinks):
            fn = getattr(sink, kind, None)
            if fn is None:
                continue
            try:
                fn(*args)
            except Exception as e:  # a broken sink is reported and dropped; the loops go on
                with contextlib.suppress(ValueError):  # another loop may have dropped it first
                    self.sinks.remove(sink)
                self.errors.append(f"sink {type(sink).__name__} failed on {kind}: {type(e).__name__}: {e}")
                self._record("event", f"{type(sink).__name__} stopped: {type(e).__name__}: {e}", "error")

    def _state_json(self) -> dict[str, Any]:
        m = self.machine
        return {"mode": m.mode.value, "speed_mps": m.speed_mps, "turn": m.turn, "faults": dict(m.faults)}

    def _apply(self, transitions: list[Transition]) -> None:
        """Log transitions; they change state, so the new state is recorded too."""
        if not transitions:
            return
        self.transitions.extend(transitions)
        for tr in transitions:
            self._record("transition", tr)
            self._record("event", f"{tr.kind}: {tr.text}", "warning" if tr.kind == "fault" else "info")
        self._record("state", self._state_json())

    def halt(self, why: str) -> None:
        """Command zero and call the robot's stop, now (a fault, a pause, the end)."""
        try:
            self.backend.send_velocity(0.0, 0.0, 0.0)
        except Exception as e:  # a dead link cannot take the zero; stop() below is the second try
            self.errors.append(f"send_velocity(0) during stop: {type(e).__name__}: {e}")
        try:
            self.backend.stop()
        except Exception as e:
            self.errors.append(f"stop(): {type(e).__name__}: {e}")
        self.stops.append(StopRecord(t_s=self.clock.now(), why=why))

    def fault(self, key: str, reason: str, now_s: float) -> None:
        """Report an active fault; a new one stops the robot at once (in the calling loop)."""
        with self._lock:
            transitions = self.machine.set_fault(key, reason, now_s)
            if transitions:
                self.halt(key)
                self._record("fault", {"key": key, "reason": reason})
            self._apply(transitions)

    def clear(self, key: str, now_s: float) -> None:
        with self._lock:
            self._apply(self.machine.clear_fault(key, now_s))

    def _read(self, stream: str, now_s: float) -> Any:
        source = self.handle_source if stream == "handle" else self.backend
        msg = getattr(source, stream)()
        return self.injector.stream(stream, msg, now_s) if self.injector is not None else msg

    def pose_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(pose, twist) at ``t_s`` from the odometry history: interpolated between messages,
        extrapolated (at most ``extrapolate_max_s``) after the newest."""
        with self._lock:
            hist = list(self._history)
        if not hist:
            raise PerceptionInputError("no odometry yet")
        if t_s >= hist[-1].stamp_s or len(hist) == 1:
            last = hist[-1] if t_s >= hist[-1].stamp_s else hist[0]
            dt = min(max(t_s - last.stamp_s, 0.0), self.config.extrapolate_max_s)
            return integrate_twist(np.asarray(last.pose), np.asarray(last.twist), dt), np.asarray(last.twist)
        k = next(i for i, o in enumerate(hist) if o.stamp_s > t_s)
        if k == 0:
            return np.asarray(hist[0].pose), np.asarray(hist[0].twist)
        a, b = hist[k - 1], hist[k]
        w = (t_s - a.stamp_s) / max(b.stamp_s - a.stamp_s, 1e-9)
        pa, pb = np.asarray(a.pose), np.asarray(b.pose)
        yaw = pa[2] + w * math.remainder(pb[2] - pa[2], 2 * math.pi)
        return np.array([*(pa[:2] + w * (pb[:2] - pa[:2])), yaw]), np.asarray(b.twist)

    # -- health --------------------------------------------------------------------------

    def check_health(self, now_s: float) -> None:
        """Staleness of every stream and the backend's connection, as faults."""
        cfg = self.config
        starting = not self._started and now_s - self.start_s <= cfg.startup_grace_s
        for stream in STREAMS:
            msg = self._read(stream, now_s)
            key = f"{stream}_stale"
            bound = cfg.stale.for_stream(stream)
            age = math.inf if msg is None else now_s - msg.stamp_s
            self._fresh[stream] = age <= bound
            if self._fresh[stream]:
                self.clear(key, now_s)
            elif not starting:
                self.fault(key, f"no {stream} message since the start" if msg is None else
                           f"newest {stream} message is {age:.2f} s old (bound {bound:.2f} s)", now_s)
        self._started = self._started or self.ready
        health = self.backend.health()
        if self.injector is not None:
            health = self.injector.health(health, now_s)
        if not health.connected:
            self.fault("disconnected", f"robot connection lost ({health.last_error or 'no reason given'})", now_s)
        else:
            self.clear("disconnected", now_s)

    # -- the loops -----------------------------------------------------------------------

    def tick(self, loop: str, now_s: float) -> None:
        """Run one tick of ``loop``; an exception in it is a fault of that loop, never the end."""
        key = f"crash:{loop}"
        try:
            if self.injector is not None:
                self.injector.before_tick(loop, now_s)
            self.check_health(now_s)
            getattr(self, f"_{loop}")(now_s)
        except Exception as e:  # any failure in a loop stops the robot and is recorded
            self.errors.append(f"{loop} at t={now_s:.3f} s: {type(e).__name__}: {e}")
            self.fault(key, f"{type(e).__name__}: {e}", now_s)
        else:
            self.clear(key, now_s)

    def _new(self, stream: str, msg: Any) -> bool:
        if msg is None or msg.stamp_s <= self._seen.get(stream, -math.inf):
            return False
        self._seen[stream] = msg.stamp_s
        return True

    def _lidar(self, now_s: float) -> None:
        scan: LidarScan | None = self._read("lidar", now_s)
        if not self._history or not self._new("lidar", scan):
            return
        try:
            scan.validated()
            if not np.isfinite(scan.points_odom_m).all() or not np.isfinite(scan.point_dt_s).all():
                raise PerceptionInputError(f"lidar sweep at t={scan.stamp_s:.3f} s has non-finite points")
        except PerceptionInputError as e:
            self.fault("lidar_invalid", str(e), now_s)
            return
        self.clear("lidar_invalid", now_s)
        pose, twist = self.pose_at(scan.stamp_s)
        with self._perception:
            self.pipeline.on_lidar(scan, pose, twist)
        pts = np.asarray(scan.points_odom_m)
        near = np.abs(pts[:, :2] - pose[:2]).max(axis=1) <= self.config.safety_range_m
        self._near_points = pts[near]
        self._record("lidar", scan)

    def _odometry(self, now_s: float) -> None:
        odo: Odometry | None = self._read("odometry", now_s)
        if self._new("odometry", odo):
            try:
                odo.validated()
            except PerceptionInputError as e:
                self.fault("odometry_invalid", str(e), now_s)
            else:
                self.clear("odometry_invalid", now_s)
                with self._lock:
                    self._history.append(odo)
                    while self._history and odo.stamp_s - self._history[0].stamp_s > self.config.odometry_history_s:
                        self._history.popleft()
                self._record("odometry", odo)
        reading: HandleReading | None = self._read("handle", now_s)
        if self._new("handle", reading):
            # no perception lock: on_handle only swaps the handler estimate (one reference), so the 18 Hz
            # loop never waits for a voxel-map update or a camera frame
            self.pipeline.on_handle(reading)
            error = self.pipeline.handle_error
            if error is not None:
                self.fault("handle_invalid", error, now_s)
            else:
                self.clear("handle_invalid", now_s)
            self._record("handle", reading)

    def _camera(self, now_s: float) -> None:
        frame: CameraFrame | None = self._read("camera", now_s)
        if not self._history or not self._new("camera", frame):
            return
        try:
            analysis = self.pipeline.analyse_camera(frame)
            pose, _ = self.pose_at(frame.stamp_s)
            with self._perception:
                self.pipeline.integrate_camera(frame, analysis, pose)
        except PerceptionInputError as e:
            self.fault("camera_invalid", str(e), now_s)
            return
        self.clear("camera_invalid", now_s)
        self._record("camera", frame)
        self._record("camera_analysis", frame, analysis)

    def _policy(self, now_s: float) -> None:
        if not self._history:
            return
        pose, _ = self.pose_at(now_s)
        with self._perception:
            fused = self.pipeline.bev(pose, now_s)
            lidar_stamp = self.pipeline.lidar_stamp_s
        frame = np.moveaxis(colorize(fused.labels), -1, 0)
        if not self._stack:
            self._stack.extend([frame] * FRAME_STACK)
        else:
            self._stack.append(frame)
        with self._lock:
            command = self.machine.command
            if command.turn != "none" and not self.controller.takes_turn_requests:
                self._apply(self.machine.cancel_turn(
                    now_s, f"the {self.controller.name} controller cannot take turn requests"))
                command = self.machine.command

        def walkable(viewport_m: float) -> np.ndarray:
            with self._perception:
                return self.pipeline.walkable(pose, viewport_m)

        decision = self.controller.decide(NavInput(bev_stack=np.concatenate(self._stack), pose=pose, t_s=now_s,
                                                   command=command, walkable=walkable))
        twist = np.asarray(decision.twist, dtype=np.float64)
        if self.injector is not None:
            twist = self.injector.policy(twist, now_s)
        if twist.shape != (3,) or not np.isfinite(twist).all():
            self.fault("policy_invalid", f"controller {self.controller.name!r} returned {twist.tolist()}", now_s)
            return
        self.clear("policy_invalid", now_s)
        with self._lock:
            self._command = PlannedCommand(twist=twist, t_s=now_s, ready_s=self.clock.now(), lidar_stamp_s=lidar_stamp)
            if decision.turn_taken:
                self._apply(self.machine.turn_taken(now_s))
            waiting = decision.waiting
            if waiting is not None and waiting != self._waiting:  # said once per stop, spoken by the sinks
                self._apply([Transition(t_s=now_s, kind="turn", text=f"waiting: {waiting}")])
            self._waiting = waiting
        if lidar_stamp > self._last_latency_stamp:
            self._last_latency_stamp = lidar_stamp
            self.latencies_s.append(self.clock.now() - lidar_stamp)
        self._record("bev", now_s, fused.labels, fused.degraded)
        self._record("scene", now_s, pose, fused, self.pipeline.lidar_objects)

    def _control(self, now_s: float) -> None:
        presses = self.handle_source.drain_dpad()
        with self._lock:
            was_moving = self.machine.moving
            for p in presses:
                self._record("dpad", p)
                self._apply(self.machine.press(p.button, p.stamp_s))
            if was_moving and not self.machine.moving:
                self.halt("paused" if self.machine.mode == Mode.PAUSED else "stopped")
            command = self._command
            moving = self.machine.moving
        requested = np.zeros(3)
        sent = np.zeros(3)
        interventions: list[str] = []
        if moving and command is not None and self.ready:
            age = now_s - command.t_s
            if age > self.config.stale.command_s:
                self.fault("command_stale", f"newest command is {age:.2f} s old (bound "
                           f"{self.config.stale.command_s:.2f} s)", now_s)
            else:
                self.clear("command_stale", now_s)
                requested = command.twist
                if command.ready_s > self._last_used_command_s:
                    self._last_used_command_s = command.ready_s
                    self.command_delays_s.append(self.clock.now() - command.ready_s)
                pose, _ = self.pose_at(now_s)
                pts = self._near_points
                body = np.column_stack([world_to_body(pose, pts[:, :2]), pts[:, 2]]) if len(pts) else pts
                decision = self.safety.filter_verbose(requested, body)
                sent = decision.command
                interventions = sorted(i.value for i in decision.interventions)
        with self._lock:  # a fault found meanwhile by another loop has halted the robot under this lock
            if not self.machine.moving:
                sent = np.zeros(3)
            try:
                self.backend.send_velocity(*(float(v) for v in sent))
            except BackendError as e:
                self.fault("disconnected", str(e), now_s)
        self.commands.append((now_s, *(float(v) for v in sent)))
        self.interventions.append(interventions)
        self._record("command", now_s, requested, sent, interventions)

    # -- lifecycle -----------------------------------------------------------------------

    def loops(self) -> list[tuple[str, float, str | None]]:
        """(name, period_s, trigger stream or None) of every loop, in scheduling order."""
        periods = self.config.periods_s()
        triggers = {"lidar": "lidar", "camera": "camera"}
        return [(name, periods[name], triggers.get(name)) for name in LOOPS]

    def shutdown(self, why: str) -> None:
        """Stop the robot for good (end of run, Ctrl-C)."""
        with self._lock:
            self.halt(why)
            self._record("event", f"stopped: {why}", "info")

    @property
    def mode(self) -> Mode:
        return self.machine.mode

    @property
    def ready(self) -> bool:
        """Every stream is fresh: the robot may move (before this, the start-up waits without a fault for
        up to ``startup_grace_s``)."""
        return all(self._fresh.values())
