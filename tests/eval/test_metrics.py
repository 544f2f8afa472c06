"""Episode metrics on hand-built traces: clearances, comfort-line times, collision events per km."""

from __future__ import annotations

import numpy as np
import pytest

from milo.eval.metrics import EpisodeTrace, collision_events, episode_metrics, summarize
from milo.nav.safety import Intervention
from milo.sim.rewards import COLLISION_TERMS

DT = 0.5


def straight_trace(n_steps: int = 10, speed: float = 1.0) -> EpisodeTrace:
    """Robot walking +x at ``speed``, handler 0.8 m behind-right; clearances 1 m, all on the path."""
    trace = EpisodeTrace(dt_s=DT)
    for i in range(n_steps + 1):
        x = i * DT * speed
        trace.add_sample(np.array([x, 0.0, 0.0]), np.array([x - 0.8, -0.4]), np.full((2, 3), 1.0),
                         np.zeros(8, bool), np.ones(2, bool), False)
        if i:
            trace.command.append(np.array([speed, 0.0, 0.0]))
            trace.interventions.append(frozenset())
    return trace


def test_straight_walk_numbers() -> None:
    m = episode_metrics(straight_trace())
    assert m["steps"] == 10 and m["duration_s"] == pytest.approx(5.0)
    assert m["distance_m"]["robot"] == pytest.approx(5.0)
    assert m["mean_speed_mps"] == pytest.approx(1.0)
    assert m["jerk_rms_mps3"] == pytest.approx(0.0)
    assert m["lateral_near_pedestrian_rms_mps"] is None  # no pedestrian ever near
    assert m["time_under_m_s"] == {"0.25": {"robot": 0.0, "handler": 0.0}, "0.5": {"robot": 0.0, "handler": 0.0}}
    assert not m["goal_reached"] and not m["success"] and m["completion_time_s"] is None


def test_known_clearance_and_time_under_comfort_lines() -> None:
    trace = straight_trace()
    for i in (1, 2, 3, 4):  # four step intervals under 0.25 m to an obstacle
        trace.clearance_m[i][0, 1] = 0.1 + 0.01 * i
    for i in (5, 6):  # two more under 0.5 m to a pedestrian
        trace.clearance_m[i][0, 2] = 0.4
    trace.clearance_m[7][1, 0] = 0.3  # handler near a wall once: not a comfort-line obstacle
    trace.clearance_m[8][1, 1] = 0.45  # handler near an obstacle once
    trace.command[4] = np.array([1.0, 0.3, 0.0])  # a side-step on the way to sample 5, near the pedestrian
    m = episode_metrics(trace)
    assert m["lateral_near_pedestrian_rms_mps"] == pytest.approx(np.sqrt(0.3**2 / 2))
    assert m["min_clearance_m"]["robot"]["obstacle"] == pytest.approx(0.11)
    assert m["min_clearance_m"]["robot"]["pedestrian"] == pytest.approx(0.4)
    assert m["min_clearance_m"]["robot"]["any"] == pytest.approx(0.11)
    assert m["min_clearance_m"]["handler"]["wall"] == pytest.approx(0.3)
    assert m["time_under_m_s"]["0.25"] == {"robot": pytest.approx(4 * DT), "handler": 0.0}
    assert m["time_under_m_s"]["0.5"] == {"robot": pytest.approx(6 * DT), "handler": pytest.approx(DT)}


def test_collision_events_and_per_km() -> None:
    trace = straight_trace()
    wall_robot = COLLISION_TERMS.index("coll_wall_robot")
    ped_handler = COLLISION_TERMS.index("coll_ped_handler")
    for i in (3, 4, 5, 8):  # one scrape of three samples, then a second contact
        trace.collisions[i][wall_robot] = True
    trace.collisions[0][ped_handler] = True  # a contact already at reset counts
    m = episode_metrics(trace)
    assert m["collisions"]["robot"]["wall"] == 2
    assert m["collisions"]["handler"]["ped"] == 1
    assert m["collisions"]["robot"]["obst"] == 0
    assert m["collisions_per_km"]["robot"]["wall"] == pytest.approx(2 / 0.005)
    assert collision_events(np.array(trace.collisions)).sum() == 3


def test_success_needs_goal_and_no_wall_obstacle_pedestrian_contact() -> None:
    trace = straight_trace()
    trace.goal_reached[8] = True
    trace.on_walkable[6][1] = False  # handler off the path for two step intervals: measured, not failed
    trace.on_walkable[7][1] = False
    trace.collisions[6][COLLISION_TERMS.index("coll_off_handler")] = True
    m = episode_metrics(trace)
    assert m["success"] and m["completion_time_s"] == pytest.approx(8 * DT)
    assert m["off_walkable_m"] == {"robot": 0.0, "handler": pytest.approx(2 * DT)}
    trace.collisions[2][COLLISION_TERMS.index("coll_obst_handler")] = True
    assert not episode_metrics(trace)["success"]


def test_interventions_and_jerk() -> None:
    trace = straight_trace()
    trace.interventions[3] = frozenset({Intervention.SLOW_FORWARD, Intervention.BLOCK_YAW})
    trace.interventions[4] = frozenset({Intervention.SLOW_FORWARD})
    trace.command[5] = np.array([0.0, 0.0, 0.0])  # one sudden stop
    m = episode_metrics(trace)
    assert m["interventions"]["steps"] == 2
    assert m["interventions"]["slow_forward"] == 2 and m["interventions"]["block_yaw"] == 1
    assert m["jerk_rms_mps3"] > 0


def test_summary_counts_errors_as_failures() -> None:
    good = {"status": "ok", "episode": 0, **episode_metrics(straight_trace())}
    good["success"] = True
    bad = {"status": "error", "error": "FloatingPointError: nan", "success": False, "goal_reached": False}
    s = summarize([good, bad])
    assert s["episodes"] == 2 and s["errors"] == 1
    assert s["success_rate"] == 0.5
    assert s["distance_km"] == pytest.approx(0.005)
    assert s["min_clearance_m"]["robot"]["any"] == pytest.approx(1.0)
