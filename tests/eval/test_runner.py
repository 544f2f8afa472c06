"""Closed-loop evaluation: safety filter in the loop, failed episodes kept apart, every shipped
scenario runs for both controllers, bad input gives clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from milo.eval.controllers import ControllerError, CostmapController, StepContext, make_controller
from milo.eval.runner import EvalConfig, run_eval, twist_to_action
from milo.sim.env import make_vec_env
from milo.world.scenario import ScenarioError, list_scenarios, load_scenario, world_from_dict

SHORT = EvalConfig(episodes=1, max_steps=4, keep_trajectories=False)


class Straight:
    """A real (if simple) controller: always asks for 0.9 m/s straight ahead."""

    name = "straight"

    def reset(self, num_envs: int) -> None:
        pass

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        return np.tile([0.9, 0.0, 0.0], (len(ctxs), 1))


class NanOnSecondEpisode(Straight):
    """Returns NaN for the second episode of the batch from its second step on."""

    name = "nan_once"

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        out = super().command(obs, ctxs)
        out[[c.env == 1 and c.t_s > 0 for c in ctxs], 0] = np.nan
        return out


class RaisesOnThirdEpisode(Straight):
    name = "raises"

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        if any(c.env == 2 for c in ctxs):
            raise RuntimeError("controller crashed")
        return super().command(obs, ctxs)


def facing_wall() -> object:
    """A tee: the robot stands on the cross road facing its wall, 0.15 m from the footprint's front."""
    return world_from_dict({
        "paths": [{"kind": "polyline", "points": [[0, 0], [4, 0]], "width_m": 2.0, "walls": "both"},
                  {"kind": "polyline", "points": [[4.6, -3], [4.6, 3]], "width_m": 1.0, "walls": "right"}],
        "start": [4.6, 0.0, 0.0], "goal": {"center": [0.5, 0.0], "radius_m": 0.5}, "time_limit_s": 5,
    })


def test_a_wall_ahead_stops_the_command() -> None:
    cfg = EvalConfig(episodes=1, max_steps=3, keep_trajectories=True)
    result = run_eval(Straight(), [("wall", facing_wall())], cfg, progress=False)
    e = result["scenarios"]["wall"]["episodes"][0]
    assert e["status"] == "ok", e.get("error")
    assert e["interventions"]["slow_forward"] == 3
    robot = np.array(e["trajectory"]["robot"])
    assert robot[-1, 0] - robot[0, 0] < 0.05  # it stays put instead of walking into the wall
    assert e["collisions"]["robot"]["wall"] == 0


def test_nan_episode_is_recorded_and_the_others_are_kept() -> None:
    world = load_scenario("corridor_oncoming")
    cfg = EvalConfig(episodes=3, max_steps=3, keep_trajectories=False)
    result = run_eval(NanOnSecondEpisode(), [("c", world)], cfg, progress=False)
    eps = result["scenarios"]["c"]["episodes"]
    assert [e["status"] for e in eps] == ["ok", "error", "ok"]
    assert "FloatingPointError" in eps[1]["error"] and "nan" in eps[1]["error"]
    assert eps[0]["steps"] == 3 and eps[2]["steps"] == 3
    summary = result["scenarios"]["c"]["summary"]
    assert summary["errors"] == 1 and summary["episodes"] == 3
    assert result["overall"]["errors"] == 1


def test_an_exception_fails_only_its_episode() -> None:
    cfg = EvalConfig(episodes=3, max_steps=2, keep_trajectories=False)
    eps = run_eval(RaisesOnThirdEpisode(), [("c", load_scenario("s_bridge"))], cfg, progress=False)["scenarios"]["c"]
    assert [e["status"] for e in eps["episodes"]] == ["ok", "ok", "error"]
    assert eps["episodes"][2]["error"] == "RuntimeError: controller crashed"


def test_twist_to_action_inverts_the_env() -> None:
    env = make_vec_env(1, seed=0, scenario="corridor_oncoming", autoreset=False, limits=SHORT.actuator)
    env.reset(seed=0)
    env.set_speed(1.2)
    twist = np.array([0.3, -0.2, 0.1])
    np.testing.assert_allclose(env.action_to_twist(twist_to_action(twist, env)[None])[0], twist, atol=1e-6)
    assert twist_to_action(np.array([0.0, 0.0, 0.0]), env)[0] == pytest.approx(-1.0)  # a stop is reachable


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_every_shipped_scenario_runs_for_costmap_and_policy(path: Path, random_policy: Path) -> None:
    world = load_scenario(path)
    assert world.goal is not None and world.time_limit_s > 0
    for controller in (CostmapController(), make_controller("policy", random_policy)):
        result = run_eval(controller, [(world.name, world)], SHORT, progress=False)
        e = result["scenarios"][world.name]["episodes"][0]
        assert e["status"] == "ok", e.get("error")
        assert e["steps"] == 4


def test_generated_episodes_run() -> None:
    result = run_eval(CostmapController(), [], SHORT, generated=2, progress=False)
    eps = result["scenarios"]["generated"]["episodes"]
    assert [e["status"] for e in eps] == ["ok", "ok"]


def test_unknown_controller_and_missing_policy(tmp_path: Path) -> None:
    with pytest.raises(ControllerError, match="unknown controller 'pid'"):
        make_controller("pid")
    with pytest.raises(ControllerError, match="needs a policy file"):
        make_controller("policy")
    from milo.nav.policy import PolicyFileError

    with pytest.raises(PolicyFileError, match="not found"):
        make_controller("policy", tmp_path / "missing.pt")


@pytest.mark.parametrize(("text", "match"), [
    ("paths: [{kind: polyline, points: [[0, 0], [5, 0]], width_m: 1.0}]\nstart: [2, 3, 0]\n",
     "key 'start'.*off the walkable ground"),
    ("paths:\n  - {kind: polyline, points: [[0, 0], [5, 0]], width_m: 1.0}\n"
     "  - {kind: polyline, points: [[0, 6], [5, 6]], width_m: 1.0}\n"
     "start: [1, 0, 0]\ngoal: {center: [4, 6], radius_m: 0.5}\n", "key 'goal'.*no walkable route"),
    ("paths: [{kind: spline, points: [[0, 0], [5, 0]], width_m: 1.0}]\nstart: [1, 0, 0]\n",
     r"key 'paths\[0\].kind': expected one of"),
    ("paths: [{kind: polyline, points: [[0, 0], [5, 0]], width_m: -1}]\nstart: [1, 0, 0]\n",
     r"key 'paths\[0\].width_m': expected a path width"),
    ("paths: [{kind: polyline, points: [[0, 0], [5, 0]], width_m: 1}]\nstart: [1, 0, 0]\nspeed: 2\n",
     "key 'speed'"),
])
def test_malformed_and_contradictory_scenarios(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_same_seed_same_episode() -> None:
    world = load_scenario("bin_planter")
    cfg = EvalConfig(episodes=1, max_steps=12, keep_trajectories=True)
    a, b = (run_eval(CostmapController(), [("b", world)], cfg, progress=False) for _ in range(2))
    ea, eb = a["scenarios"]["b"]["episodes"][0], b["scenarios"]["b"]["episodes"][0]
    assert ea["trajectory"] == eb["trajectory"]
    other = run_eval(CostmapController(), [("b", world)], EvalConfig(**{**cfg.__dict__, "seed": 7}), progress=False)
    assert other["scenarios"]["b"]["episodes"][0]["trajectory"]["robot"][0] != ea["trajectory"]["robot"][0]


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.stem)
def test_shipped_scenarios_are_plausible(path: Path) -> None:
    """Start on the path and goal reachable (the loader checks), pedestrians walk on the ground."""
    from milo.spec import Label
    from milo.world.raster import rasterize

    world = load_scenario(path)
    raster = rasterize(world)
    for k, track in enumerate(world.pedestrians):
        t = np.arange(track.times_s[0], track.times_s[-1], 0.25)
        on = raster.label_at(np.array([track.position(s) for s in t])) == Label.WALKABLE
        assert on.mean() >= 0.95, f"{world.name}: pedestrian {k} is on the walkable ground {on.mean():.0%} of the time"


def test_final_sample_uses_the_pedestrians_of_the_ending_episode() -> None:
    """The step that ends an episode reports where its pedestrians were, not the next episode's."""
    world = world_from_dict({"paths": [{"kind": "polyline", "points": [[0, 0], [22, 0]], "width_m": 2.4}],
                             "pedestrians": [{"route": [[21.5, 0.55], [0, 0.55]], "speed_mps": 1.1}],
                             "start": [1.0, 0.0, 0.0], "goal": {"center": [20.0, 0.0]}, "time_limit_s": 3})
    ended = make_vec_env(1, seed=0, scenario=world, autoreset=True)
    kept = make_vec_env(1, seed=0, scenario=world, autoreset=False)
    ended.reset(seed=0)
    kept.reset(seed=0)
    for _ in range(12):
        _, _, _, truncated, info = ended.step(np.zeros((1, 3), np.float32))
        kept.step(np.zeros((1, 3), np.float32))
    assert truncated[0] and (kept.peds[0, :, 2] > 0).all()
    np.testing.assert_array_equal(info["pedestrians"][0], kept.peds[0])
    assert not np.array_equal(ended.peds[0], kept.peds[0]), "the autoreset moved them back"


def test_costmap_camera_sees_obstacles_as_not_floor() -> None:
    from milo.eval.scene import SceneGeometry
    from milo.spec import body_to_pixel

    world = load_scenario("bin_planter")
    env = make_vec_env(1, seed=0, scenario=world, autoreset=False)
    env.reset(seed=0)
    scene = SceneGeometry(env.grids[0], env.grid_origins[0], env.cfg.map_res_m, env.obstacles[0, :2])
    controller = CostmapController()
    pose = np.array([6.0, 0.0, np.pi])  # facing the bin at (3.5, 0.6), 2.5 m ahead and 0.6 m to the right
    view = controller.walkable_view(StepContext(env=0, pose=pose, t_s=0.0, speed_mps=0.9, scene=scene,
                                                peds=np.zeros((0, 3))))
    cfg = controller.planner.config
    row, col = (int(v) for v in body_to_pixel(2.5, -0.6, cfg.viewport_m, cfg.size_px))
    assert not view[row, col]  # the bin
    row, col = (int(v) for v in body_to_pixel(1.5, 0.0, cfg.viewport_m, cfg.size_px))
    assert view[row, col]  # open floor on the way
