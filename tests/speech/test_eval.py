"""``milo.eval.speech``: the truth the messages are scored on (junctions of the world's paths, objects where
the simulator has them), acknowledgement delays and the message rate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from milo.eval.speech import (
    acknowledgements,
    is_press,
    junction_announcements,
    message_rate,
    object_accuracy,
    world_junctions,
)
from milo.runtime.dpad import Transition
from milo.speech.utterance import Priority, Utterance
from milo.world.scenario import load_scenario


@pytest.mark.parametrize(("name", "junctions"), [("tee_pass", [(10.0, 0.0)]), ("tee_end", [(0.0, 0.0)]),
                                                 ("cross_intersection", [(10.0, 0.0)]), ("indoor_turns", []),
                                                 ("corridor_oncoming", [])])
def test_junctions_are_where_three_or_more_ways_meet(name, junctions):
    found = world_junctions(load_scenario(name))
    assert [tuple(np.round(p, 1)) for p, _ in found] == junctions


def _truth(peds=((5.0, -1.0),)):
    """A robot walking +x at 1 m/s for 10 s, pedestrians standing still."""
    return [SimpleNamespace(t_s=t, pose=np.array([t, 0.0, 0.0]), peds=np.array([[*p, 0.25] for p in peds]))
            for t in np.arange(0.0, 10.0, 0.025)]


def _say(t_s, kind, clock=None, distance_m=None, text="x", priority=Priority.SCENE):
    return Utterance(t_s=t_s, text=text, kind=kind, priority=priority, clock=clock, distance_m=distance_m)


def test_object_messages_are_right_within_an_hour_and_half_a_metre():
    world = load_scenario("bin_planter")
    truth = _truth()
    d = float(np.hypot(4.0, 1.0))  # robot at x=1, person at (5, -1): 14 degrees right, 12 o'clock
    said = [_say(1.0, "pedestrian", 12, d), _say(1.0, "pedestrian", 1, d + 0.4), _say(1.0, "pedestrian", 2, d),
            _say(1.0, "pedestrian", 12, d + 0.7), _say(1.0, "turn")]
    score = object_accuracy(said, truth, world)
    assert score["messages"] == 4 and score["right"] == 2
    assert [w["hour_error"] > 1 or abs(w["distance_error_m"]) > 0.5 for w in score["wrong"]] == [True, True]


def test_presses_and_faults_are_acknowledged_by_the_first_message_of_their_kind():
    transitions = [Transition(t_s=1.0, kind="speed", text="speed 1.0 m/s"),
                   Transition(t_s=3.0, kind="mode", text="paused: paused by the handler"),
                   Transition(t_s=5.0, kind="fault", text="lidar_stale: x"),
                   Transition(t_s=5.0, kind="mode", text="fault: stopped (lidar_stale)")]
    said = [_say(1.1, "state"), _say(3.7, "state"), _say(5.0, "fault")]
    acks = acknowledgements(said, transitions, engine_latency_s=0.05)
    assert acks["presses"] == {"count": 2, "within_s": 1, "max_delay_s": pytest.approx(0.75), "missing": 0}
    assert acks["faults"]["within_s"] == 1
    assert is_press("turn", "turn left requested") and not is_press("turn", "turn left cancelled: no turns")


def test_a_junction_counts_when_announced_before_the_robot_reaches_it():
    world = load_scenario("tee_pass")
    truth = _truth(peds=())
    early = junction_announcements([_say(7.0, "junction", text="junction ahead: straight and right")], truth, world)
    assert early["reached"] == 1 and early["announced"] == 1 and early["junctions"][0]["lead_s"] == pytest.approx(2.0)
    late = junction_announcements([_say(9.5, "junction", text="junction ahead: straight and right")], truth, world)
    assert late["announced"] == 0


def test_the_rate_counts_scene_messages_and_their_shortest_gap():
    said = [_say(0.0, "obstacle"), _say(3.0, "pedestrian"), _say(4.0, "fault", priority=Priority.SAFETY),
            _say(7.5, "junction")]
    rate = message_rate(said, 60.0)
    assert rate["scene_per_min"] == 3 and rate["per_min"] == 4 and rate["min_scene_gap_s"] == 3.0
