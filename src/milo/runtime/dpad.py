"""The handler's commands: one state machine for the D-pad, faults and what may move the robot.

The D-pad is the handler's only input (DESIGN.md, "The handler's commands"):
- centre: pause / resume. Paused means zero velocity and a robot stop; only a centre press resumes.
- up / down: walking speed one step faster / slower, within bounds.
- left / right: "turn at the next opportunity", a pending request until the controller takes it,
  another direction replaces it, or the same direction pressed again cancels it.

Faults override everything: while any is active the robot stands (``Mode.FAULT``); once all have
cleared it waits for the handler's centre press (``Mode.WAIT_RESUME``) before it walks again.

The machine is pure (no clock, no I/O): each call returns the ``Transition`` records it caused,
which the runtime logs, records and (later) speaks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

from milo.nav.controller import HandlerCommand, TurnRequest
from milo.world.model import DpadButton


class Mode(StrEnum):
    """What the runtime lets the robot do."""

    WALKING = "walking"
    """Commands from the controller reach the robot (through the safety filter)."""
    PAUSED = "paused"
    """The handler paused: zero velocity, robot stopped, until a centre press."""
    FAULT = "fault"
    """At least one fault is active: zero velocity, robot stopped."""
    WAIT_RESUME = "wait_resume"
    """Every fault has cleared; the robot stays stopped until the handler presses centre."""


@dataclass(frozen=True, kw_only=True)
class SpeedSteps:
    """Walking speeds the D-pad's up / down choose from."""

    min_mps: float = 0.5
    max_mps: float = 1.5
    step_mps: float = 0.1

    def __post_init__(self) -> None:
        if not (0 < self.min_mps <= self.max_mps and self.step_mps > 0 and math.isfinite(self.max_mps)):
            raise ValueError(f"SpeedSteps: need 0 < min_mps <= max_mps and step_mps > 0, got {self}")

    def clamp(self, speed_mps: float) -> float:
        """``speed_mps`` within the bounds, rounded to the centimetre per second (no float drift)."""
        return round(min(max(float(speed_mps), self.min_mps), self.max_mps), 2)


@dataclass(frozen=True, kw_only=True)
class Transition:
    """One change the machine made, for the record and for the handler's feedback."""

    t_s: float
    kind: Literal["press", "mode", "speed", "turn", "fault", "fault_cleared", "ignored"]
    text: str
    """Short human-readable description ("paused", "speed 1.0 m/s", "turn left requested", ...)."""


class DpadStateMachine:
    """D-pad presses and fault reports in, the mode, walking speed and pending turn out."""

    def __init__(self, speed_mps: float, *, paused: bool, steps: SpeedSteps | None = None) -> None:
        self.steps = steps or SpeedSteps()
        if not math.isfinite(speed_mps) or speed_mps <= 0:
            raise ValueError(f"walking speed must be a positive number of m/s, got {speed_mps!r}")
        self.speed_mps = self.steps.clamp(speed_mps)
        self.turn: TurnRequest = "none"
        self.mode = Mode.PAUSED if paused else Mode.WALKING
        self.faults: dict[str, str] = {}
        """Active faults: key -> reason."""

    @property
    def moving(self) -> bool:
        """Whether commands may reach the robot."""
        return self.mode == Mode.WALKING

    @property
    def command(self) -> HandlerCommand:
        return HandlerCommand(speed_mps=self.speed_mps, turn=self.turn)

    def _mode(self, mode: Mode, t_s: float, why: str) -> list[Transition]:
        if mode == self.mode:
            return []
        self.mode = mode
        return [Transition(t_s=t_s, kind="mode", text=f"{mode.value}: {why}")]

    def press(self, button: DpadButton, t_s: float) -> list[Transition]:
        """Apply one D-pad press."""
        if button == "center":
            if self.mode == Mode.WALKING:
                return self._mode(Mode.PAUSED, t_s, "paused by the handler")
            if self.mode in (Mode.PAUSED, Mode.WAIT_RESUME):
                return self._mode(Mode.WALKING, t_s, "resumed by the handler")
            return [Transition(t_s=t_s, kind="ignored",
                               text="cannot resume: " + "; ".join(self.faults.values()))]
        if button in ("up", "down"):
            step = self.steps.step_mps if button == "up" else -self.steps.step_mps
            new = self.steps.clamp(self.speed_mps + step)
            if new == self.speed_mps:
                return [Transition(t_s=t_s, kind="ignored", text=f"speed stays {new:.1f} m/s (limit)")]
            self.speed_mps = new
            return [Transition(t_s=t_s, kind="speed", text=f"speed {new:.1f} m/s")]
        if button in ("left", "right"):
            if self.turn == button:
                self.turn = "none"
                return [Transition(t_s=t_s, kind="turn", text=f"turn {button} cancelled")]
            replaced = self.turn
            self.turn = button
            text = f"turn {button} requested" + (f" (replaces {replaced})" if replaced != "none" else "")
            return [Transition(t_s=t_s, kind="turn", text=text)]
        raise ValueError(f"unknown D-pad button {button!r}: expected center, up, down, left or right")

    def turn_taken(self, t_s: float) -> list[Transition]:
        """The controller has committed to the requested turn."""
        if self.turn == "none":
            return []
        taken, self.turn = self.turn, "none"
        return [Transition(t_s=t_s, kind="turn", text=f"turning {taken}")]

    def cancel_turn(self, t_s: float, why: str) -> list[Transition]:
        """Drop the pending turn (e.g. the controller cannot take turn requests), saying why."""
        if self.turn == "none":
            return []
        dropped, self.turn = self.turn, "none"
        return [Transition(t_s=t_s, kind="turn", text=f"turn {dropped} cancelled: {why}")]

    def set_fault(self, key: str, reason: str, t_s: float) -> list[Transition]:
        """Report an active fault; returns a ``fault`` transition only when ``key`` is new."""
        if key in self.faults:
            self.faults[key] = reason
            return []
        self.faults[key] = reason
        out = [Transition(t_s=t_s, kind="fault", text=f"{key}: {reason}")]
        return out + self._mode(Mode.FAULT, t_s, f"stopped ({key})")

    def clear_fault(self, key: str, t_s: float) -> list[Transition]:
        """A fault's condition has passed; with none left the robot waits for a centre press."""
        if self.faults.pop(key, None) is None:
            return []
        out = [Transition(t_s=t_s, kind="fault_cleared", text=f"{key} cleared")]
        if not self.faults and self.mode == Mode.FAULT:
            out += self._mode(Mode.WAIT_RESUME, t_s, "healthy again; press centre to walk")
        return out
