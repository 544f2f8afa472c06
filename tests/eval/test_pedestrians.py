"""A pedestrian's position is computed once, by the simulator: the evaluation's clearances and the
report's GIFs use the positions it had (with its per-episode timing shift and give-way offsets),
never a recomputation from the scenario's tracks."""

from __future__ import annotations

import numpy as np

from milo.eval.animate import _base, _panel
from milo.eval.controllers import StepContext
from milo.eval.runner import EvalConfig, _make_env, run_batch
from milo.nav.safety import SafetyFilter
from milo.sim.env import make_vec_env
from milo.world.model import PedestrianTrack
from milo.world.scenario import world_from_dict

ONCOMING = {
    "paths": [{"kind": "polyline", "points": [[0, 0], [16, 0]], "width_m": 3.0, "walls": "none"}],
    "pedestrians": [{"route": [[12, 0.0], [0, 0.0]], "speed_mps": 1.2, "start_s": 0.0, "gives_way": True}],
    "start": [1.0, 0.0, 0.0], "goal": {"center": [15.0, 0.0], "radius_m": 0.5}, "time_limit_s": 6,
}


class Straight:
    name = "straight"

    def reset(self, num_envs: int) -> None:
        pass

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        return np.tile([0.9, 0.0, 0.0], (len(ctxs), 1))


def test_track_position_is_the_simulators() -> None:
    world = world_from_dict(ONCOMING)
    env = make_vec_env(1, seed=3, scenario=world, pedestrian_avoidance=None)
    env.reset()
    env.ped_lateral[0, 0] = 0.4
    for _ in range(6):
        env.step(np.zeros((1, 3), np.float32))
        env.ped_lateral[0, 0] = 0.4
        env._update_pedestrians()
        shifted = PedestrianTrack(times_s=env.ped_times[0, 0, :2], xy=env.ped_xy[0, 0, :2])
        assert np.array_equal(shifted.position(float(env.t_s[0]), lateral_m=0.4), env.peds[0, 0, :2])
    assert PedestrianTrack(times_s=np.array([0.0, 1.0]), xy=np.array([[0.0, 0.0], [1.0, 0.0]])).position(2.0) is None


def test_recorded_pedestrians_are_where_the_simulator_had_them_to_the_last_step() -> None:
    world = world_from_dict(ONCOMING)
    cfg = EvalConfig(episodes=2, seed=1)
    env = _make_env(world, 2, cfg)
    seen: list[np.ndarray] = []
    step = env.step

    def step_and_keep(actions: np.ndarray) -> tuple:
        out = step(actions)
        seen.append(out[4]["pedestrians"].copy())
        return out

    env.step = step_and_keep  # type: ignore[method-assign]
    records = run_batch(Straight(), env, cfg, SafetyFilter(cfg.safety))
    lateral_max = 0.0
    for e, record in enumerate(records):
        peds = np.array(record["trajectory"]["pedestrians"])
        steps = len(peds) - 1
        truth = np.array([s[e] for s in seen[:steps]])
        assert np.allclose(peds[1:], truth, atol=1e-3)  # the final sample too, before the autoreset
        # the scenario's own track puts the pedestrian elsewhere: timing shift and the give-way step
        t = np.arange(1, steps + 1) * env.cfg.dt_s
        track = world.pedestrians[0]
        naive = np.array([p if (p := track.position(ti)) is not None else [np.nan, np.nan] for ti in t])
        lateral_max = max(lateral_max, float(np.nanmax(np.abs(naive[:, 1] - truth[:, 0, 1]))))
    assert lateral_max > 0.2


def test_the_gif_draws_the_recorded_pedestrian() -> None:
    world = world_from_dict(ONCOMING)
    base, origin, res = _base(world, 0.04)
    at = (5.0, 1.0)  # off the track (y = 0): only a recorded position puts a person here
    episode = {"trajectory": {"dt_s": 0.25, "robot": [[1.0, 0.0, 0.0]], "handler": [[0.3, -0.6]],
                              "collisions": [], "pedestrians": [[[*at, 0.25]]]}}
    img = _panel(base, origin, res, world, "x", (0, 200, 0), episode, 0)
    col = int(round((at[0] - origin[0]) / res))
    row = img.shape[0] - 1 - int(round((at[1] - origin[1]) / res))
    assert tuple(img[row, col]) == (230, 194, 0)
    track_xy = world.pedestrians[0].position(0.0)
    col = int(round((track_xy[0] - origin[0]) / res))
    row = img.shape[0] - 1 - int(round((track_xy[1] - origin[1]) / res))
    assert tuple(img[row, col]) != (230, 194, 0)
