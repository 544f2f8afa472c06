"""Software-in-the-loop scoring: a ``milo guide`` run on the ``sim`` backend, measured on the simulator's
own state with the same metrics ``milo eval`` computes (``milo.eval.metrics``).

Samples are the simulator's physics steps (40 Hz, where ``milo eval`` samples its 4 Hz steps), so a
brief contact between two policy steps is counted here; the executed command is the twist the
simulated body moved with (acceleration-limited), and an intervention counts control steps (10 Hz)
at which the safety filter changed the command.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from milo.eval.metrics import EpisodeTrace, episode_metrics
from milo.eval.scene import SceneGeometry
from milo.nav.safety import Intervention
from milo.robot.sim import SimBackend


def score_sim_run(backend: SimBackend, interventions: list[list[str]] | None = None) -> dict[str, Any]:
    """``episode_metrics`` of the run the backend simulated, plus how it ended."""
    gt = backend.ground_truth_map()
    scene = SceneGeometry(gt.grid, gt.origin_xy_m, gt.res_m, gt.obstacles, backend.env.cfg.geometry)
    trace = EpisodeTrace(dt_s=backend.config.physics_dt_s)
    for s in backend.truth:
        trace.add_sample(s.pose, s.handler_xy, scene.clearances(s.pose, s.handler_xy, s.peds), s.collisions,
                         scene.on_walkable(np.stack([s.pose[:2], s.handler_xy])), s.goal_reached)
    trace.command.extend(s.twist for s in backend.truth[1:])
    trace.interventions.extend(frozenset(Intervention(i) for i in step) for step in (interventions or []))
    return {"end": backend.end or "stopped", **episode_metrics(trace)}


def poses(backend: SimBackend) -> list[list[float]]:
    """[t_s, x, y, yaw] of the robot at every physics step (world frame)."""
    return [[round(s.t_s, 4), *(round(float(v), 4) for v in s.pose)] for s in backend.truth]
