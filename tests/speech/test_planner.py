"""What to say and when, from hand-built inputs: words with clock and distance, priorities, interruptions,
the scene rate limit, no repeats, and the same messages for the same inputs."""

from __future__ import annotations

import numpy as np

from milo.perception.handle import HandlerEstimate
from milo.perception.pipeline import FusedBev
from milo.speech.planner import PlannerConfig, SpeechPlanner
from milo.speech.utterance import Priority

from .conftest import bin_at, corridor, fused, lidar, person, right_branch

STEP_S = 0.25


def walk(planner, steps, *, labels=None, objects=(), people=lambda t: (), start_s=0.0, speed_mps=0.9, extra=None):
    """Feed ``steps`` policy steps of a robot walking +x at ``speed_mps``; returns every utterance."""
    out = []
    for k in range(steps):
        t = start_s + k * STEP_S
        pose = np.array([t * speed_mps, 0.0, 0.0])
        if extra is not None:
            out += extra(planner, t)
        out += planner.on_scene(t, pose, fused(labels if labels is not None else corridor(3.0), people(t)),
                                lidar(objects))
    return out


def test_an_obstacle_is_said_once_with_its_clock_hour_and_distance():
    said = walk(SpeechPlanner(), 40, objects=[bin_at(4.0, -1.5)])
    (u,) = [u for u in said if u.kind == "obstacle"]
    assert u.text.startswith("bin at 1 o'clock, ") and u.clock == 1 and u.priority == Priority.SCENE
    assert u.distance_m == np.hypot(4.0 - u.t_s * 0.9, -1.5)


def test_at_most_one_scene_message_per_interval_nearest_first():
    bins = [bin_at(3.0 + 1.5 * k, (-1) ** k * 0.8) for k in range(10)]
    said = [u for u in walk(SpeechPlanner(), 60, objects=bins) if u.priority == Priority.SCENE]
    assert len(said) >= 3
    assert np.diff([u.t_s for u in said]).min() >= 3.0 - 1e-9
    x = said[0].t_s * 0.9
    assert said[0].distance_m == min(d for b in bins if (d := np.hypot(b.center_xy_m[0] - x, b.center_xy_m[1])) <= 4)


def test_a_fault_interrupts_a_scene_message_and_an_ack_waits_behind_the_fault():
    planner = SpeechPlanner()
    said = walk(planner, 2, objects=[bin_at(3.0, 0.0)])
    assert said and said[0].kind == "obstacle"
    fault = planner.on_transition(0.5, "fault", "lidar_stale: newest lidar message is 0.6 s old")
    assert [u.text for u in fault] == ["stopping: LiDAR lost"] and fault[0].t_s == 0.5 and fault[0].interrupts
    assert planner.on_transition(0.6, "speed", "speed 1.0 m/s") == [], "faults first: the ack waits..."
    assert [u.text for u in planner.on_command(1.0, 0.0, 0.0)] == ["speed 1.0"], "...for half a second"
    assert [u.text for u in planner.on_command(5.0, 0.0, 0.0)] == ["stopping: LiDAR lost"], "then the fault again"


def test_faults_found_together_are_one_message():
    planner = SpeechPlanner()
    planner.on_transition(0.0, "fault", "camera_stale: no camera message")  # says it at once
    planner.on_transition(0.1, "fault", "lidar_stale: x")
    planner.on_transition(0.1, "fault", "disconnected: link down")
    (u,) = planner.on_command(3.0, 0.0, 0.0)
    assert u.text == "stopping: LiDAR lost, robot connection lost" and u.kind == "fault"


def test_every_press_is_acknowledged_at_once_even_while_the_scene_speaks():
    planner = SpeechPlanner()
    walk(planner, 1, objects=[bin_at(3.0, 0.0)])
    times = [0.1, 0.2, 0.3, 0.4]
    acks = [u for t in times for u in planner.on_transition(t, "speed", f"speed {0.9 + t:.1f} m/s")]
    assert [u.t_s for u in acks] == times and all(u.kind == "state" for u in acks)
    (turn,) = planner.on_transition(0.5, "turn", "turn left requested")
    assert turn.kind == "turn" and turn.text == "turn left at the next junction"


def test_a_person_coming_towards_us_is_said_once_then_warned_and_the_handler_never():
    handler = HandlerEstimate(tip_body_m=(-0.6, -0.5, 0.8), xy_body_m=(-0.6, -0.5), radius_m=0.25, stamp_s=0.0)

    def people(t):
        return (person(6.0 - 1.2 * t, 0.3, -1.2, 0.0), person(t * 0.9 - 0.6, -0.5))  # oncoming, and the handler

    planner = SpeechPlanner()
    said = []
    for k in range(12):
        t = k * STEP_S
        frame = FusedBev(labels=corridor(3.0), degraded=(), pedestrians=people(t), handler=handler)
        said += planner.on_scene(t, np.array([0.9 * t, 0.0, 0.0]), frame, lidar())
    (u,) = [u for u in said if u.kind == "pedestrian" and u.priority == Priority.SCENE]
    assert u.text == "person coming towards us, 12 o'clock" and u.clock == 12
    assert 2.5 < u.distance_m < 5.0
    assert all(u.clock == 12 for u in said), "the handler, at 7 o'clock, is never announced"


def test_a_person_about_to_walk_into_the_pair_is_a_safety_warning():
    said = walk(SpeechPlanner(), 6, people=lambda t: (person(0.9 * t + 1.4 - 0.8 * t, 0.1, -0.8, 0.0),))
    warnings = [u for u in said if u.priority == Priority.SAFETY]
    assert warnings and warnings[0].text == "careful: person, 12 o'clock" and warnings[0].distance_m < 1.6


def test_a_junction_is_announced_after_the_pair_has_walked_a_little():
    said = walk(SpeechPlanner(), 12, labels=right_branch(at_m=1.3))
    (u,) = [u for u in said if u.kind == "junction"]
    assert u.text == "junction ahead: straight and right" and u.t_s >= 1.5 / 0.9
    assert u.clock is None and u.distance_m is None


def test_the_filter_holding_the_pair_back_is_said_once():
    planner = SpeechPlanner()
    said = [u for k in range(20) for u in planner.on_command(k * 0.1, 0.8, 0.0)]
    assert [u.text for u in said] == ["stopping: path blocked"]
    planner.on_state(2.0, {"mode": "paused"})
    assert not [u for k in range(20) for u in planner.on_command(2.0 + k * 0.1, 0.8, 0.0)]


def test_same_inputs_same_messages():
    def run():
        planner = SpeechPlanner(PlannerConfig())
        extra = {1.0: ("speed", "speed 1.0 m/s"), 2.5: ("fault", "lidar_stale: x"), 4.0: ("mode", "wait_resume: ok")}

        def events(p, t):
            return p.on_transition(t, *extra[t]) if t in extra else []

        return [u.to_json() for u in walk(planner, 40, labels=right_branch(), objects=[bin_at(5.0, 0.5)],
                                          people=lambda t: (person(8.0 - t, -0.4, -1.0, 0.0),), extra=events)]

    first = run()
    assert first == run() and len(first) >= 4


def test_a_cut_fault_message_is_not_said_again_once_cleared_and_never_holds_back_a_press():
    planner = SpeechPlanner()
    (fault,) = planner.on_transition(4.3, "fault", "lidar_stale: newest lidar message is 0.53 s old")
    assert fault.text == "stopping: LiDAR lost"
    planner.on_transition(5.0, "fault_cleared", "lidar_stale cleared")
    (clear,) = planner.on_transition(5.0, "mode", "wait_resume: healthy again; press centre to walk")
    assert clear.text == "all clear: press centre to walk"
    (walking,) = planner.on_transition(7.0, "mode", "walking: resumed by the handler")
    assert walking.text == "walking" and walking.t_s == 7.0, "the press is answered at once"
    later = [u.text for t in np.arange(7.1, 15.0, 0.1) for u in planner.on_command(float(t), 0.9, 0.9)]
    assert "stopping: LiDAR lost" not in later, "a cleared fault is not announced again"


def test_a_fault_still_there_is_said_again_after_the_press_that_cut_it():
    planner = SpeechPlanner()
    planner.on_transition(1.0, "fault", "lidar_stale: x")
    (ack,) = planner.on_transition(1.6, "ignored", "cannot resume: faults active")
    assert ack.text == "cannot walk yet: LiDAR lost"
    again = [u for t in np.arange(1.7, 8.0, 0.1) for u in planner.on_command(float(t), 0.0, 0.0)]
    assert [u.text for u in again] == ["stopping: LiDAR lost"]
