"""The walkable layer's shape ahead, from the fused BEV: junctions (branches left / right, straight on or not),
bends, dead ends and the path narrowing.

The BEV (``milo.spec``: 200 x 200 labels, 4 m, robot at the centre facing up) is resampled on a grid in the
travel frame (x along the direction of travel, y to the left) so that a corridor runs straight up it however
the body is turned. Ground is walkable, pedestrian, handler, robot or object pixels connected to the robot
(people and bins stand on ground); walls and off-road (or not yet seen) ground bound it. At every row the
lateral run of ground through the travel line gives the corridor's edges; a branch is ground that reaches well
beyond the edges the pair walks between now, over a stretch of rows ahead. Straight on is open when the far
rows have ground on the travel line and no LiDAR wall lies across it (the BEV sees 2 m ahead; the LiDAR's
walls reach further, so a tee's far wall is found before the BEV shows it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from milo.geometry import body_to_world
from milo.spec import BEV_SIZE_PX, DEFAULT_VIEWPORT_M, Label, body_to_pixel

LayoutKind = Literal["junction", "bend", "dead_end", "narrowing"]
GROUND = (Label.WALKABLE, Label.PEDESTRIAN, Label.HANDLER, Label.ROBOT, Label.OBJECT)
"""Labels standing on walkable ground (people and bins hide the floor, they do not end it)."""


@dataclass(frozen=True, kw_only=True)
class LayoutConfig:
    """Thresholds of the layout reading."""

    step_m: float = 0.04
    """Resampling grid in the travel frame (the BEV's 2 cm pixels, every other one)."""
    close_m: float = 0.2
    """Holes in the ground narrower than this are closed (segmentation gaps, the cuts people leave)."""
    behind_m: float = 0.8
    """Rows from this far behind the robot..."""
    ahead_m: float = 1.96
    """...to this far ahead (the 4 m BEV's edge)."""
    side_m: float = 1.96
    """Columns this far to each side."""
    here_rows_m: tuple[float, float] = (-0.6, 0.2)
    """Rows (travel x) where the corridor's current edges are measured."""
    min_width_here_m: float = 0.8
    """Less ground than this around the robot means the floor is not yet seen (start-up): no layout."""
    branch_depth_m: float = 0.4
    """A branch reaches at least this far beyond the current edge..."""
    branch_margin_m: float = 0.2
    """...counted from the edge plus this (a ragged segmentation edge is no branch)..."""
    branch_min_length_m: float = 0.4
    """...over at least this many metres of rows ahead of the robot."""
    straight_rows_m: tuple[float, float] = (1.4, 1.96)
    """Rows where straight on must still be ground..."""
    straight_min_width_m: float = 0.7
    """...in a run at least this wide through (or within ``straight_offset_m`` of) the travel line."""
    straight_offset_m: float = 0.3
    wall_lane_m: float = 0.3
    """A LiDAR wall cell within this of the travel line..."""
    wall_ahead_m: tuple[float, float] = (0.6, 3.2)
    """...this far ahead closes straight on (a dead end: only within the BEV, ``ahead_m``)."""
    bend_wall_share: float = 0.5
    """A single branch is a bend only where walls bound the other side along it (else the other side may
    simply not be seen yet: a junction coming into view); a dead end needs walls on both sides."""
    narrow_width_m: float = 1.4
    """The path narrows when the width ahead drops below this..."""
    narrow_ratio: float = 0.75
    """...and below this share of the width here..."""
    narrow_rows_m: tuple[float, float] = (0.6, 1.9)
    """...in these rows..."""
    narrow_min_rows: int = 5
    """...over at least this many consecutive rows (a door frame is 0.25 m deep; a hole is a row or two)."""
    axis_rows_m: float = 0.8
    """The ground's own axis is fitted over the rows this far behind and ahead of the robot..."""
    axis_min_rows: int = 20
    """...needing at least this many rows with both edges seen..."""
    axis_max_residual_m: float = 0.08
    """...lying this close to one line..."""
    axis_max_turn_rad: float = math.radians(35)
    """...and turned at most this far from the direction of travel."""


@dataclass(frozen=True, kw_only=True)
class Layout:
    """What the walkable layer ahead is, in the travel frame."""

    kind: LayoutKind | None
    """None: the path simply goes on."""
    options: tuple[str, ...] = ()
    """Ways on at a junction or bend, in the order left, straight, right."""
    distance_m: float | None = None
    """Along the direction of travel to the branch's (or the narrowing's) centre."""
    width_here_m: float | None = None
    """Width of the ground the pair walks on now."""
    width_ahead_m: float | None = None
    """Narrowest width ahead (narrowing only)."""

    @property
    def is_junction(self) -> bool:
        return self.kind == "junction"


@dataclass
class LayoutReader:
    """``read`` turns one BEV into a ``Layout``; it keeps the travel-frame grid between calls."""

    config: LayoutConfig = field(default_factory=LayoutConfig)
    viewport_m: float = DEFAULT_VIEWPORT_M

    def __post_init__(self) -> None:
        c = self.config
        self.xs = np.arange(c.ahead_m, -c.behind_m - 1e-9, -c.step_m)
        """Row positions (travel x), top row ahead."""
        self.ys = np.arange(c.side_m, -c.side_m - 1e-9, -c.step_m)
        """Column positions (travel y), left first."""
        self.centre_col = int(np.argmin(np.abs(self.ys)))
        self.robot_row = int(np.argmin(np.abs(self.xs)))
        k = 2 * int(round(c.close_m / c.step_m / 2)) + 1
        self._close = np.ones((k, k), dtype=np.uint8)

    # -- building blocks -------------------------------------------------------------------

    def _sample(self, labels: np.ndarray, delta_rad: float) -> np.ndarray:
        """(rows, cols) labels on the travel grid (255 outside the BEV); ``delta_rad``: travel minus body yaw."""
        if labels.shape != (BEV_SIZE_PX, BEV_SIZE_PX):
            raise ValueError(f"BEV labels: expected ({BEV_SIZE_PX}, {BEV_SIZE_PX}), got {labels.shape}")
        x, y = np.meshgrid(self.xs, self.ys, indexing="ij")
        body = body_to_world(np.array([0.0, 0.0, delta_rad]), np.stack([x, y], axis=-1))
        row, col = body_to_pixel(body[..., 0], body[..., 1], self.viewport_m, labels.shape[0])
        r, k = np.floor(row).astype(np.int64), np.floor(col).astype(np.int64)
        inside = (r >= 0) & (r < labels.shape[0]) & (k >= 0) & (k < labels.shape[1])
        out = np.full(x.shape, 255, dtype=np.uint8)
        out[inside] = labels[r[inside], k[inside]]
        return out

    def _ground(self, grid: np.ndarray) -> np.ndarray | None:
        """Ground connected to the robot on a travel grid (None: the robot stands on none)."""
        ground = np.isin(grid, GROUND)
        # segmentation holes and the thin cuts people leave in the floor layer are no edge; walls stay walls
        ground = cv2.morphologyEx(ground.astype(np.uint8), cv2.MORPH_CLOSE, self._close).astype(bool)
        ground &= grid != Label.WALL
        _, components = cv2.connectedComponents(ground.astype(np.uint8), connectivity=4)
        here = components[self.robot_row, self.centre_col]
        return None if here == 0 else components == here

    def _runs(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per row, the ground run through the travel line (or the nearest within ``straight_offset_m``):
        its left and right edge (travel y), NaN where there is none."""
        left = np.full(mask.shape[0], np.nan)
        right = np.full(mask.shape[0], np.nan)
        reach = int(round(self.config.straight_offset_m / self.config.step_m))
        cc = self.centre_col
        starts = sorted(range(max(cc - reach, 0), min(cc + reach, mask.shape[1] - 1) + 1), key=lambda k: abs(k - cc))
        for i, row in enumerate(mask):
            start = next((k for k in starts if row[k]), None)
            if start is None:
                continue
            off = np.flatnonzero(~row[:start])
            a = off[-1] + 1 if len(off) else 0
            off = np.flatnonzero(~row[start:])
            b = start + off[0] - 1 if len(off) else len(row) - 1
            left[i], right[i] = self.ys[a], self.ys[b]
        return left, right

    def _walled(self, grid: np.ndarray, edge: np.ndarray, side: str, around_x_m: float) -> bool:
        """Whether walls bound ``side`` (its run edges ``edge``) in the rows within 0.5 m of ``around_x_m``."""
        rows = np.flatnonzero((np.abs(self.xs - around_x_m) <= 0.5) & np.isfinite(edge))
        if not len(rows):
            return False
        sign = 1.0 if side == "left" else -1.0
        hits = 0
        for i in rows:
            beyond = sign * (self.ys - edge[i])
            hits += bool((grid[i, (beyond > 0) & (beyond <= 0.3)] == Label.WALL).any())
        return hits >= self.config.bend_wall_share * len(rows)

    # -- readings --------------------------------------------------------------------------

    def axis_correction(self, labels: np.ndarray, yaw_rad: float, heading_rad: float) -> float:
        """How far (radians, positive to the left) the ground's own axis near the robot is turned from
        ``heading_rad``: the slope of the ground runs' centres over the rows around the robot where both
        edges are seen inside the grid; 0 when they do not give a clean line (open ground, few rows)."""
        c = self.config
        ground = self._ground(self._sample(labels, math.remainder(heading_rad - yaw_rad, 2 * math.pi)))
        if ground is None:
            return 0.0
        left, right = self._runs(ground)
        rows = ((np.abs(self.xs) <= c.axis_rows_m) & np.isfinite(left) & (left < c.side_m - c.step_m)
                & (right > -c.side_m + c.step_m))
        if rows.sum() < c.axis_min_rows:
            return 0.0
        x, centre = self.xs[rows], 0.5 * (left[rows] + right[rows])
        slope, offset = np.polyfit(x, centre, 1)
        if np.std(centre - (slope * x + offset)) > c.axis_max_residual_m:
            return 0.0
        turn = math.atan(slope)
        return turn if abs(turn) <= c.axis_max_turn_rad else 0.0

    def read(self, labels: np.ndarray, yaw_rad: float, heading_rad: float,
             walls_travel_xy_m: np.ndarray | None = None) -> Layout:
        """The layout ahead of a robot whose body yaw is ``yaw_rad``, read along ``heading_rad`` (the
        corridor's axis); ``walls_travel_xy_m``: (N, 2) LiDAR wall cells in that frame (robot at the origin)."""
        c = self.config
        grid = self._sample(labels, math.remainder(heading_rad - yaw_rad, 2 * math.pi))
        ground = self._ground(grid)
        if ground is None:
            return Layout(kind=None)
        left, right = self._runs(ground)
        rows_here = (self.xs >= c.here_rows_m[0]) & (self.xs <= c.here_rows_m[1]) & np.isfinite(left)
        if not rows_here.any():
            return Layout(kind=None)
        left0, right0 = float(np.median(left[rows_here])), float(np.median(right[rows_here]))
        width_here = left0 - right0 + c.step_m
        if width_here < c.min_width_here_m:
            return Layout(kind=None, width_here_m=width_here)
        options: list[str] = []
        branch_x: list[float] = []
        for side, edge, sign, edge0 in (("left", left, 1.0, left0), ("right", right, -1.0, right0)):
            beyond = sign * (edge - edge0) >= c.branch_margin_m + c.branch_depth_m
            rows = np.flatnonzero(beyond & (self.xs >= 0.0) & np.isfinite(edge))
            if len(rows) * c.step_m >= c.branch_min_length_m:
                options.append(side)
                branch_x.append(float(self.xs[rows].mean()))
        far = (self.xs >= c.straight_rows_m[0]) & (self.xs <= c.straight_rows_m[1])
        far_width = (left - right + c.step_m)[far]
        straight = bool(np.isfinite(far_width).all() and (far_width >= c.straight_min_width_m).all())
        wall_x = np.zeros(0)
        if walls_travel_xy_m is not None and len(walls_travel_xy_m):
            w = np.asarray(walls_travel_xy_m)
            lane = (np.abs(w[:, 1]) <= c.wall_lane_m) & (w[:, 0] >= c.wall_ahead_m[0]) & (w[:, 0] <= c.wall_ahead_m[1])
            wall_x = w[lane, 0]
        straight = straight and not len(wall_x)
        if options:
            ways = [o for o in ("left", "straight", "right") if (o == "straight" and straight) or o in options]
            if len(ways) >= 2:
                return Layout(kind="junction", options=tuple(ways), distance_m=float(np.mean(branch_x)),
                              width_here_m=width_here)
            other = "right" if ways[0] == "left" else "left"
            if self._walled(grid, left if other == "left" else right, other, branch_x[0]):
                return Layout(kind="bend", options=tuple(ways), distance_m=branch_x[0], width_here_m=width_here)
            return Layout(kind=None, width_here_m=width_here)
        if not straight and (wall_x <= c.ahead_m).any():
            end = float(wall_x.min()) - 0.5
            if self._walled(grid, left, "left", end) and self._walled(grid, right, "right", end):
                return Layout(kind="dead_end", width_here_m=width_here)
        rows = (self.xs >= c.narrow_rows_m[0]) & (self.xs <= c.narrow_rows_m[1]) & np.isfinite(left)
        widths = np.where(rows, left - right + c.step_m, np.inf)
        narrow = widths < min(c.narrow_width_m, c.narrow_ratio * width_here)
        run = np.convolve(narrow.astype(np.int64), np.ones(c.narrow_min_rows, dtype=np.int64), mode="valid")
        if len(run) and run.max() >= c.narrow_min_rows:
            k = int(np.argmin(widths))
            return Layout(kind="narrowing", distance_m=float(self.xs[k]), width_here_m=width_here,
                          width_ahead_m=float(widths[k]))
        return Layout(kind=None, width_here_m=width_here)


def corridor_heading(heading_rad: float, wall_bands: np.ndarray | None, robot_xy_m: np.ndarray, *,
                     radius_m: float = 3.0, min_cells: int = 8, min_agreement: float = 0.6,
                     max_turn_rad: float = math.radians(35)) -> float:
    """The corridor's axis nearest ``heading_rad`` (the direction of travel) from the LiDAR's wall cells
    (``LidarObjects.wall_bands``: x, y, tangent yaw, ...) within ``radius_m``: walls run along the corridor or
    across it, so their tangents agree modulo 90 degrees. Reading the layout along the corridor rather than
    along a swerve keeps its edges parallel. Returns ``heading_rad`` when too few cells agree or the axis is
    more than ``max_turn_rad`` off."""
    if wall_bands is None or len(wall_bands) < min_cells:
        return heading_rad
    w = np.asarray(wall_bands)
    near = np.hypot(w[:, 0] - robot_xy_m[0], w[:, 1] - robot_xy_m[1]) <= radius_m
    if near.sum() < min_cells:
        return heading_rad
    z = np.exp(4j * w[near, 2]).mean()
    if abs(z) < min_agreement:
        return heading_rad
    turn = math.remainder(float(np.angle(z)) / 4 - heading_rad, math.pi / 2)
    return heading_rad + turn if abs(turn) <= max_turn_rad else heading_rad
