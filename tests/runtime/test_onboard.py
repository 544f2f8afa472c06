"""The onboard runtime closed on the simulated robot: perception in the loop, D-pad, faults, stops."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from milo.nav.controller import CostmapNav
from milo.robot.base import RealClock
from milo.runtime.dpad import Mode
from milo.runtime.faults import FAULTS, Injection
from milo.runtime.session import SessionConfig, run_session

from .conftest import junction_world, straight_world


def _run(backend, controller, pipeline, **cfg):
    return run_session(backend, controller, pipeline, SessionConfig(**cfg))


def test_the_stack_walks_the_simulated_robot_along_the_path(make_backend, pipeline, policy_controller):
    backend = make_backend()
    result = _run(backend, policy_controller, pipeline, max_duration_s=6.0)
    rt = result.runtime
    assert result.error is None and rt.errors == []
    assert rt.mode == Mode.WALKING
    assert [s.why for s in rt.stops] == ["end of run"]
    start, end = backend.truth[0].pose, backend.truth[-1].pose
    assert end[0] - start[0] > 3.0, "the robot walks about 0.9 m/s along the path"
    assert abs(end[1]) < 0.6
    rates = {name: s["rate_hz"] for name, s in result.stats.items()}
    for name, hz in {"odometry": 18, "lidar": 5, "camera": 4, "policy": 4, "control": 10}.items():
        assert rates[name] == pytest.approx(hz, rel=0.1), name
    sent = np.array(rt.commands)[:, 1:]
    assert np.isfinite(sent).all() and sent[-20:, 0].mean() > 0.5
    assert result.to_json()["lidar_to_command_latency_s"]["p95"] <= 0.35


def test_same_seed_same_run(make_backend, policy_controller):
    from milo.perception.pipeline import PerceptionPipeline

    runs = [_run(make_backend(seed=3), policy_controller, PerceptionPipeline(), max_duration_s=3.0) for _ in range(2)]
    assert runs[0].runtime.commands == runs[1].runtime.commands
    assert len(runs[0].runtime.commands) == 31


@pytest.mark.parametrize("fault", [f for f in FAULTS if f != "obstacle"])
def test_every_injected_fault_stops_the_robot_at_once_and_it_resumes_on_a_centre_press(
        fault, make_backend, pipeline):
    backend = make_backend()
    result = _run(backend, CostmapNav(), pipeline, max_duration_s=5.0, auto_resume_s=0.5,
                  injections=(Injection(fault=fault, t_s=2.0, duration_s=1.0),))
    rt = result.runtime
    (row,) = result.injections
    assert row["applied"], row
    assert row["stop_latency_s"] is not None and 0.0 <= row["stop_latency_s"] <= 0.3, row
    stop = next(s for s in rt.stops if s.why == row["expected"])
    resumed = next(t.t_s for t in rt.transitions if t.text.startswith("walking: resumed"))
    held = [c for c in rt.commands if stop.t_s <= c[0] < resumed]
    assert held and all(c[1:] == (0.0, 0.0, 0.0) for c in held), "stopped until the centre press"
    assert rt.mode == Mode.WALKING, "healthy again and resumed"
    assert rt.commands[-1][1] > 0.0


def test_a_pause_stops_within_one_control_period_and_only_centre_resumes(make_backend, pipeline):
    world = straight_world(dpad=[{"t_s": 2.0, "button": "center"}, {"t_s": 2.5, "button": "up"},
                                 {"t_s": 3.5, "button": "center"}])
    rt = _run(make_backend(world), CostmapNav(), pipeline, max_duration_s=5.0).runtime
    pause = next(s for s in rt.stops if s.why == "paused")
    assert 2.0 - 1e-6 <= pause.t_s <= 2.1
    paused = [c for c in rt.commands if 2.1 <= c[0] < 3.5]
    assert paused and all(c[1:] == (0.0, 0.0, 0.0) for c in paused)
    assert rt.machine.speed_mps == 1.0
    assert rt.commands[-1][1] > 0.5


def test_an_obstacle_inside_the_critical_distance_stops_forward_motion_within_0_2_s(make_backend, pipeline):
    result = _run(make_backend(), CostmapNav(), pipeline, max_duration_s=4.0,
                  injections=(Injection(fault="obstacle", t_s=2.0, duration_s=1.0),))
    (row,) = result.injections
    assert row["stop_latency_s"] is not None and row["stop_latency_s"] <= 0.2, row


def test_the_costmap_takes_the_requested_branch_and_goes_straight_without_one(make_backend, pipeline):
    turned = make_backend(junction_world([{"t_s": 0.5, "button": "left"}]))
    rt = _run(turned, CostmapNav(), pipeline, max_duration_s=14.0).runtime
    assert any(t.text == "turning left" for t in rt.transitions)
    assert turned.truth[-1].pose[1] > 2.5, "it walked up the left branch"
    from milo.perception.pipeline import PerceptionPipeline

    straight = make_backend(junction_world([]))
    _run(straight, CostmapNav(), PerceptionPipeline(), max_duration_s=14.0)
    assert straight.truth[-1].pose[0] > 9.0 and abs(straight.truth[-1].pose[1]) < 0.6


def test_a_controller_without_turns_tells_the_handler_instead_of_pretending(make_backend, pipeline,
                                                                            policy_controller):
    world = straight_world(dpad=[{"t_s": 1.0, "button": "left"}])
    rt = _run(make_backend(world), policy_controller, pipeline, max_duration_s=2.0).runtime
    assert any("cannot take turn requests" in t.text for t in rt.transitions)
    assert rt.machine.turn == "none"


def test_real_time_threads_keep_their_rates(make_backend, pipeline):
    backend = make_backend(clock=RealClock())
    result = _run(backend, CostmapNav(), pipeline, max_duration_s=3.0)
    assert result.error is None and result.runtime.errors == []
    for name, hz in {"odometry": 18, "control": 10, "policy": 4}.items():
        assert result.stats[name]["rate_hz"] == pytest.approx(hz, rel=0.2), name
    assert backend.truth[-1].pose[0] - backend.truth[0].pose[0] > 1.0


def test_ctrl_c_stops_the_robot(make_backend, pipeline):
    backend = make_backend(clock=RealClock())
    timer = threading.Timer(1.5, __import__("_thread").interrupt_main)
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        _run(backend, CostmapNav(), pipeline, max_duration_s=10.0)
    timer.cancel()
    assert backend.clock.now() < 5.0
    assert backend._stopped
