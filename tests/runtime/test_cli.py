"""``milo guide`` and ``milo replay``: bad input refused in one line with exit 2 before anything moves;
a short run writes the JSON, the recording and the movie; the recording replays."""

from __future__ import annotations

import json

import pytest

from milo.cli import main


def _fails(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err


@pytest.mark.parametrize(("argv", "needles"), [
    (["guide", "--inject", "gremlins@3"], ["unknown fault 'gremlins'", "lidar_stale"]),
    (["guide", "--inject", "lidar_stale"], ["FAULT@T_S"]),
    (["guide", "--inject", "lidar_stale@-1"], [">= 0"]),
    (["guide", "--robot", "hovercraft"], ["unknown robot backend 'hovercraft'", "sim"]),
    (["guide", "--scenario", "no_such_place"], ["no_such_place"]),
    (["guide", "--speed", "-1"], ["--speed"]),
    (["guide", "--speed", "nan"], ["--speed"]),
    (["guide", "--episodes", "0"], ["--episodes"]),
    (["guide", "--controller", "autopilot"], ["unknown controller 'autopilot'"]),
])
def test_bad_guide_input_is_one_line_and_exit_2(capsys, argv, needles, tmp_path):
    _fails(capsys, [*argv, "--out", str(tmp_path)], *needles)
    assert not any(tmp_path.iterdir()), "nothing written"


def test_a_corrupt_or_foreign_policy_is_refused(capsys, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    _fails(capsys, ["guide", "--policy", str(bad), "--out", str(tmp_path / "o")], "bad.pt")

    import torch

    from milo.nav.policy import PolicyMetadata, save_policy

    class Tiny(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x.mean(dim=(2, 3))[:, :3]

    other = save_policy(Tiny(), tmp_path / "other.pt", PolicyMetadata(obs_size_px=100))
    _fails(capsys, ["guide", "--policy", str(other), "--out", str(tmp_path / "o")], "obs_size_px is 100")


def test_replay_refuses_what_is_not_a_recording(capsys, tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 100)
    _fails(capsys, ["replay", str(junk)], "junk.mcap")
    _fails(capsys, ["replay", str(tmp_path / "missing.mcap")], "missing.mcap")


def test_a_short_guide_run_writes_its_record_and_replays(capsys, tmp_path):
    out = tmp_path / "g"
    code = main(["guide", "--scenario", "demo_crossing", "--duration-s", "2", "--out", str(out), "--quiet",
                 "--sensors", "small", "--inject", "camera_stale@0.5+1"])
    assert code == 0
    report = json.loads((out / "guide.json").read_text())
    (ep,) = report["episodes"]
    for key in ("success", "collisions", "min_clearance_m", "duration_s", "commands", "poses", "events", "faults"):
        assert key in ep, key
    assert report["summary"]["success_rate"] == 0.0, "2 s do not reach the goal"
    (fault,) = ep["faults"]
    assert fault["fault"] == "camera_stale" and fault["injected_t_s"] == 0.5
    assert 0 <= fault["stop_latency_s"] <= 0.3
    assert len(ep["commands"]) == 21 and all(len(c) == 4 for c in ep["commands"])
    assert (out / "guide.gif").is_file() and (out / "guide.mcap").stat().st_size > 0

    assert main(["replay", str(out / "guide.mcap"), "--json", str(tmp_path / "r.json"), "--quiet"]) == 0
    replay = json.loads((tmp_path / "r.json").read_text())
    assert replay["compared_with_recorded"]["steps"] >= 15
    assert replay["compared_with_recorded"]["mean_abs_diff"]["forward_mps"] < 0.05


def test_a_run_killed_with_sigkill_leaves_a_recording_that_replays(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from mcap.reader import make_reader

    from milo.runtime.recording import RecordingError, read_recording

    rec = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "milo.cli", "guide", "--realtime", "--sensors", "small",
                             "--controller", "costmap", "--detector", "lidar", "--duration-s", "60", "--no-movie",
                             "--quiet", "--record", str(rec), "--out", str(tmp_path / "o")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen_s, seen_wall, seen_n = 0.0, time.monotonic(), 0
    deadline = time.monotonic() + 120
    try:
        while seen_n < 50 and time.monotonic() < deadline:
            time.sleep(0.5)
            try:
                odo = read_recording(rec).odometry
            except (RecordingError, OSError):
                continue
            if odo:
                seen_s, seen_wall, seen_n = odo[-1].stamp_s, time.monotonic(), len(odo)
        os.kill(proc.pid, signal.SIGKILL)
        killed_wall = time.monotonic()
    finally:
        proc.wait(timeout=10)
    assert seen_n >= 50, "the run recorded as it went"
    recording = read_recording(rec)
    assert recording.truncated and recording.warnings
    lost_s = seen_s + (killed_wall - seen_wall) - recording.odometry[-1].stamp_s
    assert lost_s <= 1.0, f"lost {lost_s:.2f} s"
    assert main(["replay", str(rec), "--controller", "costmap", "--detector", "lidar", "--quiet"]) == 0
    fixed = tmp_path / "fixed.mcap"
    assert main(["replay", str(rec), "--repair", str(fixed)]) == 0
    with open(fixed, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count >= len(recording.odometry) + len(recording.lidar) + len(recording.commands) > 30
