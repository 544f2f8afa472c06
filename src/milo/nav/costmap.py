"""The costmap baseline (paper, "Costmap Baseline"): five Bezier candidates scored on the walkable
ground that the front camera sees, the least-cost one tracked through an intermediate goal point.

Everything here works on a walkable mask in the BEV image frame of ``milo.spec`` (row 0 ahead,
columns to the right), so the same planner runs on the simulator's ground truth and on the
onboard segmentation projected to the ground. What makes it the paper's baseline, and what the
evaluation measures against the policy:

- it sees only a forward field of view with a near blind zone (the ground under and right in
  front of the camera is out of the image), nothing beside or behind the robot;
- a candidate's cost is how early its sampled points (on the curve and at the robot's half width
  beside it) leave the walkable area; points in the blind zone are assumed walkable, as the
  segmentation prompt assumes the robot stands on the path; points outside the field of view
  count as not walkable, being unseen;
- equal costs go to straight first, then the rightmost candidate (paper, Fig. "Costmap");
- it knows nothing about the handler.

Beyond the paper it honours the handler's turn request (DESIGN.md): while a turn is pending, the
extreme candidate on the requested side wins wherever it is walkable to within ``turn_max_cost``
(a branch of a junction; the milder candidates do not count, as a wide straight path leaves them
free), and the request counts as taken from then on. While a turn is pending the tracker checks
for that opening at every step, not only when it replans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from milo.geometry import bezier, body_to_world, world_to_body
from milo.spec import BEV_SIZE_PX, body_to_pixel, pixel_to_body

CANDIDATES: tuple[str, ...] = ("extreme_left", "left", "straight", "right", "extreme_right")
"""Candidate names, in the order of ``CostmapConfig.chord_angles_rad``."""

TIE_ORDER: tuple[str, ...] = ("straight", "extreme_right", "right", "left", "extreme_left")
"""Preference among equal costs: straight over lateral, then the rightmost."""

TURN_CANDIDATES: dict[str, str] = {"left": "extreme_left", "right": "extreme_right"}
"""The candidate that takes a pending turn request of each side."""

TURN_IN_PLACE = "turn_in_place"
"""The decision when no candidate stays walkable ``min_free_m`` past the blind zone (e.g. facing a wall)."""


@dataclass(frozen=True, kw_only=True)
class CostmapConfig:
    """Camera view, candidate curves and tracking gains of the baseline."""

    viewport_m: float = 8.0
    """Side of the BEV the planner reads; 8 m so that the camera's range fits ahead of the robot."""
    size_px: int = BEV_SIZE_PX
    camera_x_m: float = 0.30
    """Camera position on the body x axis (the Go2's head)."""
    hfov_rad: float = math.radians(120.0)
    """Horizontal field of view of the rectified front camera image (the Go2's wide-angle camera)."""
    blind_range_m: float = 0.60
    """Ground nearer than this to the camera is below the image's lower edge."""
    max_range_m: float = 3.8
    """Ground farther than this is not projected (segmentation too coarse)."""
    chord_m: float = 2.2
    """Straight-line distance from the robot to every candidate's end point."""
    chord_angles_rad: tuple[float, ...] = (math.radians(50), math.radians(25), 0.0, -math.radians(25),
                                           -math.radians(50))
    """Direction of each end point (left positive) in ``CANDIDATES`` order. Each candidate is the
    cubic Bezier of the circular arc leaving the robot straight ahead through its end point, so
    the extreme ones turn by 100 degrees on a 1.4 m radius, enough for a corner of a 1.6 m corridor."""
    samples: int = 40
    """Points sampled along each candidate for the traversability check."""
    check_half_width_m: float = 0.26
    """Each sample is also checked this far to either side of the curve: the safety filter's front
    corridor (robot half width 0.155 m + 0.1 m), so that a curve the filter would stop on is not
    taken as free. The handler's extra width is not checked: the baseline does not know where
    the handler is."""
    goal_arc_m: float = 1.5
    """Arc length along the chosen candidate to the intermediate goal point."""
    replan_within_m: float = 1.0
    """``CostmapTracker`` holds its goal (world frame) until the robot is this near it or past it."""
    max_yaw_radps: float = 0.5
    min_speed_frac: float = 0.25
    """Tracking slows down to keep the pursued arc under the yaw limit, to no less than this share
    of the walking speed."""
    min_free_m: float = 0.5
    """A candidate is usable only if it stays walkable this far (arc length) past its first visible point."""
    recover_yaw_radps: float = -0.5
    """Turn in place at this rate (right, the tie rule's side) while no candidate is usable. The
    paper names no recovery; without one the baseline stands still in front of a wall that entered
    its blind zone until the time limit, which measures nothing about the handler."""
    cost_levels: int = 20
    """Costs are quantised to this many levels, so near-equal candidates tie as the paper's do."""
    turn_max_cost: float = 0.15
    """A pending turn takes its side's extreme candidate when at most this share of it is untraversable:
    its last part ends 1.7 m to the side, beyond every path's edge (the widest, 3 m, leaves it 0.25
    untraversable), so only a branch opens it this far."""
    turn_complete_rad: float = 1.2
    """A turn once taken goes on (the most extreme open candidate of its side wins) until the heading has
    changed by this much; otherwise the straight candidate, free again halfway through the turn, would
    pull the robot back onto the path it left."""

    def __post_init__(self) -> None:
        if len(self.chord_angles_rad) != len(CANDIDATES):
            raise ValueError(f"CostmapConfig.chord_angles_rad needs {len(CANDIDATES)} values, "
                             f"got {self.chord_angles_rad}")
        if not 0 < self.blind_range_m < self.max_range_m:
            raise ValueError("CostmapConfig: need 0 < blind_range_m < max_range_m")


@dataclass(frozen=True, kw_only=True, eq=False)
class CostmapDecision:
    """One planning step: the chosen candidate, every cost, the goal point and the command."""

    choice: str
    costs: np.ndarray
    """(5,) costs in [0, 1] in ``CANDIDATES`` order; 0 = fully traversable."""
    goal_body_m: np.ndarray
    """(2,) intermediate goal point in the body frame."""
    command: np.ndarray
    """(3,) (forward_mps, lateral_mps, yaw_radps)."""
    turn_taken: bool = False
    """The choice takes the pending turn request."""


def candidate_curves(cfg: CostmapConfig) -> np.ndarray:
    """(5, S, 2) body-frame points of the cubic Bezier candidates, each leaving the robot straight ahead."""
    out = []
    for theta in cfg.chord_angles_rad:
        end = cfg.chord_m * np.array([math.cos(theta), math.sin(theta)])
        turn = 2.0 * theta
        # control arm of the Bezier that best matches a circular arc turning by ``turn``
        arm = cfg.chord_m / 3.0 if theta == 0 else \
            4.0 / 3.0 * math.tan(turn / 4.0) * cfg.chord_m / (2.0 * math.sin(theta))
        p = np.array([[0.0, 0.0], [arm, 0.0], end - arm * np.array([math.cos(turn), math.sin(turn)]), end])
        out.append(bezier(p, cfg.samples))
    return np.stack(out)


def camera_view(cfg: CostmapConfig, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(visible, blind) masks for body-frame ground points: inside the camera's field of view and
    range, and inside the near blind zone of that field of view."""
    dx, dy = np.asarray(x_m) - cfg.camera_x_m, np.asarray(y_m)
    rng = np.hypot(dx, dy)
    in_fov = (dx > 0) & (np.abs(np.arctan2(dy, dx)) <= 0.5 * cfg.hfov_rad)
    return in_fov & (rng >= cfg.blind_range_m) & (rng <= cfg.max_range_m), (dx <= 0) | (rng < cfg.blind_range_m)


def visible_mask(cfg: CostmapConfig) -> np.ndarray:
    """(H, W) bool: BEV pixels the camera sees."""
    rows, cols = np.mgrid[0: cfg.size_px, 0: cfg.size_px]
    x, y = pixel_to_body(rows, cols, cfg.viewport_m, cfg.size_px)
    return camera_view(cfg, x, y)[0]


class CostmapPlanner:
    """Stateless planner: a walkable BEV mask in, a candidate and a velocity command out."""

    def __init__(self, config: CostmapConfig | None = None) -> None:
        self.config = cfg = config or CostmapConfig()
        self.curves = candidate_curves(cfg)
        self.visible = visible_mask(cfg)
        tangent = np.gradient(self.curves, axis=1)
        normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        # (3, 5, S, 2): the curve and its two side lines at the robot's half width
        probes = np.stack([self.curves + s * cfg.check_half_width_m * normal for s in (0.0, 1.0, -1.0)])
        seen, blind = camera_view(cfg, probes[..., 0], probes[..., 1])
        self._seen, self._blind = seen, blind & ~seen
        row, col = body_to_pixel(probes[..., 0], probes[..., 1], cfg.viewport_m, cfg.size_px)
        self._row = np.clip(np.floor(row).astype(np.int64), 0, cfg.size_px - 1)
        self._col = np.clip(np.floor(col).astype(np.int64), 0, cfg.size_px - 1)
        arc = np.concatenate([np.zeros((len(CANDIDATES), 1)),
                              np.cumsum(np.linalg.norm(np.diff(self.curves, axis=1), axis=2), axis=1)], axis=1)
        self._goal_index = np.argmin(np.abs(arc - cfg.goal_arc_m), axis=1)
        first_seen = np.argmax(seen.any(axis=0), axis=1)
        reach = arc[np.arange(len(CANDIDATES)), first_seen] + cfg.min_free_m
        self._usable_from = np.array([np.searchsorted(a, r) for a, r in zip(arc, reach, strict=True)])

    def _first_bad(self, walkable: np.ndarray) -> np.ndarray:
        """(5,) index of each candidate's first untraversable sample (``samples`` if none)."""
        cfg = self.config
        if walkable.shape != (cfg.size_px, cfg.size_px):
            raise ValueError(f"walkable mask must be ({cfg.size_px}, {cfg.size_px}), got {walkable.shape}")
        ok = ((walkable.astype(bool)[self._row, self._col] & self._seen) | self._blind).all(axis=0)
        return np.where(ok.all(axis=1), cfg.samples, np.argmin(ok, axis=1))

    def costs(self, walkable: np.ndarray) -> np.ndarray:
        """(5,) cost per candidate: 1 - (share of the curve before its first untraversable point)."""
        return 1.0 - self._first_bad(walkable) / self.config.samples

    def choose(self, costs: np.ndarray) -> int:
        """Index (into ``CANDIDATES``) of the least-cost candidate, ties broken by ``TIE_ORDER``."""
        levels = np.round(np.asarray(costs) * self.config.cost_levels)
        best = levels.min()
        return next(CANDIDATES.index(n) for n in TIE_ORDER if levels[CANDIDATES.index(n)] == best)

    def plan(self, walkable: np.ndarray, speed_mps: float,
             turn: Literal["none", "left", "right"] = "none", turning: bool = False) -> CostmapDecision:
        """Choose a candidate on ``walkable`` (BEV frame, bool) and pure-pursue its goal point at a
        walking speed ``speed_mps``; a pending ``turn`` takes its side's extreme candidate where that
        one is open (``turn_max_cost``), and a turn under way (``turning``) the most extreme open one
        of its side."""
        first_bad = self._first_bad(walkable)
        costs = 1.0 - first_bad / self.config.samples
        if (first_bad < self._usable_from).all():
            return CostmapDecision(choice=TURN_IN_PLACE, costs=costs, goal_body_m=np.zeros(2),
                                   command=np.array([0.0, 0.0, self.config.recover_yaw_radps]))
        k = self.choose(costs)
        taken = False
        if turn != "none":
            side = [TURN_CANDIDATES[turn], turn] if turning else [TURN_CANDIDATES[turn]]
            open_ = [CANDIDATES.index(n) for n in side if costs[CANDIDATES.index(n)] <= self.config.turn_max_cost]
            if open_:
                k, taken = open_[0], True
        goal = self.curves[k, self._goal_index[k]]
        return CostmapDecision(choice=CANDIDATES[k], costs=costs, goal_body_m=goal,
                               command=self.track(goal, speed_mps), turn_taken=taken)

    def _turn_open(self, costs: np.ndarray, turn: Literal["left", "right"]) -> bool:
        return bool(costs[CANDIDATES.index(TURN_CANDIDATES[turn])] <= self.config.turn_max_cost)

    def turn_open(self, walkable: np.ndarray, turn: Literal["left", "right"]) -> bool:
        """Whether ``walkable`` opens the branch a pending ``turn`` would take."""
        return self._turn_open(self.costs(walkable), turn)

    def track(self, goal_body_m: np.ndarray, speed_mps: float) -> np.ndarray:
        """Pure pursuit: the arc through the goal point has curvature 2 y / d^2; the speed drops as far
        as needed (down to ``min_speed_frac``) to follow it within the yaw limit."""
        cfg = self.config
        g = np.asarray(goal_body_m, dtype=np.float64)
        curvature = 2.0 * g[1] / max(float(g @ g), 1e-6)
        v = float(speed_mps)
        if abs(curvature) * v > cfg.max_yaw_radps:
            v = max(cfg.max_yaw_radps / abs(curvature), cfg.min_speed_frac * v)
        yaw = float(np.clip(v * curvature, -cfg.max_yaw_radps, cfg.max_yaw_radps))
        return np.array([v, 0.0, yaw])


class CostmapTracker:
    """The baseline's loop: plan, turn the goal point into the odom frame and track it until the
    robot comes within ``replan_within_m`` of it (or passes it), then plan again.

    Holding the goal in the world frame is what carries the robot past an obstacle that has moved
    into the camera's blind zone; replanning from scratch there would see free ground and head
    straight into it."""

    def __init__(self, config: CostmapConfig | None = None) -> None:
        self.planner = CostmapPlanner(config)
        self.goal_world_m: np.ndarray | None = None
        self.last: CostmapDecision | None = None
        self.turn_taken = False
        """Whether the last ``step`` committed to the pending turn request."""
        self.turning: tuple[Literal["left", "right"], float] | None = None
        """The side and start heading of a turn under way."""

    def reset(self) -> None:
        self.goal_world_m = None
        self.last = None
        self.turn_taken = False
        self.turning = None

    def step(self, walkable: np.ndarray, pose: np.ndarray, speed_mps: float,
             turn: Literal["none", "left", "right"] = "none") -> np.ndarray:
        """(3,) command for a walkable BEV mask (camera view) seen at odom ``pose`` (x, y, yaw) and a
        pending ``turn`` request (see ``turn_taken``). While a turn is pending or under way it replans
        at every step."""
        cfg = self.planner.config
        goal = None if self.goal_world_m is None else world_to_body(pose, self.goal_world_m)
        self.turn_taken = False
        if self.turning is not None and abs(math.remainder(pose[2] - self.turning[1], 2 * math.pi)) \
                >= cfg.turn_complete_rad:
            self.turning = None
        side = self.turning[0] if self.turning is not None else turn
        replan_for_turn = self.turning is not None or (turn != "none" and self.planner.turn_open(walkable, turn))
        if replan_for_turn or goal is None or goal[0] <= 0.0 or float(np.hypot(*goal)) < cfg.replan_within_m:
            self.last = self.planner.plan(walkable, speed_mps, side, turning=self.turning is not None)
            if self.last.turn_taken and self.turning is None:
                self.turning = (side, float(pose[2]))
                self.turn_taken = True
            turning = self.last.choice == TURN_IN_PLACE
            self.goal_world_m = None if turning else body_to_world(pose, self.last.goal_body_m)
            return self.last.command
        return self.planner.track(goal, speed_mps)
