"""Onboard controllers: the one interface the runtime calls each policy step, and its two controllers.

Every controller gets the fused BEV stack (what the policy was trained on), the robot's odom pose,
the walkable floor (for the costmap baseline's camera view) and the handler's command (walking
speed and pending turn request), and returns a body twist. A controller that cannot take turn
requests says so in ``takes_turn_requests``; the runtime then tells the handler instead of letting
the request hang (DESIGN.md: it never silently drops it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from milo.geometry import VelocityLimits, action_to_twist
from milo.nav.costmap import CostmapConfig, CostmapTracker

TurnRequest = Literal["none", "left", "right"]
"""A pending "turn at the next opportunity" from the D-pad's left / right."""


@dataclass(frozen=True, kw_only=True)
class HandlerCommand:
    """What every controller receives each policy step besides the BEV."""

    speed_mps: float
    """Walking speed the handler chose."""
    turn: TurnRequest = "none"
    """Pending turn request."""


@dataclass(frozen=True, kw_only=True, eq=False)
class NavInput:
    """One policy step's inputs."""

    bev_stack: np.ndarray
    """(9, 200, 200) uint8: the last three fused BEV frames, oldest first (the policy's observation)."""
    pose: np.ndarray
    """(3,) robot x_m, y_m, yaw_rad in odom at ``t_s``."""
    t_s: float
    command: HandlerCommand
    """The handler's walking speed and pending turn."""
    walkable: Callable[[float], np.ndarray] = field(repr=False)
    """``walkable(viewport_m)`` -> (200, 200) bool BEV of the floor segmented as walkable so far."""


@dataclass(frozen=True, kw_only=True, eq=False)
class NavDecision:
    """A controller's answer: the twist, and whether it took the pending turn."""

    twist: np.ndarray
    """(3,) forward_mps, lateral_mps, yaw_radps (body frame), before the safety filter."""
    turn_taken: bool = False
    """The controller committed to the requested turn; the runtime clears the request."""
    waiting: str | None = None
    """Why the controller stands still for the handler to choose (a junction without a way ahead, a
    dead end); the runtime tells the handler. None: walking."""


class NavController(Protocol):
    """What the runtime drives each policy step."""

    name: str
    takes_turn_requests: bool
    """Whether ``decide`` acts on ``command.turn``."""

    def reset(self) -> None:
        """Forget the previous episode."""

    def decide(self, inp: NavInput) -> NavDecision:
        """The command for one step."""

    def describe(self) -> dict[str, Any]:
        """JSON-ready identity for the recording (name, policy file, metadata)."""


class PolicyNav:
    """A trained policy file (TorchScript): the BEV stack -> normalised action -> twist with the
    scaling it was trained with, at the handler's walking speed. The shipped policies do not read
    the turn request: the runtime cancels a pending one and tells the handler. ``turn_guide`` runs a
    ``milo.nav.turns.GuidedView`` in front of the policy (the junction's other ways hidden, a stop
    where the handler must choose); measured not yet good enough to be the default (``docs/turns.md``)."""

    name = "policy"

    def __init__(self, path: str | Path, *, turn_guide: bool = False) -> None:
        from milo.nav.policy import load_policy
        from milo.nav.turns import GuidedView, JunctionGuideConfig

        self.policy = load_policy(path)
        m = self.policy.metadata
        self.takes_turn_requests = turn_guide
        self.view = GuidedView(JunctionGuideConfig(viewport_m=m.viewport_m)) if turn_guide else None
        self.limits = VelocityLimits(target_forward_mps=m.target_forward_mps,
                                     forward_action_scale_mps=m.forward_action_scale_mps,
                                     max_lateral_mps=m.max_lateral_mps, max_yaw_radps=m.max_yaw_radps)
        self.source = str(path)

    def reset(self) -> None:
        self.policy.reset()
        if self.view is not None:
            self.view.reset()

    def twists(self, obs: np.ndarray, speeds_mps: np.ndarray) -> np.ndarray:
        """(N, 3) twists for (N, 9, 200, 200) uint8 stacks at walking speeds (N,)."""
        return action_to_twist(self.policy.act(obs), np.asarray(speeds_mps, dtype=np.float64), self.limits)

    def decide(self, inp: NavInput) -> NavDecision:
        if self.view is None:
            return NavDecision(twist=self.twists(inp.bev_stack[None], np.array([inp.command.speed_mps]))[0])
        stack, step = self.view.step(inp.bev_stack, float(inp.pose[2]), inp.command.turn)
        twist = self.twists(stack[None], np.array([inp.command.speed_mps]))[0]
        return NavDecision(twist=np.zeros(3) if step.waiting else twist, turn_taken=step.turn_taken,
                           waiting=step.waiting)

    def describe(self) -> dict[str, Any]:
        import dataclasses

        return {"controller": self.name, "policy": self.source, "takes_turn_requests": self.takes_turn_requests,
                "metadata": dataclasses.asdict(self.policy.metadata)}


class CostmapNav:
    """The paper's costmap baseline on the onboard floor segmentation inside its camera's view; it
    honours turn requests (``milo.nav.costmap``)."""

    name = "costmap"
    takes_turn_requests = True

    def __init__(self, config: CostmapConfig | None = None) -> None:
        self.tracker = CostmapTracker(config)

    def reset(self) -> None:
        self.tracker.reset()

    def decide(self, inp: NavInput) -> NavDecision:
        planner = self.tracker.planner
        walkable = inp.walkable(planner.config.viewport_m) & planner.visible
        twist = self.tracker.step(walkable, inp.pose, inp.command.speed_mps, inp.command.turn)
        return NavDecision(twist=twist, turn_taken=self.tracker.turn_taken)

    def describe(self) -> dict[str, Any]:
        return {"controller": self.name, "takes_turn_requests": self.takes_turn_requests}


NAV_CONTROLLERS: dict[str, Callable[..., NavController]] = {
    "policy": PolicyNav,
    "costmap": CostmapNav,
}
"""Controller name -> factory; ``policy`` takes the policy file path."""
