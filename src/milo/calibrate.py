"""``milo calibrate camera`` and ``milo calibrate handle``: the real robot's two calibrations.

- camera: the Go2 front camera's fisheye intrinsics from checkerboard images (OpenCV's ``cv2.fisheye``), and the
  rectified pinhole view the perception sees, written to a YAML file that the go2 backend reads
  (``load_camera_calibration``). ``--capture N`` takes the images from the robot itself.
- handle: the two encoders' zero offsets and directions, from three poses of the handle (straight back and
  level, swung toward the handler's side, raised), written to the handle device's calibration file.

Exit codes: 0 written, 2 bad input (no board found in enough images, a handle that did not move, a missing
device), 1 anything else.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from milo.perception.calibration import CalibrationError, CameraCalibration
from milo.perception.calibration import load_camera_calibration as load_camera_calibration  # its home; importable here

if TYPE_CHECKING:
    import numpy as np

    from milo.perception.camera import FisheyeModel
    from milo.robot.handle import HandleDeviceCalibration

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
MIN_BOARD_IMAGES = 8
"""Fewer views than this do not constrain a fisheye model."""


# -- the camera fit --------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Checkerboard:
    """The printed board."""

    inner_corners: tuple[int, int] = (9, 6)
    """Inner corners along its width and its height (a board of 10 x 7 squares)."""
    square_m: float = 0.025
    """Side of one square, as printed (measure it)."""


def find_board(image: np.ndarray, board: Checkerboard) -> np.ndarray | None:
    """(K, 2) sub-pixel inner corners of ``board`` in an RGB or grey image, or None when it is not seen whole."""
    import cv2

    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    found, corners = cv2.findChessboardCornersSB(grey, board.inner_corners,
                                                 flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
    return corners.reshape(-1, 2) if found else None


def fit_fisheye(images: Sequence[np.ndarray], board: Checkerboard) -> tuple[FisheyeModel, float, int, float]:
    """(fisheye model, RMS reprojection error in px, views used, share of the image the corners covered)."""
    import cv2
    import numpy as np

    from milo.perception.camera import FisheyeModel

    if not images:
        raise CalibrationError("no images to calibrate from")
    h, w = images[0].shape[:2]
    cols, rows = board.inner_corners
    obj = np.zeros((1, cols * rows, 3), np.float64)
    obj[0, :, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * board.square_m
    found = []
    for k, img in enumerate(images):
        if img.shape[:2] != (h, w):
            raise CalibrationError(f"image {k} is {img.shape[1]} x {img.shape[0]}, the first is {w} x {h}: use frames "
                                   "of one camera at one size")
        corners = find_board(img, board)
        if corners is not None:
            found.append(corners)
    if len(found) < MIN_BOARD_IMAGES:
        raise CalibrationError(f"the {cols} x {rows} inner-corner board was found in {len(found)} of {len(images)} "
                               f"images, {MIN_BOARD_IMAGES} are needed: check --board (inner corners, not squares), "
                               "keep the whole board in view and sharp, and light it evenly")
    cells = np.zeros((4, 4), bool)
    for c in found:
        cells[np.clip((c[:, 1] * 4 / h).astype(int), 0, 3), np.clip((c[:, 0] * 4 / w).astype(int), 0, 3)] = True
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-7)
    base = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    img_pts = [c.reshape(1, -1, 2).astype(np.float64) for c in found]
    for flags in (base | cv2.fisheye.CALIB_CHECK_COND, base):  # the condition check rejects a near-degenerate view
        try:
            rms, k, d, _, _ = cv2.fisheye.calibrate([obj] * len(found), img_pts, (w, h), np.eye(3), np.zeros((4, 1)),
                                                    flags=flags, criteria=criteria)
            break
        except cv2.error as e:
            error = e
    else:
        raise CalibrationError(f"the fisheye fit failed ({str(error).strip().splitlines()[-1]}): take views with the "
                               "board tilted in different directions and at different distances")
    return (FisheyeModel(matrix=k, distortion=d.reshape(4), raw_size_px=(w, h)), float(rms), len(found),
            float(cells.mean()))


def read_images(paths: Sequence[str]) -> list[np.ndarray]:
    """RGB images from files and folders (every png / jpg / bmp in a folder, sorted)."""
    import cv2

    files: list[Path] = []
    for item in paths:
        p = Path(item).expanduser()
        files += sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES) if p.is_dir() else [p]
    out = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise CalibrationError(f"cannot read the image {f}")
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return out


def capture_frames(backend: Any, count: int, every_s: float, out_dir: Path,
                   say: Callable[[str], None] = print) -> list[np.ndarray]:
    """``count`` raw frames from a started go2 backend (``camera="raw"``), one every ``every_s``, saved as PNG."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    frames: list[np.ndarray] = []
    last = -math.inf
    deadline = time.monotonic() + count * every_s + 10.0
    while len(frames) < count:
        if time.monotonic() > deadline:
            raise CalibrationError(f"only {len(frames)} of {count} camera frames came from the robot: is its video on?")
        raw = backend.raw_frame()
        if raw is None or raw[1] - last < every_s:
            time.sleep(0.02)
            continue
        image, last = raw
        frames.append(image)
        cv2.imwrite(str(out_dir / f"frame_{len(frames):03d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        say(f"frame {len(frames)}/{count}: move the board (tilt it, nearer, farther, into the corners)")
    return frames


def _camera(args: argparse.Namespace) -> int:
    import numpy as np

    from milo.perception.camera import CameraExtrinsics, CameraIntrinsics, PinholeCamera
    from milo.robot.base import BackendError
    from milo.robot.go2 import DEFAULT_CAMERA_CALIBRATION, Go2Backend, Go2Config

    try:
        cols, rows = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        raise CalibrationError(f"--board {args.board!r}: expected inner corners as COLSxROWS, e.g. 9x6") from None
    board = Checkerboard(inner_corners=(cols, rows), square_m=args.square_m)
    if args.capture:
        config = Go2Config(ip=args.go2_ip, serial_number=args.go2_serial, key_file=args.go2_key_file, camera="raw")
        backend = Go2Backend(config)
        try:
            backend.start()
            images = capture_frames(backend, args.capture, args.every_s, Path(args.images[0] if args.images
                                                                              else "out/camera_frames"),
                                    say=lambda s: print(s, file=sys.stderr))
        except BackendError as e:
            raise CalibrationError(str(e)) from None
        finally:
            backend.close()
    elif args.images:
        images = read_images(args.images)
    else:
        raise CalibrationError("give checkerboard images (files or folders), or --capture N to take them from the "
                               "robot")
    fisheye, rms, used, coverage = fit_fisheye(images, board)
    w = args.width_px
    fx = 0.5 * w / math.tan(0.5 * math.radians(args.hfov_deg))
    camera = PinholeCamera(
        intrinsics=CameraIntrinsics(width_px=w, height_px=args.height_px, fx_px=fx, fy_px=fx, cx_px=0.5 * w,
                                    cy_px=0.5 * args.height_px),
        extrinsics=CameraExtrinsics(position_m=tuple(args.camera_position_m),
                                    pitch_down_rad=math.radians(args.pitch_down_deg)))
    out = CameraCalibration(fisheye=fisheye, camera=camera, rms_px=rms, images=used).save(
        args.out or os.environ.get("MILO_CAMERA_CALIBRATION") or DEFAULT_CAMERA_CALIBRATION)
    k = np.asarray(fisheye.matrix)
    print(f"board found in {used} of {len(images)} images, corners over {coverage:.0%} of the view; RMS {rms:.2f} px; "
          f"fx {k[0, 0]:.1f} fy {k[1, 1]:.1f} cx {k[0, 2]:.1f} cy {k[1, 2]:.1f} px -> {out}", file=sys.stderr)
    if rms > 1.0 or coverage < 0.6:
        print("warning: " + ("an RMS above 1 px means blurred or wrongly detected views; " if rms > 1.0 else "")
              + ("the corners covered little of the view: add views with the board near the edges and corners"
                 if coverage < 0.6 else "") + "; take the images again", file=sys.stderr)
    return 0


# -- the handle calibration ------------------------------------------------------------------------


def _mean_counts(device: Any, sample_s: float) -> tuple[float, float]:
    """Circular means of the raw azimuth and elevation counts over ``sample_s`` of frames."""
    from milo.robot.handle import COUNTS_PER_TURN, NO_ENCODER

    seen: dict[int, tuple[int, int]] = {}
    end = time.monotonic() + sample_s
    while time.monotonic() < end:
        f = device.raw()
        if f is not None:
            if NO_ENCODER in (f.azimuth_counts, f.elevation_counts):
                raise CalibrationError("an encoder does not answer or sees no magnet: check its wiring and the "
                                       "magnet's gap before calibrating")
            seen[f.seq] = (f.azimuth_counts, f.elevation_counts)
        time.sleep(0.005)
    if len(seen) < 5:
        raise CalibrationError(f"only {len(seen)} handle frames in {sample_s:.1f} s: is the handle connected?")
    out = []
    for i in (0, 1):
        a = [2 * math.pi * v[i] / COUNTS_PER_TURN for v in seen.values()]
        s, c = sum(map(math.sin, a)) / len(a), sum(map(math.cos, a)) / len(a)
        if math.hypot(s, c) < 0.999:  # a circular spread of ~2.6 degrees
            raise CalibrationError("the handle moved while it was measured: hold it still and try again")
        out.append(math.atan2(s, c) % (2 * math.pi) * COUNTS_PER_TURN / (2 * math.pi))
    return out[0], out[1]


def calibrate_handle(device: Any, ask: Callable[[str], object], *, side: str = "right", length_m: float = 1.0,
                     sample_s: float = 1.0) -> HandleDeviceCalibration:
    """Zero offsets and directions from three poses of the handle, each confirmed through ``ask``."""
    from milo.robot.handle import COUNTS_PER_TURN, HandleDeviceCalibration

    half = COUNTS_PER_TURN / 2

    def delta(a: float, b: float) -> float:
        return (b - a + half) % COUNTS_PER_TURN - half

    ask("1/3: hold the handle straight back from the robot and level (a spirit level on the tube), still; "
        "then press Enter")
    back_az, level_el = _mean_counts(device, sample_s)
    ask(f"2/3: swing it about 45 degrees toward the side you walk on ({side} of the robot), still level; "
        "then press Enter")
    side_az, _ = _mean_counts(device, sample_s)
    ask("3/3: bring it back straight behind and raise it about 30 degrees (tip up); then press Enter")
    _, up_el = _mean_counts(device, sample_s)
    d_az, d_el = delta(back_az, side_az), delta(level_el, up_el)
    deg = 360.0 / COUNTS_PER_TURN
    if abs(d_az) * deg < 15.0:
        raise CalibrationError(f"the azimuth encoder turned only {abs(d_az) * deg:.1f} degrees in step 2: swing the "
                               "handle further, or check that the encoder's magnet turns with the joint")
    if abs(d_el) * deg < 10.0:
        raise CalibrationError(f"the elevation encoder turned only {abs(d_el) * deg:.1f} degrees in step 3: raise the "
                               "handle further, or check that the encoder's magnet turns with the joint")
    # swinging toward the robot's right is counter-clockwise seen from above (azimuth from pi toward -pi)
    az_dir = (1 if d_az > 0 else -1) * (1 if side == "right" else -1)
    el_dir = 1 if d_el > 0 else -1
    return HandleDeviceCalibration(azimuth_zero_counts=round((back_az - az_dir * half) % COUNTS_PER_TURN, 2),
                                   azimuth_direction=az_dir, elevation_zero_counts=round(level_el, 2),
                                   elevation_direction=el_dir, length_m=length_m)


def _handle(args: argparse.Namespace) -> int:
    from milo.robot.base import RealClock
    from milo.robot.handle import I2CBuses, I2CHandle, SerialHandle, calibration_path

    if not 0.3 <= args.length_m <= 2.0:
        raise CalibrationError(f"--length-m {args.length_m}: the telescopic handle's length in metres (0.8-1.2)")
    if args.handle_i2c:
        try:
            nums = [int(v) for v in args.handle_i2c.split(",")]
            device: Any = I2CHandle(I2CBuses(azimuth_bus=nums[0], elevation_bus=nums[1],
                                             dpad_bus=nums[2] if len(nums) > 2 else -1), clock=RealClock())
        except (ValueError, IndexError):
            raise CalibrationError(f"--handle-i2c {args.handle_i2c!r}: expected AZ,EL[,DPAD] bus numbers") from None
    elif args.handle_port or os.environ.get("MILO_HANDLE_PORT"):
        device = SerialHandle(args.handle_port or os.environ["MILO_HANDLE_PORT"], clock=RealClock())
    else:
        raise CalibrationError("name the handle device: --handle-port /dev/ttyACM0 or --handle-i2c AZ,EL")
    with device:
        cal = calibrate_handle(device, lambda text: input(text + " "), side=args.side, length_m=args.length_m)
        out = cal.save(calibration_path(args.out), note=f"{args.side} side, written {time.strftime('%Y-%m-%d %H:%M')}")
        f = device.raw()
        az, el = cal.angles_rad(f.azimuth_counts, f.elevation_counts)
    print(f"azimuth direction {cal.azimuth_direction:+d}, elevation direction {cal.elevation_direction:+d}; the "
          f"handle reads azimuth {math.degrees(az):.0f} deg, elevation {math.degrees(el):.0f} deg now -> {out}",
          file=sys.stderr)
    return 0


# -- command line ---------------------------------------------------------------------------------


def _run(func: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    from milo.robot.base import BackendError

    try:
        return func(args)
    except (CalibrationError, BackendError) as e:
        print(f"milo calibrate {args.what}: {e}", file=sys.stderr)
        return 2


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the real robot's front camera or the handle's encoders")
    what = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    c = what.add_parser("camera", help="fisheye intrinsics from checkerboard images (OpenCV) -> the go2 backend's file")
    c.add_argument("images", nargs="*", help="image files or folders of them (with --capture: the folder to save to)")
    c.add_argument("--board", default="9x6", help="inner corners of the checkerboard, COLSxROWS (default 9x6)")
    c.add_argument("--square-m", type=float, default=0.025, help="side of one printed square in metres")
    c.add_argument("--capture", type=int, default=0, metavar="N", help="take N frames from the robot instead")
    c.add_argument("--every-s", type=float, default=1.5, help="with --capture: seconds between frames")
    c.add_argument("--go2-ip", default=None, help="with --capture: the robot's IP (default: its own Wi-Fi)")
    c.add_argument("--go2-serial", default=None, help="with --capture: its serial number instead")
    c.add_argument("--go2-key-file", default="~/.config/milo/go2_aes_key", help="with --capture: the AES key file")
    c.add_argument("--width-px", type=int, default=900, help="rectified image width (the perception's 900)")
    c.add_argument("--height-px", type=int, default=400, help="rectified image height (the perception's 400)")
    c.add_argument("--hfov-deg", type=float, default=90.0, help="rectified horizontal field of view")
    c.add_argument("--camera-position-m", type=float, nargs=3, default=[0.30, 0.0, 0.36], metavar=("X", "Y", "Z"),
                   help="optical centre in the body frame, Z above the ground (measure it)")
    c.add_argument("--pitch-down-deg", type=float, default=15.0, help="downward tilt of the camera (measure it)")
    c.add_argument("--out", default=None, help="calibration file (default $MILO_CAMERA_CALIBRATION or "
                                               "~/.config/milo/go2_camera.yaml)")
    c.set_defaults(func=lambda a: _run(_camera, a))
    h = what.add_parser("handle", help="the handle encoders' zero offsets and directions (three poses)")
    h.add_argument("--handle-port", default=None, help="the handle's serial device (default $MILO_HANDLE_PORT)")
    h.add_argument("--handle-i2c", default=None, metavar="AZ,EL[,DPAD]", help="instead: the encoders' I2C buses")
    h.add_argument("--side", default="right", choices=["right", "left"], help="the side of the robot you walk on")
    h.add_argument("--length-m", type=float, default=1.0, help="the length set on the telescopic tube")
    h.add_argument("--out", default=None, help="calibration file (default $MILO_HANDLE_CALIBRATION or "
                                               "~/.config/milo/handle.yaml)")
    h.set_defaults(func=lambda a: _run(_handle, a))
