"""Turn requests for a policy that does not read them: at a junction, the BEV it sees shows one way.

The shipped policies never saw the D-pad; they follow the walkable ground. ``JunctionGuide`` turns
the handler's pending request into what such a policy does read, the BEV:

- exits are the stretches of each side of the view's border where the walkable ground (closed over
  small segmentation holes) leaves it, within the robot's own patch of ground, neighbours nearer
  than ``merge_rad`` in bearing taken as one; those within
  ``forward_limit_rad`` of straight ahead lead on, the others lead back;
- a junction is in view when two or more exits lead on. There the guide keeps one: the most
  extreme exit on the requested side when there is one (the request is then taken), else the exit
  nearest straight ahead; every other leading exit's share of the ground (the pixels nearer that
  exit than any other) is painted ``paint_label`` beyond ``keep_radius_m`` of the robot, so the policy
  sees a road that bends into the kept exit;
- once a turn is taken the kept exit is followed by its direction in the world frame until it
  lies ahead (within ``done_rad``) or the junction leaves the view;
- a junction with no exit ahead and no request to take (the end of a tee), or a dead end, is a
  place to stop: the guide says ``waiting`` and the controller commands zero, as a guide dog stops
  at a kerb until the handler chooses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from milo.geometry import distance_to_occupied_px
from milo.spec import Label, pixel_to_body

TurnSide = str
"""``"none"``, ``"left"`` or ``"right"`` (``milo.nav.controller.TurnRequest``)."""

_GROUND = (Label.WALKABLE, Label.OBJECT, Label.PEDESTRIAN, Label.HANDLER, Label.ROBOT)
"""Labels that stand on the ground an exit is made of (people and objects do not cut a road)."""


@dataclass(frozen=True, kw_only=True)
class JunctionGuideConfig:
    """How exits are found and the way not taken is hidden."""

    viewport_m: float = 4.0
    """Side of the BEV the guide reads (the policy's)."""
    close_px: int = 9
    """Closing kernel (px) over the walkable ground: bridges segmentation holes before exits are read."""
    min_exit_m: float = 0.6
    """Narrowest border stretch that counts as an exit (narrower ones are holes, kerbs, corners)."""
    merge_rad: float = math.radians(35.0)
    """Neighbouring stretches whose middles are nearer than this in bearing are one exit (a road's
    end cut by a segmentation hole); the arms of a junction are 60 degrees or more apart."""
    forward_limit_rad: float = math.radians(110.0)
    """Exits within this of straight ahead lead on; the others lead back."""
    side_min_rad: float = math.radians(35.0)
    """An exit at least this far from straight ahead is on a side (a turn); nearer, it is ahead."""
    keep_radius_m: float = 0.9
    """Ground within this of the robot is never painted (it stands there, with its handler)."""
    done_rad: float = 0.35
    """A taken turn is done when its exit lies within this of straight ahead."""
    track_rad: float = math.radians(60.0)
    """A taken exit is found again as the exit nearest its world direction, within this."""
    paint_label: int = int(Label.OFFROAD)
    """What the hidden ground is painted as."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Exit:
    """Where the walkable ground leaves the view."""

    bearing_rad: float
    """Direction of the stretch's middle from the robot (body frame, left positive)."""
    width_m: float
    pixels: np.ndarray
    """(K, 2) row, col of the stretch's border pixels."""


@dataclass(frozen=True, kw_only=True)
class GuideStep:
    """What the guide did with one frame."""

    labels: np.ndarray
    """(H, W) the frame's labels with the ways not taken painted over."""
    junction: bool
    """A junction (two or more exits leading on) is in view."""
    turn_taken: bool = False
    """The pending request was taken at this step."""
    waiting: str | None = None
    """Why the robot should stand and wait for the handler (None: walk)."""


def _border_ring(size: int) -> np.ndarray:
    """(4 size - 4, 2) row, col of the image border, clockwise from the top-left corner."""
    top = [(0, c) for c in range(size)]
    right = [(r, size - 1) for r in range(1, size)]
    bottom = [(size - 1, c) for c in range(size - 2, -1, -1)]
    left = [(r, 0) for r in range(size - 2, 0, -1)]
    return np.array(top + right + bottom + left, dtype=np.int64)


def find_exits(labels: np.ndarray, cfg: JunctionGuideConfig) -> tuple[list[Exit], np.ndarray]:
    """The exits of a (H, W) label frame and the robot's patch of ground (closed, (H, W) bool)."""
    size = labels.shape[0]
    ground = np.isin(labels, _GROUND).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px))
    ground = cv2.morphologyEx(ground, cv2.MORPH_CLOSE, kernel)
    _, comp = cv2.connectedComponents(ground, connectivity=4)
    c = size // 2
    own = comp[c - 2: c + 2, c - 2: c + 2]
    own = own[own > 0]
    if not len(own):
        return [], np.zeros(labels.shape, dtype=bool)
    patch = comp == np.bincount(own).argmax()
    ring = _border_ring(size)
    on = patch[ring[:, 0], ring[:, 1]]
    if on.all() or not on.any():
        return [], patch
    start = int(np.argmin(on))  # a border pixel off the patch: runs do not wrap around it
    order = np.roll(np.arange(len(ring)), -start)
    res = cfg.viewport_m / size
    # a stretch ends where the ground does and at the view's corners, so that the way ahead and an
    # arm whose far side is beyond the view's top edge are two exits, not one around the corner
    side = np.repeat(np.arange(4), [size, size - 1, size - 1, size - 2])
    runs: list[list[int]] = []
    run: list[int] = []
    for k in [*order, order[0]]:
        if run and (not on[k] or side[k] != side[run[-1]]):
            runs.append(run)
            run = []
        if on[k]:
            run.append(k)

    def bearing(r: list[int]) -> float:
        x, y = pixel_to_body(*ring[r[len(r) // 2]], cfg.viewport_m, size)
        return math.atan2(float(y), float(x))

    merged: list[list[int]] = []
    for r in runs:
        if merged and abs(math.remainder(bearing(r) - bearing(merged[-1]), 2 * math.pi)) < cfg.merge_rad:
            merged[-1] = merged[-1] + r
        else:
            merged.append(r)
    if len(merged) > 1 and abs(math.remainder(bearing(merged[0]) - bearing(merged[-1]), 2 * math.pi)) < cfg.merge_rad:
        merged[0] = merged.pop() + merged[0]
    exits = [Exit(bearing_rad=bearing(r), width_m=len(r) * res, pixels=ring[r]) for r in merged
             if len(r) * res >= cfg.min_exit_m]
    return exits, patch


def hide_exits(labels: np.ndarray, patch: np.ndarray, exits: list[Exit], hidden: list[Exit],
               cfg: JunctionGuideConfig) -> np.ndarray:
    """``labels`` with the walkable pixels of the ``hidden`` exits' share of ``patch`` painted over."""
    if not hidden:
        return labels
    size = labels.shape[0]
    dist = np.empty((len(exits), size, size), dtype=np.float32)
    for i, e in enumerate(exits):
        seed = np.zeros((size, size), dtype=bool)
        seed[e.pixels[:, 0], e.pixels[:, 1]] = True
        dist[i] = distance_to_occupied_px(seed)
    owner = dist.argmin(axis=0)
    rows, cols = np.mgrid[0:size, 0:size]
    x, y = pixel_to_body(rows, cols, cfg.viewport_m, size)
    far = np.hypot(x, y) > cfg.keep_radius_m
    ids = [i for i, e in enumerate(exits) if any(e is h for h in hidden)]
    paint = far & patch & np.isin(owner, ids) & (labels == Label.WALKABLE)
    out = labels.copy()
    out[paint] = cfg.paint_label
    return out


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


class JunctionGuide:
    """One episode's turn handling (module docstring): a frame, the heading and the request in,
    the frame the policy should see out."""

    def __init__(self, config: JunctionGuideConfig | None = None) -> None:
        self.config = config or JunctionGuideConfig()
        self.taken_world_rad: float | None = None
        """World direction of the exit of a taken turn, while it is under way."""

    def reset(self) -> None:
        self.taken_world_rad = None

    def step(self, labels: np.ndarray, yaw_rad: float, turn: TurnSide) -> GuideStep:
        """Guide one (H, W) label frame seen at heading ``yaw_rad`` under the pending ``turn``."""
        cfg = self.config
        exits, patch = find_exits(labels, cfg)
        on = [e for e in exits if abs(e.bearing_rad) <= cfg.forward_limit_rad]
        junction = len(on) >= 2
        if self.taken_world_rad is not None:
            near = min(on, key=lambda e: abs(_wrap(yaw_rad + e.bearing_rad - self.taken_world_rad)), default=None)
            if not junction or near is None or \
                    abs(_wrap(yaw_rad + near.bearing_rad - self.taken_world_rad)) > cfg.track_rad:
                self.taken_world_rad = None
            else:
                self.taken_world_rad = yaw_rad + near.bearing_rad
                if abs(near.bearing_rad) <= cfg.done_rad:
                    self.taken_world_rad = None
                return GuideStep(labels=hide_exits(labels, patch, exits, [e for e in on if e is not near], cfg),
                                 junction=True)
        if not on:
            # the way back only: the road ends ahead (no exit at all: the robot is off any road)
            return GuideStep(labels=labels, junction=False, waiting="dead end ahead" if exits else None)
        if not junction:
            return GuideStep(labels=labels, junction=False)
        if turn in ("left", "right"):
            sign = 1.0 if turn == "left" else -1.0
            side = [e for e in on if sign * e.bearing_rad >= cfg.side_min_rad]
            if side:
                keep = max(side, key=lambda e: sign * e.bearing_rad)
                self.taken_world_rad = yaw_rad + keep.bearing_rad
                return GuideStep(labels=hide_exits(labels, patch, exits, [e for e in on if e is not keep], cfg),
                                 junction=True, turn_taken=True)
        ahead = [e for e in on if abs(e.bearing_rad) < cfg.side_min_rad]
        if not ahead:
            return GuideStep(labels=labels, junction=True, waiting="junction: press left or right to choose")
        keep = min(ahead, key=lambda e: abs(e.bearing_rad))
        return GuideStep(labels=hide_exits(labels, patch, exits, [e for e in on if e is not keep], cfg),
                         junction=True)


class GuidedView:
    """One episode's ``JunctionGuide`` and the stack of guided frames the policy sees (the runtime's
    and the simulator's stacks hold what the sensors saw; this one what the policy should)."""

    def __init__(self, config: JunctionGuideConfig | None = None) -> None:
        self.guide = JunctionGuide(config)
        self.frames: list[np.ndarray] = []

    def reset(self) -> None:
        self.guide.reset()
        self.frames = []

    def step(self, stack: np.ndarray, yaw_rad: float, turn: TurnSide) -> tuple[np.ndarray, GuideStep]:
        """The guided (9, H, W) uint8 stack for a BEV stack (9, H, W) whose newest frame was seen at
        heading ``yaw_rad``, and what the guide did."""
        from milo.spec import FRAME_STACK, colorize, decode

        newest = np.moveaxis(np.asarray(stack)[-3:], 0, -1)
        done = self.guide.step(decode(newest), yaw_rad, turn)
        frame = np.moveaxis(colorize(done.labels), -1, 0)
        self.frames = [*self.frames[1:], frame] if self.frames else [frame] * FRAME_STACK
        return np.concatenate(self.frames), done
