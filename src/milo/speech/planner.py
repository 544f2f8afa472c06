"""What to say and when: the runtime's inputs in, ``Utterance``s out, deterministic for the same inputs.

- Safety first (faults, the safety filter stopping the pair, a person about to walk into it), then the
  D-pad's acknowledgements, then the scene (junctions, people coming towards us, obstacles, the path
  narrowing, people ahead or passing).
- One voice: the planner models when the previous message ends (its length at ``chars_per_s``). A safety
  message cuts anything else short; an acknowledgement cuts a scene message or an older acknowledgement (the
  newest press is what the handler wants confirmed); a scene message waits for silence.
- At most one scene message per ``scene_interval_s``, the most urgent at that moment; nothing announced is
  repeated unless it changes (a person who was ahead now comes towards us, a junction shows another way).
- Times are the runtime's clock as the inputs carry it, never the wall clock, so a run on the simulated clock
  says the same things at the same times whatever the machine.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milo.geometry import world_to_body
from milo.speech.layout import Layout, LayoutConfig, LayoutReader, corridor_heading
from milo.speech.phrasing import (
    Message,
    acknowledge,
    clock_hour,
    say_distance,
    say_fault,
    say_options,
    travel_heading,
)
from milo.speech.scene import ObstacleFilter, PedestrianTracker, SceneConfig, Seen
from milo.speech.utterance import Priority, Utterance


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Rates, priorities and the voice's timing model."""

    scene_interval_s: float = 3.0
    """At most one scene message per this many seconds (start to start)."""
    chars_per_s: float = 12.5
    """Speaking rate of the voice model (Piper's joe and espeak-ng at 175 words/min: 10-15 characters/s)."""
    gap_s: float = 0.3
    """Silence after each message."""
    ack_max_wait_s: float = 5.0
    """An acknowledgement still waiting after this long (behind fault messages) is dropped."""
    layout_after_m: float = 1.5
    """No layout message before the pair has walked this far (the floor beside and behind is not yet seen)."""
    layout_confirm: int = 2
    """Consecutive steps a layout must be read the same before it is announced."""
    junction_range_m: float = 2.5
    """Junctions and bends are announced when their centre is at most this far ahead."""
    same_junction_m: float = 3.0
    """A layout within this of one announced is the same one (a bend or narrowing that turns out to be a
    junction is announced again as one)."""
    memory_s: float = 60.0
    """Announced objects and junctions are remembered this long."""
    safety_uncut_s: float = 0.5
    """The first this-many seconds of a safety message are never cut by an acknowledgement."""
    blocked_steps: int = 3
    """Control steps with the filter holding back a walking command before "stopping: path blocked"."""
    blocked_clear_s: float = 3.0
    """...said again only after this long moving freely."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    layout: LayoutConfig = field(default_factory=LayoutConfig)


@dataclass
class _Pending:
    message: Message
    since_s: float


@dataclass
class _Said:
    """Something announced: where it was (odom), what was said about it and when."""

    xy_m: np.ndarray
    what: str
    t_s: float


class SpeechPlanner:
    """Feed it the runtime's inputs in time order; each call returns what to say now (often nothing)."""

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = cfg = config or PlannerConfig()
        self._layout = LayoutReader(cfg.layout)
        self._obstacles = ObstacleFilter(cfg.scene)
        self._people = PedestrianTracker(cfg.scene)
        self._pending: list[_Pending] = []
        self._busy_until = -math.inf
        self._busy_priority = Priority.SCENE
        self._current: tuple[Message, float] | None = None
        self._last_scene_s = -math.inf
        self._poses: deque[tuple[float, np.ndarray]] = deque(maxlen=40)
        self._walked_m = 0.0
        self._layout_streak: tuple[str | None, int] = (None, 0)
        self._layout_coming = False
        self._junction_in_view = False
        self._said_objects: list[_Said] = []
        self._said_people: dict[int, str] = {}
        self._said_layouts: list[_Said] = []
        self._faults: list[str] = []
        self._mode = "walking"
        self._blocked_steps = 0
        self._blocked_said = False
        self._free_since = math.inf

    # -- inputs ----------------------------------------------------------------------------

    def on_transition(self, now_s: float, kind: str, text: str) -> list[Utterance]:
        """One ``milo.runtime.dpad.Transition`` (its ``kind`` and ``text``) handled at ``now_s``."""
        if kind == "fault":
            self._faults.append(text.split(": ", 1)[0])
        elif kind == "fault_cleared":
            self._faults = [f for f in self._faults if f != text.removesuffix(" cleared")]
        message = acknowledge(kind, text, self._faults, self._junction_in_view)
        if message is not None:
            self._wait(message, now_s)
        return self._flush(now_s)

    def on_state(self, now_s: float, data: dict[str, Any]) -> list[Utterance]:
        """A runtime state record: its ``mode`` tells a blocked path from a pause."""
        self._mode = str(data.get("mode", self._mode))
        return self._flush(now_s)

    def on_command(self, now_s: float, requested_mps: float, sent_mps: float) -> list[Utterance]:
        """One control step's forward command before and after the safety filter."""
        cfg = self.config
        held_back = self._mode == "walking" and requested_mps >= 0.3 and sent_mps <= 0.05
        self._blocked_steps = self._blocked_steps + 1 if held_back else 0
        if held_back or sent_mps <= 0.05:
            self._free_since = math.inf
        else:
            self._free_since = min(self._free_since, now_s)
            if now_s - self._free_since >= cfg.blocked_clear_s:
                self._blocked_said = False
        if self._blocked_steps >= cfg.blocked_steps and not self._blocked_said:
            self._blocked_said = True
            self._wait(Message(text="stopping: path blocked", kind="obstacle", priority=Priority.SAFETY,
                               topic="blocked"), now_s)
        return self._flush(now_s)

    def on_scene(self, t_s: float, pose: np.ndarray, fused: Any, lidar_objects: Any) -> list[Utterance]:
        """One policy step: the odom pose, the ``FusedBev`` and the pipeline's ``LidarObjects`` (or None)."""
        cfg = self.config
        pose = np.asarray(pose, dtype=np.float64)
        if self._poses:
            self._walked_m += float(np.hypot(*(pose[:2] - self._poses[-1][1][:2])))
        self._poses.append((t_s, pose))
        heading = travel_heading([t for t, _ in self._poses], np.array([p for _, p in self._poses]), t_s)
        walls = None if lidar_objects is None else lidar_objects.wall_bands
        obstacles = self._obstacles.update([] if lidar_objects is None else lidar_objects.objects, pose[:2],
                                           heading)
        people = self._people.update(t_s, fused.pedestrians, fused.handler, pose, heading, self._velocity(), walls)
        layout = self._read_layout(fused.labels, pose, heading, walls)
        self._forget(t_s)
        out = self._flush(t_s)
        for p in people:
            # a warning states where the person is now: said at once or not at all (the next step re-reads it)
            new = p.motion == "close" and self._said_people.get(p.track) != "close"
            if new and self._may_say(Priority.SAFETY, t_s):
                self._said_people[p.track] = "close"
                warning = _placed(f"careful: person, {clock_hour(p.bearing_rad)} o'clock", "pedestrian",
                                  Priority.SAFETY, p)
                out.append(self._speak(warning, t_s))
        if self._pending or t_s < self._busy_until or t_s - self._last_scene_s < cfg.scene_interval_s - 1e-9:
            return out
        message = self._choose(t_s, layout, obstacles, people)
        if message is not None:
            self._last_scene_s = t_s
            out.append(self._speak(message, t_s))
        return out

    # -- scene -----------------------------------------------------------------------------

    def _velocity(self) -> np.ndarray:
        """The robot's ground velocity (odom) over the last second of poses."""
        if len(self._poses) < 2:
            return np.zeros(2)
        (t0, p0), (t1, p1) = self._poses[max(len(self._poses) - 5, 0)], self._poses[-1]
        return (p1[:2] - p0[:2]) / max(t1 - t0, 1e-6)

    def _read_layout(self, labels: np.ndarray, pose: np.ndarray, heading: float,
                     walls: np.ndarray | None) -> tuple[Layout, np.ndarray] | None:
        """The layout along the corridor and where it is (odom), once read of the same kind ``layout_confirm``
        times in a row (the ways it shows may change as more of it comes into view); None when the path simply
        goes on."""
        cfg = self.config
        if self._walked_m < cfg.layout_after_m:
            return None
        axis = corridor_heading(heading, walls, pose[:2])
        if axis == heading:
            axis += self._layout.axis_correction(labels, float(pose[2]), heading)
        walls_travel = None
        if walls is not None and len(walls):
            walls_travel = world_to_body(np.array([pose[0], pose[1], axis]), np.asarray(walls)[:, :2])
        layout = self._layout.read(labels, float(pose[2]), axis, walls_travel)
        seen, n = self._layout_streak
        self._layout_streak = (layout.kind, n + 1 if layout.kind == seen else 1)
        self._junction_in_view = layout.is_junction
        self._layout_coming = layout.kind in ("junction", "bend", "dead_end")
        if layout.kind is None or self._layout_streak[1] < cfg.layout_confirm:
            return None
        ahead = layout.distance_m or 0.0
        return layout, pose[:2] + ahead * np.array([math.cos(axis), math.sin(axis)])

    def _choose(self, t_s: float, layout: tuple[Layout, np.ndarray] | None, obstacles: list[Seen],
                people: list[Seen]) -> Message | None:
        """The most urgent scene message not yet said: a junction (or bend, dead end), a person coming towards
        us, an obstacle, the path narrowing, a person ahead or passing."""
        cfg = self.config
        late: Message | None = None
        if layout is not None:
            lay, at = layout
            text = _layout_text(lay)
            same = [s for s in self._said_layouts if np.hypot(*(s.xy_m - at)) <= cfg.same_junction_m]
            new = not same or (lay.is_junction and not any(s.what.startswith("junction") for s in same))
            if new and (lay.distance_m is None or lay.distance_m <= cfg.junction_range_m):
                message = Message(text=text, kind="junction", priority=Priority.SCENE, topic="layout")
                if lay.kind != "narrowing":
                    self._said_layouts.append(_Said(xy_m=at, what=text, t_s=t_s))
                    return message
                late = message
        for p in people:
            if p.motion == "coming" and self._said_people.get(p.track) not in ("coming", "close"):
                self._said_people[p.track] = "coming"
                return _placed(f"person coming towards us, {clock_hour(p.bearing_rad)} o'clock", "pedestrian",
                               Priority.SCENE, p)
        for o in obstacles:
            xy = np.asarray(o.xy_m)
            if not any(np.hypot(*(s.xy_m - xy)) <= cfg.scene.same_object_m and s.what == o.name
                       for s in self._said_objects):
                self._said_objects.append(_Said(xy_m=xy, what=o.name, t_s=t_s))
                return _placed(f"{o.name} at {_where(o)}", "obstacle", Priority.SCENE, o)
        if self._layout_coming and layout is None:
            return None  # a junction coming into view, not yet confirmed, takes the next slot
        if late is not None:
            self._said_layouts.append(_Said(xy_m=layout[1], what=late.text, t_s=t_s))
            return late
        for p in people:
            if p.motion in ("ahead", "passing") and self._said_people.get(p.track) is None:
                self._said_people[p.track] = p.motion
                side = "left" if p.y_m > 0 else "right"
                text = f"person passing on the {side}, {_where(p)}" if p.motion == "passing" else \
                    f"person ahead, {_where(p)}"
                return _placed(text, "pedestrian", Priority.SCENE, p)
        return None

    def _forget(self, t_s: float) -> None:
        keep = self.config.memory_s
        self._said_objects = [s for s in self._said_objects if t_s - s.t_s <= keep]
        self._said_layouts = [s for s in self._said_layouts if t_s - s.t_s <= keep]

    # -- the voice -------------------------------------------------------------------------

    def _wait(self, message: Message, now_s: float) -> None:
        """Queue ``message``, replacing one still waiting on its topic."""
        self._pending = [p for p in self._pending if p.message.topic != message.topic]
        self._pending.append(_Pending(message=message, since_s=now_s))

    def _flush(self, now_s: float) -> list[Utterance]:
        """Say what waits, highest priority first, as far as the voice model allows; faults waiting together
        become one message. A fault message said again (after an acknowledgement cut it) waits for silence
        without holding back what comes after it, and is dropped once its faults have cleared."""
        self._pending = [p for p in self._pending if now_s - p.since_s <= self.config.ack_max_wait_s
                         and not (p.message.again and p.message.topic.removeprefix("fault:") not in self._faults)]
        out: list[Utterance] = []
        while self._pending:
            self._pending.sort(key=lambda p: (p.message.priority, p.since_s))
            chosen = None
            for head in self._pending:
                first, taken = head.message, [head]
                if first.topic.startswith("fault:"):
                    taken = [p for p in self._pending if p.message.topic.startswith("fault:")]
                    words = dict.fromkeys(p.message.text.removeprefix("stopping: ") for p in taken)
                    first = Message(text="stopping: " + ", ".join(words), kind="fault", priority=Priority.SAFETY,
                                    topic=first.topic, again=all(p.message.again for p in taken))
                if now_s >= self._busy_until if first.again else self._may_say(first.priority, now_s):
                    chosen = (first, taken)
                    break
                if not first.again:
                    break  # a message said for the first time keeps its place: what comes after it waits
            if chosen is None:
                break
            first, taken = chosen
            self._pending = [p for p in self._pending if all(p is not q for q in taken)]
            out.append(self._speak(first, now_s))
        return out

    def _may_say(self, priority: Priority, now_s: float) -> bool:
        """Whether a message of ``priority`` may start now: silence, or it cuts what is playing. Safety cuts
        anything else; an acknowledgement cuts the scene, an older acknowledgement, and a safety message once
        its first ``safety_uncut_s`` have been said (the handler often presses because of it, and must hear
        within 0.5 s that the press was taken; the cut message is said again after)."""
        busy = self._busy_priority
        if now_s >= self._busy_until or priority < busy or priority == busy == Priority.ACK:
            return True
        current = self._current
        return (priority == Priority.ACK and busy == Priority.SAFETY and current is not None
                and now_s - current[1] >= self.config.safety_uncut_s)

    def _speak(self, message: Message, now_s: float) -> Utterance:
        cfg = self.config
        current = self._current
        if (current is not None and now_s < self._busy_until and current[0].priority == Priority.SAFETY
                and message.priority == Priority.ACK and current[0].clock is None):
            # an acknowledgement cut a fault message short: it comes again after, if its faults are still there
            active = [k for k in self._faults if say_fault(k) in current[0].text]
            if active:
                self._wait(dataclasses.replace(current[0], again=True, topic="fault:" + active[0],
                                               text="stopping: " + ", ".join(dict.fromkeys(map(say_fault, active)))),
                           now_s)
        self._current = (message, now_s)
        self._busy_until = now_s + len(message.text) / cfg.chars_per_s + cfg.gap_s
        self._busy_priority = message.priority
        return Utterance(t_s=now_s, text=message.text, kind=message.kind, priority=message.priority,
                         clock=message.clock, distance_m=message.distance_m)


def _where(seen: Seen) -> str:
    """ "1 o'clock, 3 metres"."""
    return f"{clock_hour(seen.bearing_rad)} o'clock, {say_distance(seen.distance_m)}"


def _placed(text: str, kind: str, priority: Priority, seen: Seen, topic: str = "scene") -> Message:
    """A message about ``seen`` carrying the clock hour and the unrounded distance it states."""
    return Message(text=text, kind=kind, priority=priority, topic=topic, clock=clock_hour(seen.bearing_rad),
                   distance_m=seen.distance_m)


def _layout_text(layout: Layout) -> str:
    if layout.kind == "junction":
        return f"junction ahead: {say_options(layout.options)}"
    if layout.kind == "bend":
        return f"path turns {layout.options[0]} ahead"
    if layout.kind == "dead_end":
        return "dead end ahead"
    return "path narrows ahead"
