"""Reference for the safety filter's speed and decisions: ``src/milo/nav/safety.py`` as of commit
3747aff, before the prefilter kernel and the inside-footprint stop, copied verbatim below this paragraph.
The benchmark (``bench/safety.py``) times it beside the filter and the tests check that both make the
same decisions on clouds with nothing inside the footprint (where this version drops points as
self-returns and the filter stops the robot).

Local obstacle safety filter: the last stage every velocity command passes (paper, App. "Local
Obstacle Safety Filter").

It reads raw obstacle points in the body frame (x forward, y left, z up, metres) and changes only
the command components that would bring the robot too close to an obstacle. Distances are measured
from the footprint rectangle, not from the robot's centre. In order:

1. Forward speed is scaled down linearly as the nearest point in the front corridor comes from
   ``slow_distance_m`` to ``critical_distance_m``, and is zero from there on. Backward passes.
2. Lateral motion toward a point in a side corridor nearer than ``lateral_block_distance_m`` is
   zeroed.
3. Points within ``critical_distance_m`` (all around the footprint): the lateral command becomes a
   push of ``push_speed_mps`` away from them, or zero when they lie on both sides; then each
   translation component is clamped toward zero until the motion approaches none of them. Because
   the distance to a convex footprint is convex along a straight line, this first-order rule is
   exact for a translation held over any time.
4. Yaw passes unless, over one control period of the filtered command, some point would end up
   within the critical distance and closer than it started; then yaw is zeroed.

So the filter never raises a component's magnitude nor flips its sign, except the lateral push, and
one control period of its output never brings the footprint closer to a point already within the
critical distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from milo.geometry import GO2, integrate_twist, world_to_body
from milo.rates import RATES

_ROUND_OFF_M = 1e-12
"""Distance changes below this are float round-off, not motion."""


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """Safety filter thresholds, tuned for a 0.9 m/s walk with 0.3 s of sensing and control delay."""

    critical_distance_m: float = 0.20
    """Forward stops and the push starts here: two 10 cm voxels of the LiDAR map."""
    slow_distance_m: float = 1.20
    """Forward slowing starts here; the 1.0 m ramp takes ~1.1 s at 0.9 m/s, well over e x 0.3 s of
    delay, so the slowed robot settles on the critical distance without overshooting it."""
    lateral_block_distance_m: float = 0.50
    """Lateral motion toward a side point nearer than this is zeroed: at 1 m/s the robot covers
    0.3 m in 0.3 s of delay and still stops outside the critical distance."""
    push_speed_mps: float = 0.10
    """Lateral speed away from points inside the critical distance (1 cm per control period)."""
    corridor_margin_m: float = 0.10
    """The front corridor is the footprint's width plus this on each side; the side corridors are
    its length plus this at front and rear (one voxel, for LiDAR noise)."""
    footprint_length_m: float = GO2.length_m
    """Footprint rectangle along body x, centred on the body origin."""
    footprint_width_m: float = GO2.width_m
    """Footprint rectangle along body y, centred on the body origin."""
    min_height_m: float = 0.05
    """(N, 3) points lower than this above the ground are ground returns and ignored."""
    max_height_m: float = 0.60
    """(N, 3) points higher than this pass over the ~0.4 m tall Go2 and are ignored."""
    control_period_s: float = 1.0 / RATES.control_hz
    """How long one command is held (10 Hz control); the yaw check looks this far ahead."""

    def __post_init__(self) -> None:
        positive = ("critical_distance_m", "footprint_length_m", "footprint_width_m", "control_period_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SafetyConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("push_speed_mps", "corridor_margin_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SafetyConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.slow_distance_m > self.critical_distance_m:
            raise ValueError("SafetyConfig.slow_distance_m must exceed critical_distance_m")
        if not self.lateral_block_distance_m >= self.critical_distance_m:
            raise ValueError("SafetyConfig.lateral_block_distance_m must be >= critical_distance_m")
        if not self.max_height_m > self.min_height_m:
            raise ValueError("SafetyConfig.max_height_m must exceed min_height_m")


class Intervention(StrEnum):
    """Why the filter changed a command; logged by the runtime and counted by the eval."""

    SLOW_FORWARD = "slow_forward"
    """Forward scaled down by the front-corridor ramp (to zero at the critical distance)."""
    BLOCK_LATERAL = "block_lateral"
    """Lateral motion toward a near side obstacle zeroed."""
    PUSH_AWAY = "push_away"
    """Lateral set to the push away from points inside the critical distance."""
    CRITICAL_LIMIT = "critical_limit"
    """A translation component clamped because it approached a point inside the critical distance."""
    BLOCK_YAW = "block_yaw"
    """Yaw zeroed because turning would swing the footprint into the critical distance."""


@dataclass(frozen=True, kw_only=True, eq=False)
class SafetyDecision:
    """The filtered command and why; clearances are inf when no point is in that region."""

    command: np.ndarray
    """(3,) filtered (forward_mps, lateral_mps, yaw_radps)."""
    requested: np.ndarray
    """(3,) command as given."""
    interventions: frozenset[Intervention]
    """What changed the command; empty when it passed unchanged."""
    nearest_m: float
    """Distance from the footprint to the nearest obstacle point."""
    front_clearance_m: float
    """Gap from the front face to the nearest point in the front corridor."""
    left_clearance_m: float
    """Gap from the left side to the nearest point in the left corridor."""
    right_clearance_m: float
    """Gap from the right side to the nearest point in the right corridor."""

    @property
    def intervened(self) -> bool:
        return bool(self.interventions)


def footprint_distance(
    points_xy: np.ndarray, half_length_m: float, half_width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Distances (M,) from a rectangle centred at the origin to points (M, 2), and unit normals (M, 2)
    from the rectangle's nearest point toward each point (zero for points inside, distance 0)."""
    half = np.array([half_length_m, half_width_m])
    gap = points_xy - np.clip(points_xy, -half, half)
    dist = np.hypot(gap[:, 0], gap[:, 1])
    normal = np.divide(gap, dist[:, None], out=np.zeros_like(gap), where=dist[:, None] > 0)
    return dist, normal


def _min(values: np.ndarray) -> float:
    return float(values.min()) if values.size else float("inf")


class SafetyFilter:
    """Reactive filter of body-frame velocity commands against nearby obstacle points."""

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()

    def filter(self, command: np.ndarray | tuple[float, float, float], points: np.ndarray) -> np.ndarray:
        """Safe (forward_mps, lateral_mps, yaw_radps) for a command and (N, 2 | 3) body-frame points."""
        return self.filter_verbose(command, points).command

    def filter_verbose(
        self, command: np.ndarray | tuple[float, float, float], points: np.ndarray
    ) -> SafetyDecision:
        """Like ``filter``, with the reasons and clearances for logging and evaluation.

        Rows of ``points`` with a non-finite value are dropped; so are points inside the footprint,
        taken as returns from the robot itself. An empty cloud passes the command through.
        """
        cfg = self.config
        requested = _check_command(command)
        xy = self._obstacles_xy(points)
        hl, hw = 0.5 * cfg.footprint_length_m, 0.5 * cfg.footprint_width_m
        dist, normal = footprint_distance(xy, hl, hw)
        outside = dist > 0
        xy, dist, normal = xy[outside], dist[outside], normal[outside]

        ahead = (xy[:, 0] > hl) & (np.abs(xy[:, 1]) <= hw + cfg.corridor_margin_m)
        beside = np.abs(xy[:, 0]) <= hl + cfg.corridor_margin_m
        front = _min(xy[ahead, 0] - hl)
        left = _min(xy[beside & (xy[:, 1] > hw), 1] - hw)
        right = _min(-xy[beside & (xy[:, 1] < -hw), 1] - hw)

        vx, vy, wz = (float(c) for c in requested)
        why: set[Intervention] = set()
        dc = cfg.critical_distance_m
        if vx > 0 and front < cfg.slow_distance_m:
            vx *= float(np.clip((front - dc) / (cfg.slow_distance_m - dc), 0.0, 1.0))
            why.add(Intervention.SLOW_FORWARD)
        block = cfg.lateral_block_distance_m
        if (vy > 0 and left <= block) or (vy < 0 and right <= block):
            vy = 0.0
            why.add(Intervention.BLOCK_LATERAL)

        n = normal[dist <= dc]
        on_left, on_right = bool(np.any(n[:, 1] > 0)), bool(np.any(n[:, 1] < 0))
        if on_left != on_right:
            pushed = min(vy, -cfg.push_speed_mps) if on_left else max(vy, cfg.push_speed_mps)
            if pushed != vy:
                vy = pushed
                why.add(Intervention.PUSH_AWAY)
        elif on_left and vy != 0:
            vy = 0.0
            why.add(Intervention.CRITICAL_LIMIT)
        # Keep n_x vx + n_y vy <= 0 for every critical point; n_y vy <= 0 already, so lo <= 0 <= hi.
        slack = -n[:, 1] * vy
        ahead_n, behind_n = n[:, 0] > 0, n[:, 0] < 0
        hi = _min(slack[ahead_n] / n[ahead_n, 0])
        lo = -_min(slack[behind_n] / -n[behind_n, 0])
        if not lo <= vx <= hi:
            vx = min(max(vx, lo), hi)
            why.add(Intervention.CRITICAL_LIMIT)

        if wz != 0 and xy.size:
            pose = integrate_twist(np.zeros(3), np.array([vx, vy, wz]), cfg.control_period_s)
            after, _ = footprint_distance(world_to_body(pose, xy), hl, hw)
            if np.any((after <= dc) & (after < dist - _ROUND_OFF_M)):
                wz = 0.0
                why.add(Intervention.BLOCK_YAW)

        return SafetyDecision(
            command=np.array([vx, vy, wz]),
            requested=requested,
            interventions=frozenset(why),
            nearest_m=_min(dist),
            front_clearance_m=front,
            left_clearance_m=left,
            right_clearance_m=right,
        )

    def _obstacles_xy(self, points: np.ndarray) -> np.ndarray:
        """(M, 2) finite obstacle points at a height that can hit the robot."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise ValueError(
                f"points must be an (N, 2) or (N, 3) body-frame array in metres, got {pts.shape}"
            )
        pts = pts[np.isfinite(pts).all(axis=1)]
        if pts.shape[1] == 3:
            z = pts[:, 2]
            pts = pts[(z >= self.config.min_height_m) & (z <= self.config.max_height_m)]
        return pts[:, :2]


def _check_command(command: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """The command as a float (3,) array, or ValueError saying what is wrong with it."""
    cmd = np.array(command, dtype=np.float64)
    if cmd.shape != (3,):
        raise ValueError(
            f"command must be 3 numbers (forward_mps, lateral_mps, yaw_radps), got shape {cmd.shape}"
        )
    names = ("forward_mps", "lateral_mps", "yaw_radps")
    bad = [f"{name}={value}" for name, value in zip(names, cmd, strict=True) if not np.isfinite(value)]
    if bad:
        raise ValueError(f"command has non-finite components: {', '.join(bad)}")
    return cmd
