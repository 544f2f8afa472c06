"""Local obstacle safety filter: the last stage every velocity command passes (paper, App. "Local
Obstacle Safety Filter").

It reads raw obstacle points in the body frame (x forward, y left, z up, metres) and changes only
the command components that would bring the robot too close to an obstacle. Distances are measured
from the footprint rectangle, not from the robot's centre. In order:

0. Points inside a ``self_mask_boxes_m`` box are returns from the robot itself or its handle and are
   dropped. Any other point on or inside the footprint is touching the robot: the command becomes a
   full stop (forward, lateral and yaw zero, ``INSIDE_FOOTPRINT``) and the rules below do not apply.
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
critical distance (a point inside the footprint included: the robot then stands still).

Most of a sweep's ~30 k points can change nothing. One numba pass over the cloud finds the three
corridor clearances and keeps only the points that can: those within the critical distance plus the
farthest one control period of any output can move a footprint point, and the nearest. The rules then
run on those few, their per-point loops as numba kernels that take NumPy's float operations, so every
decision is the plain NumPy version's (``bench/reference_safety.py``, timed against in
``bench/safety.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numba import njit

from milo.geometry import GO2, integrate_twist, world_to_body
from milo.rates import RATES

_ROUND_OFF_M = 1e-12
"""Distance changes below this are float round-off, not motion."""
_KEEP_SLACK_M = 1e-6
"""Added to the distance within which a point can change a command, far above its round-off."""
_NEAREST_SLACK = 1e-9
"""Relative slack on squared distances for the nearest point's candidates (round-off is ~1e-16)."""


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
    self_mask_boxes_m: tuple[tuple[float, float, float, float, float, float], ...] = ()
    """Body-frame boxes (x_min, x_max, y_min, y_max, z_min, z_max) of what the LiDAR sees of the robot
    itself and of the handle, a calibration of the real robot; points inside one (bounds included;
    (N, 2) points by x and y only) are dropped. The simulated LiDAR does not see the robot: none."""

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
        for i, box in enumerate(self.self_mask_boxes_m):
            where = f"SafetyConfig.self_mask_boxes_m[{i}]"
            b = np.asarray(box, dtype=np.float64)
            if b.shape != (6,):
                raise ValueError(f"{where} must be 6 numbers (x_min, x_max, y_min, y_max, z_min, z_max), got {box!r}")
            if not np.isfinite(b).all():
                raise ValueError(f"{where} must be finite, got {box!r}")
            for axis, (lo, hi) in zip("xyz", b.reshape(3, 2), strict=True):
                if not lo < hi:
                    raise ValueError(f"{where}: {axis}_min {lo:g} must be < {axis}_max {hi:g}")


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
    INSIDE_FOOTPRINT = "inside_footprint"
    """Full stop: a point outside the self-mask is on or inside the footprint (reported even when the
    command was zero already)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class SafetyDecision:
    """The filtered command and why; clearances are inf when no point is in that region."""

    command: np.ndarray
    """(3,) filtered (forward_mps, lateral_mps, yaw_radps)."""
    requested: np.ndarray
    """(3,) command as given."""
    interventions: frozenset[Intervention]
    """What changed the command; empty when it passed unchanged (``INSIDE_FOOTPRINT`` always shows)."""
    nearest_m: float
    """Distance from the footprint to the nearest obstacle point (0 when one is inside it)."""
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
    """Reactive filter of body-frame velocity commands against nearby obstacle points.

    Construction filters one command, so that loading (or, after a change, compiling) the numba
    kernels, seconds, happens here and not in the first control period.
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        cfg = self.config
        ahead = [0.5 * cfg.footprint_length_m + 0.5 * cfg.critical_distance_m, 0.0,
                 0.5 * (cfg.min_height_m + cfg.max_height_m)]
        self.filter_verbose((0.1, 0.1, 0.1), np.array([ahead]))

    def filter(self, command: np.ndarray | tuple[float, float, float], points: np.ndarray) -> np.ndarray:
        """Safe (forward_mps, lateral_mps, yaw_radps) for a command and (N, 2 | 3) body-frame points."""
        return self.filter_verbose(command, points).command

    def filter_verbose(
        self, command: np.ndarray | tuple[float, float, float], points: np.ndarray
    ) -> SafetyDecision:
        """Like ``filter``, with the reasons and clearances for logging and evaluation.

        Rows of ``points`` with a non-finite value are dropped, and so are points in a self-mask box.
        An empty cloud passes the command through.
        """
        cfg = self.config
        requested = _check_command(command)
        vx, vy, wz = (float(c) for c in requested)
        # float(): an int field would otherwise compile the kernels again, in the control loop.
        hl, hw = 0.5 * float(cfg.footprint_length_m), 0.5 * float(cfg.footprint_width_m)
        dc, push = float(cfg.critical_distance_m), float(cfg.push_speed_mps)
        # No output moves the footprint farther than this (|forward| and |lateral| only shrink, but
        # for the push), so no point farther than the critical distance plus it can change anything.
        reach_m = self._reach_m(abs(vx), max(abs(vy), push), wz)
        front, left, right, inside, xy, dist, normal = _scan(
            _as_points(points), np.array(cfg.self_mask_boxes_m, dtype=np.float64).reshape(-1, 6), hl, hw,
            hw + float(cfg.corridor_margin_m), hl + float(cfg.corridor_margin_m), float(cfg.min_height_m),
            float(cfg.max_height_m), dc + reach_m + _KEEP_SLACK_M,
        )
        if inside:
            return SafetyDecision(command=np.zeros(3), requested=requested,
                                  interventions=frozenset({Intervention.INSIDE_FOOTPRINT}), nearest_m=0.0,
                                  front_clearance_m=front, left_clearance_m=left, right_clearance_m=right)

        why: set[Intervention] = set()
        if vx > 0 and front < cfg.slow_distance_m:
            vx *= float(np.clip((front - dc) / (cfg.slow_distance_m - dc), 0.0, 1.0))
            why.add(Intervention.SLOW_FORWARD)
        block = cfg.lateral_block_distance_m
        if (vy > 0 and left <= block) or (vy < 0 and right <= block):
            vy = 0.0
            why.add(Intervention.BLOCK_LATERAL)

        vx, vy, pushed, limited = _limit_critical(vx, vy, dist, normal, dc, push)
        if pushed:
            why.add(Intervention.PUSH_AWAY)
        if limited:
            why.add(Intervention.CRITICAL_LIMIT)

        if wz != 0:
            near_xy, near_dist = _within(xy, dist, dc + self._reach_m(vx, vy, wz) + _KEEP_SLACK_M)
            if len(near_dist) and self._yaw_approaches(np.array([vx, vy, wz]), near_xy, near_dist):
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

    def _yaw_approaches(self, command: np.ndarray, xy: np.ndarray, dist: np.ndarray) -> bool:
        """Rule 4: whether one control period of ``command`` ends with one of the points (M, 2) at
        footprint distances ``dist`` within the critical distance and closer than it started."""
        cfg = self.config
        pose = integrate_twist(np.zeros(3), command, cfg.control_period_s)
        half_length_m, half_width_m = 0.5 * float(cfg.footprint_length_m), 0.5 * float(cfg.footprint_width_m)
        after = _distances(world_to_body(pose, xy), half_length_m, half_width_m)
        return bool(np.any((after <= cfg.critical_distance_m) & (after < dist - _ROUND_OFF_M)))

    def _reach_m(self, vx: float, vy: float, wz: float) -> float:
        """The farthest a footprint point moves in one control period of (vx, vy, wz) when it turns (0 when
        it does not: rule 4 then does not look ahead): the translation plus the corner's rotation."""
        if wz == 0:
            return 0.0
        cfg = self.config
        t = cfg.control_period_s
        corner_m = 0.5 * math.hypot(cfg.footprint_length_m, cfg.footprint_width_m)
        # A rotation by a moves a point at radius r by 2 r sin(a / 2) <= r min(a, 2).
        return math.hypot(vx, vy) * t + corner_m * min(abs(wz) * t, 2.0)


def _as_points(points: np.ndarray) -> np.ndarray:
    """``points`` as a C-contiguous float64 (N, 2 | 3) array, or ValueError."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must be an (N, 2) or (N, 3) body-frame array in metres, got {pts.shape}")
    return np.ascontiguousarray(pts)


@njit(cache=True)
def _scan(points, self_mask, half_length_m, half_width_m, front_half_width_m, side_half_length_m, min_height_m,
          max_height_m, keep_m):
    """(front, left, right, inside, xy, dist, normal): the corridor clearances over the obstacle points
    outside the footprint, whether one is on or inside it, and the (M, 2) outside points within
    ``keep_m`` of the footprint or about as near as the nearest, with ``footprint_distance`` of them.
    Obstacle points are the rows with finite values, for (N, 3) within the height band, in no (K, 6)
    ``self_mask`` box. Every value takes the float operations NumPy takes for it (``hypot`` is the C
    library's in both), so they are the same numbers."""
    n, has_z = points.shape[0], points.shape[1] == 3
    # Points outside the boxes' common x, y bounds (most of them) skip the per-box test.
    masking = self_mask.shape[0] > 0
    mask_lo_x, mask_hi_x = (self_mask[:, 0].min(), self_mask[:, 1].max()) if masking else (0.0, 0.0)
    mask_lo_y, mask_hi_y = (self_mask[:, 2].min(), self_mask[:, 3].max()) if masking else (0.0, 0.0)
    sq = np.empty(n)
    front = left = right = nearest_sq = np.inf
    inside = False
    for i in range(n):
        sq[i] = np.nan
        # Height first: ground returns, the most common rejection, come in runs along a sweep.
        if has_z and not min_height_m <= points[i, 2] <= max_height_m:
            continue
        x, y = points[i, 0], points[i, 1]
        ax, ay = abs(x), abs(y)
        if not (ax < np.inf and ay < np.inf):
            continue
        if masking and mask_lo_x <= x <= mask_hi_x and mask_lo_y <= y <= mask_hi_y and _in_box(points, i, self_mask):
            continue
        gx, gy = ax - half_length_m, ay - half_width_m
        if gx <= 0 and gy <= 0:
            inside = True
            continue
        gx, gy = max(gx, 0.0), max(gy, 0.0)
        sq[i] = gx * gx + gy * gy
        nearest_sq = min(nearest_sq, sq[i])
        if x > half_length_m and ay <= front_half_width_m:
            front = min(front, x - half_length_m)
        if ax <= side_half_length_m:
            if y > half_width_m:
                left = min(left, y - half_width_m)
            elif y < -half_width_m:
                right = min(right, -y - half_width_m)
    bound = max(keep_m * keep_m, nearest_sq * (1 + _NEAREST_SLACK))
    m = 0
    for i in range(n):
        if sq[i] <= bound:
            m += 1
    xy = np.empty((m, 2))
    m = 0
    for i in range(n):
        if sq[i] <= bound:
            xy[m, 0], xy[m, 1] = points[i, 0], points[i, 1]
            m += 1
    dist = _distances(xy, half_length_m, half_width_m)
    normal = np.empty((m, 2))
    for i in range(m):
        normal[i, 0] = (xy[i, 0] - min(max(xy[i, 0], -half_length_m), half_length_m)) / dist[i]
        normal[i, 1] = (xy[i, 1] - min(max(xy[i, 1], -half_width_m), half_width_m)) / dist[i]
    return front, left, right, inside, xy, dist, normal


@njit(cache=True)
def _in_box(points, i, boxes):
    """Whether row ``i`` of (N, 2 | 3) ``points`` lies in one of the (K, 6) boxes (by x and y for (N, 2))."""
    for b in range(boxes.shape[0]):
        if (boxes[b, 0] <= points[i, 0] <= boxes[b, 1] and boxes[b, 2] <= points[i, 1] <= boxes[b, 3]
                and (points.shape[1] == 2 or boxes[b, 4] <= points[i, 2] <= boxes[b, 5])):
            return True
    return False


@njit(cache=True)
def _limit_critical(vx, vy, dist, normal, critical_distance_m, push_speed_mps):
    """Rule 3: (vx, vy, pushed, limited) for the points at ``dist`` (M,) with outward ``normal`` (M, 2)."""
    on_left = on_right = pushed = limited = False
    for i in range(len(dist)):
        if dist[i] <= critical_distance_m:
            on_left |= normal[i, 1] > 0
            on_right |= normal[i, 1] < 0
    if on_left != on_right:
        push = min(vy, -push_speed_mps) if on_left else max(vy, push_speed_mps)
        if push != vy:
            vy, pushed = push, True
    elif on_left and vy != 0:
        vy, limited = 0.0, True
    # Keep n_x vx + n_y vy <= 0 for every critical point; n_y vy <= 0 already, so lo <= 0 <= hi.
    hi = lo = np.inf
    for i in range(len(dist)):
        if dist[i] <= critical_distance_m:
            slack = -normal[i, 1] * vy
            if normal[i, 0] > 0:
                hi = min(hi, slack / normal[i, 0])
            elif normal[i, 0] < 0:
                lo = min(lo, slack / -normal[i, 0])
    lo = -lo
    if not lo <= vx <= hi:
        vx, limited = min(max(vx, lo), hi), True
    return vx, vy, pushed, limited


@njit(cache=True)
def _within(xy, dist, bound_m):
    """The points (M, 2) and their distances (M,) with a distance up to ``bound_m``."""
    keep = np.flatnonzero(dist <= bound_m)
    return xy[keep], dist[keep]


@njit(cache=True)
def _distances(xy, half_length_m, half_width_m):
    """``footprint_distance(xy, ...)[0]`` by the same float operations (``hypot`` is the C library's in
    both NumPy and numba), without NumPy's per-call costs."""
    dist = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        dist[i] = math.hypot(x - min(max(x, -half_length_m), half_length_m), y - min(max(y, -half_width_m),
                                                                                    half_width_m))
    return dist


def _check_command(command: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """The command as a float (3,) array, or ValueError saying what is wrong with it."""
    cmd = np.array(command, dtype=np.float64)
    if cmd.shape != (3,):
        raise ValueError(
            f"command must be 3 numbers (forward_mps, lateral_mps, yaw_radps), got shape {cmd.shape}"
        )
    if not np.isfinite(cmd).all():
        names = ("forward_mps", "lateral_mps", "yaw_radps")
        bad = [f"{name}={value}" for name, value in zip(names, cmd, strict=True) if not np.isfinite(value)]
        raise ValueError(f"command has non-finite components: {', '.join(bad)}")
    return cmd
