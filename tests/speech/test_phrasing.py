"""Words: clock hours, distances for speech, faults and acknowledgements, and text any engine can say."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.speech import phrasing
from milo.speech.phrasing import acknowledge, clock_hour, hour_error, say_distance, say_fault, speakable
from milo.speech.utterance import Priority, Utterance


@pytest.mark.parametrize(("bearing_deg", "hour"), [(0, 12), (-30, 1), (-90, 3), (90, 9), (180, 6), (-14, 12),
                                                   (-16, 1), (30, 11), (-179, 6)])
def test_clock_hours_are_relative_to_travel_12_ahead_3_right(bearing_deg, hour):
    assert clock_hour(math.radians(bearing_deg)) == hour
    assert hour_error(hour, math.radians(bearing_deg)) <= 0.5 + 1e-9


def test_hour_error_wraps_around_twelve():
    assert hour_error(12, math.radians(-35)) == pytest.approx(35 / 30)
    assert hour_error(1, math.radians(25)) == pytest.approx(55 / 30)
    assert hour_error(11, math.radians(-30)) == pytest.approx(2.0)


@pytest.mark.parametrize(("d", "said"), [(0.4, "less than a metre"), (0.9, "1 metre"), (1.3, "1.5 metres"),
                                         (2.6, "2.5 metres"), (3.2, "3 metres"), (4.6, "5 metres")])
def test_distances_are_rounded_for_speech(d, said):
    assert say_distance(d) == said


def test_travel_heading_follows_motion_not_the_body():
    t = np.arange(0, 2.01, 0.25)
    poses = np.column_stack([t * 0.9, np.zeros_like(t), np.full_like(t, -0.3)])  # walking +x, body turned right
    assert phrasing.travel_heading(t, poses, 2.0) == pytest.approx(0.0, abs=1e-9)
    standing = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, 0.7)])
    assert phrasing.travel_heading(t, standing, 2.0) == pytest.approx(0.7)


def test_speakable_trims_long_text_and_drops_odd_characters():
    assert speakable("Caf\u00e9 \u2603 at 3 o'clock \x00\x07!") == "Cafe at 3 o'clock !"
    long = speakable("word " * 100, max_chars=40)
    assert long is not None and len(long) <= 40 and not long.endswith(" ")
    assert speakable("\u2603\u2603") is None
    assert speakable("x" * 500, max_chars=10) == "x" * 10


@pytest.mark.parametrize(("kind", "text", "said", "spoken_kind"), [
    ("speed", "speed 1.1 m/s", "speed 1.1", "state"),
    ("ignored", "speed stays 1.5 m/s (limit)", "speed stays 1.5", "state"),
    ("mode", "paused: paused by the handler", "paused", "state"),
    ("mode", "walking: resumed by the handler", "walking", "state"),
    ("turn", "turn left requested", "turn left at the next junction", "turn"),
    ("turn", "turn right requested (replaces left)", "turn right at the next junction", "turn"),
    ("turn", "turn left cancelled", "turn left cancelled", "turn"),
    ("turn", "turn left cancelled: the policy controller cannot take turn requests",
     "turn left cancelled: not available", "turn"),
    ("fault", "lidar_stale: newest lidar message is 0.62 s old (bound 0.50 s)", "stopping: LiDAR lost", "fault"),
    ("fault", "crash:policy: ZeroDivisionError: boom", "stopping: navigation software failed", "fault"),
    ("mode", "wait_resume: healthy again; press centre to walk", "all clear: press centre to walk", "fault"),
])
def test_every_transition_the_handler_should_hear_has_its_words(kind, text, said, spoken_kind):
    m = acknowledge(kind, text)
    assert m is not None and m.text == said and m.kind == spoken_kind
    assert m.priority == (Priority.SAFETY if kind == "fault" else Priority.ACK)


def test_covered_transitions_are_silent_and_cannot_resume_names_the_faults():
    assert acknowledge("mode", "fault: stopped (lidar_stale)") is None
    assert acknowledge("fault_cleared", "lidar_stale cleared") is None
    m = acknowledge("ignored", "cannot resume: newest lidar message is 0.6 s old", faults=["lidar_stale"])
    assert m.text == "cannot walk yet: LiDAR lost"
    assert acknowledge("turn", "turning left", at_junction=True).text == "turning left at the junction"
    assert say_fault("no_such_fault") == "no such fault"


def test_an_utterance_checks_its_kind_and_hour():
    with pytest.raises(ValueError, match="kind"):
        Utterance(t_s=0.0, text="x", kind="gossip", priority=Priority.SCENE)
    with pytest.raises(ValueError, match="clock"):
        Utterance(t_s=0.0, text="x", kind="obstacle", priority=Priority.SCENE, clock=13)
    u = Utterance(t_s=1.23456, text="bin at 1 o'clock, 3 metres", kind="obstacle", priority=Priority.SCENE,
                  clock=1, distance_m=3.14159)
    assert u.to_json() == {"t_s": 1.2346, "text": "bin at 1 o'clock, 3 metres", "kind": "obstacle", "clock": 1,
                           "distance_m": 3.142}
