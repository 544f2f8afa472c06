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
from milo.nav.controller import PolicyNav
from milo.nav.costmap import CostmapConfig, CostmapPlanner, CostmapTracker
from milo.sim import kernels
from milo.spec import Label, metres_per_px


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


class Controller(Protocol):
    """What the evaluation drives."""

    name: str

    def reset(self, num_envs: int) -> None:
        """Start ``num_envs`` new episodes, forgetting the previous ones."""

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        """(M, 3) body twists for (M, 9, 200, 200) uint8 BEV stacks and their contexts (the M
        episodes still running, a subset of the batch)."""


class ControllerError(ValueError):
    """Unknown controller or a controller that cannot be built (e.g. missing policy file)."""


class PolicyController:
    """A trained TorchScript policy, batched over the episodes: the onboard ``PolicyNav``'s scaling."""

    name = "policy"

    def __init__(self, path: str | Path) -> None:
        self.nav = PolicyNav(path)
        self.policy = self.nav.policy
        self.source = str(path)
        self._file = Path(path).read_bytes()

    def __reduce__(self) -> tuple[Callable[..., PolicyController], tuple[bytes, str]]:
        """Pickled as the policy file's bytes (a TorchScript module does not pickle), so that a Ray
        worker gets the same policy without reading the file from shared storage."""
        return _policy_controller_from_bytes, (self._file, self.source)

    def reset(self, num_envs: int) -> None:
        self.nav.reset()

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        return self.nav.twists(obs, np.array([c.speed_mps for c in ctxs]))


def _policy_controller_from_bytes(data: bytes, source: str) -> PolicyController:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "policy.pt"
        path.write_bytes(data)
        controller = PolicyController(path)
    controller.source = controller.nav.source = controller.policy.source = source
    return controller


class CostmapController:
    """The paper's baseline on the true walkable ground inside its camera view, at the walking speed."""

    name = "costmap"

    def __init__(self, config: CostmapConfig | None = None) -> None:
        self.config = config or CostmapConfig()
        self.trackers: list[CostmapTracker] = []
        self.planner = CostmapPlanner(self.config)

    def reset(self, num_envs: int) -> None:
        self.trackers = [CostmapTracker(self.config) for _ in range(num_envs)]

    def walkable_view(self, ctx: StepContext) -> np.ndarray:
        """(H, W) bool BEV of what the camera's segmentation would call walkable (unmasked by the FOV):
        true ground, gaps included; walls, obstacles and pedestrians are not floor."""
        cfg = self.planner.config
        scene = ctx.scene
        labels = np.empty((cfg.size_px, cfg.size_px), dtype=np.uint8)
        obstacles = scene.obstacles if len(scene.obstacles) else np.zeros((1, 6))
        peds = np.asarray(ctx.peds, dtype=np.float64).reshape(-1, 3)
        kernels.render_labels(
            labels, scene.grid, scene.origin[0], scene.origin[1], scene.res_m, kernels.TRUE_GROUND_LUT,
            ctx.pose[0], ctx.pose[1], ctx.pose[2], metres_per_px(cfg.viewport_m, cfg.size_px),
            obstacles, len(scene.obstacles), peds if len(peds) else np.zeros((1, 3)), np.zeros(3), ctx.pose,
            0.0, 0.0, False,
        )
        return labels == Label.WALKABLE

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        return np.stack([self.trackers[c.env].step(self.walkable_view(c) & self.planner.visible, c.pose, c.speed_mps)
                         for c in ctxs])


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
