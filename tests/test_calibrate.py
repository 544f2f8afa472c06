"""``milo calibrate``: the fisheye fit on checkerboard views rendered through a known camera, the calibration file,
frames captured from a (fake) robot, and the handle's three-pose calibration on a loopback port."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest
import serial

from milo.calibrate import (
    CalibrationError,
    CameraCalibration,
    Checkerboard,
    calibrate_handle,
    capture_frames,
    fit_fisheye,
    load_camera_calibration,
)
from milo.cli import main
from milo.perception.camera import FisheyeModel, PinholeCamera
from milo.robot.base import RealClock
from milo.robot.go2 import Go2Backend, Go2Config
from milo.robot.handle import HandleDeviceCalibration, SerialHandle

from .robot.test_go2 import FakeGo2
from .robot.test_handle import FakeFirmware, counts_for

TRUE = FisheyeModel(matrix=np.array([[300.0, 0.0, 322.0], [0.0, 302.0, 238.0], [0.0, 0.0, 1.0]]),
                    distortion=np.array([0.06, -0.02, 0.004, 0.0]), raw_size_px=(640, 480))
BOARD = Checkerboard(inner_corners=(9, 6), square_m=0.03)


def render_views(n: int, seed: int = 0) -> list[np.ndarray]:
    """Grey checkerboard images as ``TRUE`` sees the board at ``n`` random poses 0.35-0.55 m away."""
    w, h = TRUE.raw_size_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    und = cv2.fisheye.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), TRUE.matrix,
                                      TRUE.distortion.reshape(4, 1)).reshape(-1, 2)
    rays = np.column_stack([und, np.ones(len(und))])
    rng = np.random.default_rng(seed)
    cols, rows = BOARD.inner_corners
    out = []
    for _ in range(n):
        rot = cv2.Rodrigues(rng.uniform(-0.45, 0.45, 3) * np.array([1.0, 1.0, 0.3]))[0]
        t = np.array([rng.uniform(-0.25, 0.05), rng.uniform(-0.18, 0.02), rng.uniform(0.35, 0.55)])
        s = (rot[:, 2] @ t) / (rays @ rot[:, 2])
        board = (s[:, None] * rays - t) @ rot / BOARD.square_m
        bx, by = board[:, 0], board[:, 1]
        img = np.full(len(s), 90, np.uint8)
        img[(bx > -2) & (bx < cols + 1) & (by > -2) & (by < rows + 1) & (s > 0)] = 235
        squares = (bx > -1) & (bx < cols) & (by > -1) & (by < rows) & (s > 0)
        img[squares & ((np.floor(bx) + np.floor(by)) % 2 == 0)] = 20
        grey = cv2.GaussianBlur(img.reshape(h, w), (0, 0), 0.8)
        out.append(np.repeat(grey[..., None], 3, axis=2))
    return out


def _reprojection_px(a: FisheyeModel, b: FisheyeModel, max_angle_rad: float) -> float:
    """Largest pixel distance between where ``a`` and ``b`` put the same directions within ``max_angle_rad``."""
    th, ph = np.meshgrid(np.linspace(0.0, max_angle_rad, 15), np.linspace(-math.pi, math.pi, 24))
    dirs = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(-1, 1, 3)
    proj = [cv2.fisheye.projectPoints(dirs, np.zeros(3), np.zeros(3), m.matrix, m.distortion.reshape(4, 1))[0]
            for m in (a, b)]
    return float(np.abs(proj[0] - proj[1]).max())


def test_the_fisheye_fit_recovers_the_camera_from_checkerboard_views(tmp_path):
    model, rms, used, coverage = fit_fisheye(render_views(14), BOARD)
    assert used == 14 and rms < 0.5 and coverage > 0.4
    assert np.asarray(model.matrix)[:2, :] == pytest.approx(TRUE.matrix[:2, :], abs=3.0)
    assert _reprojection_px(model, TRUE, math.radians(40)) < 1.5  # the principal point is found ~0.8 px off
    cal = CameraCalibration(fisheye=model, camera=PinholeCamera(), rms_px=rms, images=used)
    back = load_camera_calibration(cal.save(tmp_path / "cam.yaml"))
    assert np.allclose(back.fisheye.matrix, model.matrix) and np.allclose(back.fisheye.distortion, model.distortion)
    assert back.camera == cal.camera and back.rms_px == pytest.approx(rms) and back.path == tmp_path / "cam.yaml"
    assert back.rectifier().rectify(render_views(1)[0]).shape == (400, 900, 3)


def test_too_few_boards_and_broken_files_say_what_to_do(tmp_path):
    blank = [np.full((480, 640, 3), 128, np.uint8)] * 3 + render_views(2)
    with pytest.raises(CalibrationError, match=r"found in 2 of 5 images, 8 are needed: check --board"):
        fit_fisheye(blank, BOARD)
    with pytest.raises(CalibrationError, match="run `milo calibrate camera`"):
        load_camera_calibration(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("raw: {model: fisheye}\n")
    with pytest.raises(CalibrationError, match="missing key 'rectified'"):
        load_camera_calibration(tmp_path / "bad.yaml")


def test_milo_calibrate_camera_writes_the_file_the_go2_backend_reads(tmp_path, capsys):
    for k, img in enumerate(render_views(10, seed=1)):
        cv2.imwrite(str(tmp_path / f"view_{k:02d}.png"), img)
    out = tmp_path / "go2_camera.yaml"
    assert main(["calibrate", "camera", str(tmp_path), "--square-m", "0.03", "--out", str(out)]) == 0
    assert "board found in 10 of 10 images" in capsys.readouterr().err
    assert load_camera_calibration(out).fisheye.raw_size_px == (640, 480)
    assert main(["calibrate", "camera", str(tmp_path), "--board", "9by6"]) == 2
    assert main(["calibrate", "camera"]) == 2
    err = capsys.readouterr().err
    assert "expected inner corners as COLSxROWS" in err and "give checkerboard images" in err


def test_capture_takes_raw_frames_from_the_robot(tmp_path, monkeypatch):
    monkeypatch.delenv("MILO_GO2_AES_KEY", raising=False)
    robot = FakeGo2(RealClock())
    backend = Go2Backend(Go2Config(ip="10.0.0.2", key_file=str(tmp_path / "none"), camera="raw", camera_hz=10.0),
                         connection_factory=robot.connection)
    backend.start()
    try:
        frames = capture_frames(backend, 3, 0.2, tmp_path / "frames", say=lambda s: None)
    finally:
        backend.close()
    assert [f.shape for f in frames] == [(720, 1280, 3)] * 3
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == ["frame_001.png", "frame_002.png",
                                                                       "frame_003.png"]
    assert backend.camera() is None  # raw mode: nothing rectified, no calibration needed


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_handle_calibration_recovers_zero_offsets_and_directions(side):
    hidden = HandleDeviceCalibration(azimuth_zero_counts=3000.0, azimuth_direction=-1, elevation_zero_counts=500.0,
                                     elevation_direction=-1)
    port = serial.serial_for_url("loop://", timeout=0)
    fw = FakeFirmware(port, azimuth_counts=0, elevation_counts=0).start()
    sign = 1 if side == "right" else -1  # swung right from straight back: pi -> -pi + 45 degrees (negative: right)
    poses = iter([(math.pi, 0.0), (math.pi + sign * math.radians(45), 0.0), (math.pi, math.radians(30))])

    def ask(text: str) -> None:
        fw.azimuth_counts, fw.elevation_counts = counts_for(hidden, *next(poses))
        time.sleep(0.05)

    with SerialHandle(port, clock=RealClock()) as device:
        cal = calibrate_handle(device, ask, side=side, length_m=1.1, sample_s=0.2)
    fw.stop()
    assert cal.azimuth_direction == -1 and cal.elevation_direction == -1 and cal.length_m == 1.1
    for az, el in [(-2.5, 0.5), (2.6, 0.2), (3.1, -0.1)]:
        assert cal.angles_rad(*counts_for(hidden, az, el)) == pytest.approx((az, el), abs=3e-3)


def test_a_handle_that_did_not_move_is_refused():
    port = serial.serial_for_url("loop://", timeout=0)
    fw = FakeFirmware(port).start()
    with SerialHandle(port, clock=RealClock()) as device, pytest.raises(CalibrationError, match=r"turned only 0\.0"):
        calibrate_handle(device, lambda text: None, sample_s=0.1)
    fw.stop()
    assert main(["calibrate", "handle"]) == 2
