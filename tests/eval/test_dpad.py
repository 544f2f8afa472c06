"""``milo eval`` feeds a scenario's D-pad presses through the runtime's state machine."""

from __future__ import annotations

import numpy as np

from milo.eval.controllers import CostmapController, StepContext
from milo.eval.runner import EvalConfig, run_eval
from milo.world.scenario import load_scenario, world_from_dict


class Straight:
    """Asks for 0.9 m/s straight ahead and cannot take turn requests."""

    name = "straight"

    def reset(self, num_envs: int) -> None:
        pass

    def command(self, obs: np.ndarray, ctxs: list[StepContext]) -> np.ndarray:
        return np.tile([0.9, 0.0, 0.0], (len(ctxs), 1))


def _road(dpad: list[dict]) -> object:
    return world_from_dict({"name": "road", "paths": [{"kind": "polyline", "points": [[0, 0], [30, 0]],
                                                       "width_m": 3.0}],
                            "start": [1, 0, 0], "time_limit_s": 8, "dpad": dpad})


def _episode(controller, world, **cfg) -> dict:
    result = run_eval(controller, [("s", world)], EvalConfig(episodes=1, **cfg), progress=False)
    return result["scenarios"]["s"]["episodes"][0]


def test_the_costmap_takes_the_requested_turn_and_the_runtime_clears_it():
    ep = _episode(CostmapController(), load_scenario("tee_end"))
    texts = [t for _, _, t in ep["dpad"]]
    assert texts[0] == "turn right requested" and "turning right" in texts
    assert ep["success"]


def test_a_controller_that_cannot_turn_has_the_request_cancelled_saying_why():
    ep = _episode(Straight(), _road([{"t_s": 1.0, "button": "left"}]))
    assert [t for _, _, t in ep["dpad"]] == ["turn left requested",
                                             "turn left cancelled: the straight controller cannot take turn requests"]


def test_a_centre_press_stands_the_robot_still_until_the_next():
    ep = _episode(Straight(), _road([{"t_s": 2.0, "button": "center"}, {"t_s": 5.0, "button": "center"}]))
    robot = np.array(ep["trajectory"]["robot"])
    dt = ep["trajectory"]["dt_s"]
    paused = robot[int(3.0 / dt): int(5.0 / dt), 0]
    assert np.ptp(paused) < 0.05  # stands still while paused (the actuator decelerates first)
    assert robot[-1, 0] - robot[int(5.0 / dt), 0] > 1.5  # walks again after the second press
    assert [t for _, _, t in ep["dpad"]] == ["paused: paused by the handler", "walking: resumed by the handler"]


def test_up_and_down_change_the_walking_speed():
    ep = _episode(Straight(), _road([{"t_s": 1.0, "button": "down"}, {"t_s": 1.0, "button": "down"}]))
    assert [t for _, _, t in ep["dpad"]] == ["speed 0.8 m/s", "speed 0.7 m/s"]
