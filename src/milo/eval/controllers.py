"""Controllers the evaluation drives: one small interface, a registry, the policy and the costmap.

A controller maps BEV stacks and ground-truth contexts of a batch of episodes to body twists
(forward m/s, lateral m/s, yaw rad/s) at the handler's walking speed; batching lets the policy
run one network call for all episodes of a scenario. The runner passes every twist through the
safety filter and converts it to the simulator's normalised action, so both controllers are
judged behind the same filter and actuator.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from milo.eval.scene import SceneGeometry
from milo.nav.controller import PolicyNav, TurnRequest
from milo.nav.costmap import CostmapConfig, CostmapPlanner, CostmapTracker
from milo.nav.turns import GuidedView, JunctionGuideConfig
from milo.sim.truth import GroundTruthMap, true_labels
from milo.spec import Label


@dataclass(frozen=True, kw_only=True, eq=False)
class StepContext:
    """Ground truth at one step that a controller may read (the costmap's camera reads the map)."""

    env: int
    """Index of the episode in the batch (per-episode controller state is keyed by it)."""
    pose: np.ndarray
    """(3,) robot x, y, yaw in the world frame."""
    t_s: float
    speed_mps: float
    """Handler's walking speed; the policy's whole command scales with it (as in training)."""
    scene: SceneGeometry
    peds: np.ndarray
    """(P, 3) pedestrians x, y, radius (radius 0 = absent)."""
    turn: TurnRequest = "none"
    """The handler's pending turn (the runtime's D-pad state machine fed the scenario's ``dpad``)."""


class Controller(Protocol):
    """What the evaluation drives. After each ``command``, ``taken`` holds the episodes whose
    controller took the pending turn and ``waiting`` those standing for the handler to choose, with
    why (empty for a controller that cannot take turn requests, ``takes_turn_requests`` False)."""

    name: str
    takes_turn_requests: bool
    taken: set[int]
    waiting: dict[int, str]

    def reset(self, num_envs: int) -> None:
        """Start ``num_envs`` new episodes, forgetting the previous ones."""

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        """(M, 3) body twists for (M, 9, 200, 200) uint8 BEV stacks and their contexts (the M
        episodes still running, a subset of the batch)."""


class ControllerError(ValueError):
    """Unknown controller or a controller that cannot be built (e.g. missing policy file)."""


class PolicyController:
    """A trained TorchScript policy, batched over the episodes: the onboard ``PolicyNav``'s scaling
    and, with ``turn_guide``, its junction guide per episode (``milo.nav.turns``)."""

    name = "policy"

    def __init__(self, path: str | Path, *, turn_guide: bool = False) -> None:
        self.nav = PolicyNav(path, turn_guide=False)
        self.policy = self.nav.policy
        self.source = str(path)
        self._file = Path(path).read_bytes()
        self.takes_turn_requests = turn_guide
        self._guide_config = JunctionGuideConfig(viewport_m=self.policy.metadata.viewport_m)
        self.views: list[GuidedView] = []
        self.taken: set[int] = set()
        self.waiting: dict[int, str] = {}

    def __reduce__(self) -> tuple[Callable[..., PolicyController], tuple[bytes, str, bool]]:
        """Pickled as the policy file's bytes (a TorchScript module does not pickle), so that a Ray
        worker gets the same policy without reading the file from shared storage."""
        return _policy_controller_from_bytes, (self._file, self.source, self.takes_turn_requests)

    def reset(self, num_envs: int) -> None:
        self.nav.reset()
        self.views = [GuidedView(self._guide_config) for _ in range(num_envs)] if self.takes_turn_requests else []
        self.taken, self.waiting = set(), {}

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        self.taken, self.waiting = set(), {}
        if not self.takes_turn_requests:
            return self.nav.twists(obs, np.array([c.speed_mps for c in ctxs]))
        guided = np.empty_like(obs)
        for j, c in enumerate(ctxs):
            guided[j], step = self.views[c.env].step(obs[j], float(c.pose[2]), c.turn)
            if step.turn_taken:
                self.taken.add(c.env)
            if step.waiting:
                self.waiting[c.env] = step.waiting
        twists = self.nav.twists(guided, np.array([c.speed_mps for c in ctxs]))
        for j, c in enumerate(ctxs):
            if c.env in self.waiting:
                twists[j] = 0.0
        return twists


def _policy_controller_from_bytes(data: bytes, source: str, turn_guide: bool) -> PolicyController:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "policy.pt"
        path.write_bytes(data)
        controller = PolicyController(path, turn_guide=turn_guide)
    controller.source = controller.nav.source = controller.policy.source = source
    return controller


class CostmapController:
    """The paper's baseline on the true walkable ground inside its camera view, at the walking speed."""

    name = "costmap"
    takes_turn_requests = True

    def __init__(self, config: CostmapConfig | None = None) -> None:
        self.config = config or CostmapConfig()
        self.trackers: list[CostmapTracker] = []
        self.planner = CostmapPlanner(self.config)
        self.taken: set[int] = set()
        self.waiting: dict[int, str] = {}

    def reset(self, num_envs: int) -> None:
        self.trackers = [CostmapTracker(self.config) for _ in range(num_envs)]
        self.taken = set()

    def walkable_view(self, ctx: StepContext) -> np.ndarray:
        """(H, W) bool BEV of what the camera's segmentation would call walkable (unmasked by the FOV):
        true ground, gaps included; walls, obstacles and pedestrians are not floor."""
        cfg = self.planner.config
        scene = ctx.scene
        truth = GroundTruthMap(grid=scene.grid, origin_xy_m=scene.origin, res_m=scene.res_m, obstacles=scene.obstacles)
        labels = true_labels(truth, ctx.pose, pedestrians=ctx.peds, viewport_m=cfg.viewport_m, size_px=cfg.size_px,
                             draw_agents=False)
        return labels == Label.WALKABLE

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        twists = np.stack([self.trackers[c.env].step(self.walkable_view(c) & self.planner.visible, c.pose,
                                                     c.speed_mps, c.turn) for c in ctxs])
        self.taken = {c.env for c in ctxs if self.trackers[c.env].turn_taken}
        return twists


CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "policy": PolicyController,
    "costmap": CostmapController,
}
"""Controller name -> factory; ``policy`` takes the policy file path."""


def make_controller(name: str, policy_path: str | Path | None = None) -> Controller:
    """Build a controller by name, with a clear error for unknown names or a missing policy file."""
    if name not in CONTROLLERS:
        raise ControllerError(f"unknown controller {name!r}: expected one of {sorted(CONTROLLERS)}")
    if name == "policy":
        if policy_path is None:
            raise ControllerError("controller 'policy' needs a policy file (--policy FILE)")
        return CONTROLLERS[name](policy_path)
    return CONTROLLERS[name]()
