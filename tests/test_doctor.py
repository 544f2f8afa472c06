"""``milo doctor``: the table, what counts as needed, and a complete robot set-up (a listening signalling port, the
key, both calibrations, a handle sending frames over a socket) reported as such; the key is never shown."""

from __future__ import annotations

import json
import re
import socket
import threading

import numpy as np
import pytest

import milo.doctor as doctor
from milo.calibrate import CameraCalibration
from milo.cli import main
from milo.perception.camera import FisheyeModel, PinholeCamera
from milo.robot.handle import encode_frame

from .robot.test_handle import BACK_RIGHT

KEY = "00112233445566778899aabbccddeeff"


def test_this_installation_can_run_the_simulated_robot(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert "nothing needed is missing for --robot sim" in out
    for row in ("numpy", "policy", "backend", "threads"):
        assert row in out


def test_for_the_real_robot_every_missing_piece_is_listed_with_its_fix(tmp_path, monkeypatch, capsys):
    for var in ("MILO_GO2_AES_KEY", "MILO_HANDLE_PORT", "MILO_CAMERA_CALIBRATION", "MILO_HANDLE_CALIBRATION"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert main(["doctor", "--robot", "go2", "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    rows = {c["item"]: c for c in report["checks"]}
    assert not report["ok"]
    for item, fix in [("Go2 reachable", "--go2-ip"), ("camera calibration", "milo calibrate camera"),
                      ("calibration", "milo calibrate handle"), ("device", "--handle-port")]:
        assert rows[item]["status"] == "missing" and rows[item]["needed"] and fix in rows[item]["fix"], item


class _Handle:
    """A handle board behind a TCP socket (pyserial's socket:// URL), sending frames at 100 Hz."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.server.accept()
        seq = 0
        while not self.stop.wait(0.01):
            seq += 1
            try:
                conn.sendall(encode_frame(seq=seq, azimuth_counts=1000, elevation_counts=300, buttons=0))
            except OSError:
                return


def test_a_complete_robot_set_up_is_reported_ready_and_the_key_is_never_shown(tmp_path, monkeypatch, capsys):
    robot_port = socket.create_server(("127.0.0.1", 0))
    monkeypatch.setattr(doctor, "SIGNALLING_PORTS", (robot_port.getsockname()[1],))
    monkeypatch.setattr(doctor, "_check_robot_library", lambda needed: doctor.Check(
        area="extra [go2]", item="unitree_webrtc_connect", status="ok", needed=needed, detail="imports"))
    monkeypatch.setenv("MILO_GO2_AES_KEY", KEY)
    cam = CameraCalibration(fisheye=FisheyeModel(matrix=np.array([[500.0, 0, 640], [0, 500, 360], [0, 0, 1]]),
                                                 distortion=np.zeros(4)), camera=PinholeCamera(), rms_px=0.4,
                            images=12).save(tmp_path / "cam.yaml")
    handle = _Handle()
    argv = ["doctor", "--robot", "go2", "--go2-ip", "127.0.0.1", "--camera-calibration", str(cam),
            "--handle-calibration", str(BACK_RIGHT.save(tmp_path / "handle.yaml")), "--handle-port", handle.url]
    try:
        code = main(argv)
    finally:
        handle.stop.set()
        robot_port.close()
    out = capsys.readouterr().out
    assert code == 0, out
    assert KEY not in out and KEY[:8] not in out and "$MILO_GO2_AES_KEY" in out
    rows = {tuple(re.split(r"\s{2,}", line)[:3]) for line in out.splitlines() if line.startswith(("robot", "handle"))}
    for area, item in [("robot", "Go2 reachable"), ("robot", "AES key"), ("robot", "camera calibration"),
                       ("handle", "calibration"), ("handle", "device")]:
        assert (area, item, "ok") in rows, (area, item, rows)
    assert "frames/s" in out and "nothing needed is missing for --robot go2" in out


@pytest.mark.parametrize("bad", ["short", "g" * 32])
def test_a_malformed_key_is_reported_without_showing_it(bad, monkeypatch):
    monkeypatch.setenv("MILO_GO2_AES_KEY", bad)
    args = doctor.argparse.Namespace(robot="go2", go2_ip=None, go2_ap=False, go2_key_file="/nonexistent",
                                     camera_calibration=None, timeout_s=0.1)
    row = next(c for c in doctor.check_robot(args) if c.item == "AES key")
    assert row.status == "missing" and "32 hexadecimal digits" in row.detail and bad not in row.detail
