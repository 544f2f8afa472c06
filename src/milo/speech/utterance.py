"""One spoken message and its contract: what ``milo guide --json`` lists per episode under ``speech`` and
the recording's ``/speech`` topic carries."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Literal

Kind = Literal["obstacle", "pedestrian", "junction", "turn", "state", "fault"]
KINDS: tuple[Kind, ...] = ("obstacle", "pedestrian", "junction", "turn", "state", "fault")
"""Every ``Utterance.kind``: objects (obstacle, pedestrian), the walkable layer's shape (junction: junctions,
bends, dead ends, narrowing), the D-pad's acknowledgements (turn; state: pause, resume, speed) and faults."""


class Priority(IntEnum):
    """Who speaks first: a lower value interrupts a higher one that is playing."""

    SAFETY = 0
    """Faults, the safety filter stopping the robot, a person about to walk into the pair."""
    ACK = 1
    """The D-pad's acknowledgements (the handler must hear within 0.5 s that a press was taken)."""
    SCENE = 2
    """What is around: obstacles, pedestrians, junctions (at most one per ``scene_interval_s``)."""


@dataclass(frozen=True, kw_only=True)
class Utterance:
    """A message decided at ``t_s`` on the runtime's clock (when it starts to be spoken)."""

    t_s: float
    text: str
    kind: Kind
    priority: Priority
    clock: int | None = None
    """Clock hour of the object relative to the direction of travel (12 ahead, 3 right); objects only."""
    distance_m: float | None = None
    """Unrounded distance robot centre -> object centre at ``t_s`` (the text rounds it); objects only."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Utterance.kind {self.kind!r}: expected one of {KINDS}")
        if self.clock is not None and not 1 <= self.clock <= 12:
            raise ValueError(f"Utterance.clock {self.clock!r}: expected an hour 1-12")

    @property
    def interrupts(self) -> bool:
        """Whether it cuts a lower-priority message short (a scene message never does)."""
        return self.priority < Priority.SCENE

    def to_json(self) -> dict[str, Any]:
        """The five fields of ``milo guide``'s ``speech`` list."""
        return {"t_s": round(self.t_s, 4), "text": self.text, "kind": self.kind, "clock": self.clock,
                "distance_m": None if self.distance_m is None else round(self.distance_m, 3)}
