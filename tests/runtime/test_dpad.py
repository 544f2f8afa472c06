"""The D-pad state machine: pause/resume, speed steps within bounds, turn requests, faults."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from milo.runtime.dpad import DpadStateMachine, Mode, SpeedSteps


def test_centre_pauses_and_resumes():
    m = DpadStateMachine(0.9, paused=False)
    assert m.moving
    m.press("center", 1.0)
    assert m.mode == Mode.PAUSED and not m.moving
    m.press("center", 2.0)
    assert m.moving


def test_a_real_robot_starts_paused_until_a_centre_press():
    m = DpadStateMachine(0.9, paused=True)
    assert not m.moving
    m.press("up", 0.5)
    assert not m.moving
    m.press("center", 1.0)
    assert m.moving


def test_speed_steps_stop_at_the_bounds():
    m = DpadStateMachine(1.4, paused=False)
    m.press("up", 0.0)
    assert m.speed_mps == 1.5
    out = m.press("up", 0.1)
    assert m.speed_mps == 1.5 and out[0].kind == "ignored"
    for k in range(20):
        m.press("down", 0.2 + k)
    assert m.speed_mps == 0.5


def test_turn_requests_pend_until_taken_replaced_or_cancelled():
    m = DpadStateMachine(0.9, paused=False)
    m.press("left", 0.0)
    assert m.command.turn == "left"
    m.press("right", 1.0)
    assert m.command.turn == "right"
    m.press("right", 2.0)
    assert m.command.turn == "none"
    m.press("left", 3.0)
    assert [t.text for t in m.turn_taken(4.0)] == ["turning left"]
    assert m.command.turn == "none"


def test_a_fault_stops_until_healthy_and_a_centre_press():
    m = DpadStateMachine(0.9, paused=False)
    assert m.set_fault("lidar_stale", "old", 1.0)
    assert m.mode == Mode.FAULT
    assert m.set_fault("lidar_stale", "older", 1.1) == []
    m.press("center", 1.2)
    assert m.mode == Mode.FAULT, "a centre press cannot resume while the fault lasts"
    m.set_fault("camera_stale", "old", 1.3)
    m.clear_fault("lidar_stale", 1.4)
    assert m.mode == Mode.FAULT
    m.clear_fault("camera_stale", 1.5)
    assert m.mode == Mode.WAIT_RESUME and not m.moving
    m.press("center", 2.0)
    assert m.moving


def test_unknown_buttons_and_speeds_are_refused_by_name():
    with pytest.raises(ValueError, match="unknown D-pad button 'jump'"):
        DpadStateMachine(0.9, paused=False).press("jump", 0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="walking speed"):
        DpadStateMachine(float("nan"), paused=False)
    with pytest.raises(ValueError, match="SpeedSteps"):
        SpeedSteps(min_mps=1.0, max_mps=0.5)


@given(st.lists(st.sampled_from(["center", "up", "down", "left", "right"]), max_size=400))
def test_a_storm_of_presses_keeps_the_speed_within_bounds(buttons):
    m = DpadStateMachine(0.9, paused=False)
    for k, b in enumerate(buttons):
        m.press(b, k * 0.01)
        assert 0.5 <= m.speed_mps <= 1.5
        assert m.command.turn in ("none", "left", "right")
