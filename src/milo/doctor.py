"""``milo doctor``: one table of what this installation can do and what is missing, each with its fix.

Rows: Python and the core packages, the extras, the robot backends, the shipped policy, model weights, thread
settings, and for the real robot the Go2 reachable, its AES key (never shown), the camera calibration, the
handle's calibration and device. What is *needed* depends on ``--robot``: ``sim`` (the default) needs the core
and the ``[learn]`` extra that runs the policy; ``go2`` also needs the ``[go2]`` extra, the robot answering,
both calibrations and the handle sending frames. Exit 0 when nothing needed is missing, 1 otherwise.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Literal

Status = Literal["ok", "missing", "warning", "skipped"]
SIGNALLING_PORTS = (9991, 8081)
"""The Go2's WebRTC signalling ports (newer firmware, then the legacy one)."""
CORE = {"numpy": "numpy", "numba": "numba", "cv2": "opencv-python-headless", "gymnasium": "gymnasium",
        "yaml": "pyyaml", "mcap": "mcap", "imageio": "imageio", "tqdm": "tqdm"}
"""Import name -> distribution of the core dependencies."""
EXTRAS: dict[str, dict[str, str]] = {
    "learn": {"torch": "the policy and training", "rsl_rl": "training"},
    "view": {"foxglove": "milo guide --view"},
    "perception": {"transformers": "SegFormer and Depth Anything", "ultralytics": "YOLO26n and SAM"},
    "go2": {"unitree_webrtc_connect": "the Go2 over WebRTC", "serial": "the handle on USB serial",
            "smbus2": "the handle on I2C"},
}
"""Extra -> import name -> what it is for."""


@dataclass(frozen=True, kw_only=True)
class Check:
    """One row of the table."""

    area: str
    item: str
    status: Status
    detail: str
    fix: str = ""
    needed: bool = False
    """A missing needed item makes ``milo doctor`` exit 1."""


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def check_packages(robot: str) -> Iterator[Check]:
    """Python, the core dependencies and every extra."""
    ok = sys.version_info >= (3, 11)
    yield Check(area="python", item="python", status="ok" if ok else "missing", needed=True,
                detail=".".join(map(str, sys.version_info[:3])), fix="" if ok else "install Python 3.11 or newer")
    for mod, dist in CORE.items():
        found = importlib.util.find_spec(mod) is not None
        yield Check(area="core", item=dist, status="ok" if found else "missing", needed=True,
                    detail=_version(dist) if found else "not installed", fix="" if found else "pip install -e .")
    for extra, mods in EXTRAS.items():
        needed = extra == "learn" or (extra == "go2" and robot == "go2")
        for mod, use in mods.items():
            if mod == "unitree_webrtc_connect":
                yield _check_robot_library(needed)
                continue
            found = importlib.util.find_spec(mod) is not None
            yield Check(area=f"extra [{extra}]", item=mod, status="ok" if found else "missing" if needed else "skipped",
                        needed=needed and mod != "smbus2", detail=f"for {use}" if found else f"not installed ({use})",
                        fix="" if found else f"pip install -e '.[{extra}]'")


def _check_robot_library(needed: bool) -> Check:
    """Import the Go2 library in a child process (its import needs the PortAudio shared library)."""
    if importlib.util.find_spec("unitree_webrtc_connect") is None:
        return Check(area="extra [go2]", item="unitree_webrtc_connect", status="missing" if needed else "skipped",
                     needed=needed, detail="not installed (the Go2 over WebRTC)", fix="pip install -e '.[go2]'")
    proc = subprocess.run([sys.executable, "-c", "import unitree_webrtc_connect"], capture_output=True, text=True,
                          timeout=60)
    if proc.returncode == 0:
        return Check(area="extra [go2]", item="unitree_webrtc_connect", status="ok", needed=needed,
                     detail=f"{_version('unitree_webrtc_connect')}, imports")
    last = (proc.stderr.strip().splitlines() or ["?"])[-1]
    fix = "sudo apt-get install libportaudio2" if "PortAudio" in last else "pip install -e '.[go2]'"
    return Check(area="extra [go2]", item="unitree_webrtc_connect", status="missing", needed=needed,
                 detail=f"does not import: {last[:100]}", fix=fix)


def check_backends() -> Iterator[Check]:
    """Every registered backend's class loads (the robot's library is imported only when used)."""
    from milo.robot.base import BACKENDS, backend_class

    for name in BACKENDS:
        try:
            backend_class(name)
        except Exception as e:  # report any import failure as the row's detail
            yield Check(area="backend", item=name, status="missing", needed=name == "sim",
                        detail=f"{type(e).__name__}: {e}"[:120], fix="pip install -e .")
        else:
            yield Check(area="backend", item=name, status="ok", detail=BACKENDS[name])


def check_policy() -> Iterator[Check]:
    """The default policy file loads (TorchScript, with its metadata)."""
    from milo.nav.policy import PolicyFileError, find_default_policy, load_policy

    path = find_default_policy()
    if path is None:
        yield Check(area="policy", item="default policy", status="missing", needed=True, detail="none found",
                    fix="set MILO_POLICY=FILE or put a policy in policies/")
        return
    if importlib.util.find_spec("torch") is None:
        yield Check(area="policy", item=path.name, status="missing", needed=True, detail="torch is not installed",
                    fix="pip install -e '.[learn]'")
        return
    try:
        policy = load_policy(path)
    except PolicyFileError as e:
        yield Check(area="policy", item=path.name, status="missing", needed=True, detail=str(e)[:120],
                    fix="set MILO_POLICY to a policy file exported by milo train")
        return
    m = policy.metadata
    yield Check(area="policy", item=path.name, status="ok", needed=True,
                detail=f"{m.obs_channels} x {m.obs_size_px} px BEV stack")


def check_weights() -> Iterator[Check]:
    """Model weights found locally (all optional: the weight-free perception runs without them)."""
    from milo.perception.errors import MissingWeightsError
    from milo.perception.weights import DEPTH_ANYTHING, MOBILE_SAM, SEGFORMER, YOLO26N, resolve_weights

    for spec in (SEGFORMER, DEPTH_ANYTHING, YOLO26N, MOBILE_SAM):
        try:
            where = resolve_weights(spec)
        except MissingWeightsError:
            yield Check(area="weights", item=spec.name, status="skipped", detail="not found (optional)",
                        fix=f"set {spec.env_var} or put {spec.local_name} in $MILO_MODEL_DIR or ~/.cache/milo/models")
        else:
            yield Check(area="weights", item=spec.name, status="ok", detail=where)


def check_threads() -> Iterator[Check]:
    """Cores and thread pools (the runtime sets its own pools: one thread per loop)."""
    cores = os.cpu_count() or 1
    yield Check(area="threads", item="cores", status="ok" if cores >= 4 else "warning", detail=str(cores),
                fix="" if cores >= 4 else "the five loops share these cores: close other programs while guiding")
    env = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS") if k in os.environ}
    yield Check(area="threads", item="pools", status="ok",
                detail="the runtime uses 1 torch, 1 numba, 1 OpenCV thread per loop"
                       + (f"; set: {', '.join(f'{k}={v}' for k, v in env.items())}" if env else ""))


def check_robot(args: argparse.Namespace) -> Iterator[Check]:
    """The Go2 answering, its AES key, the camera calibration."""
    from milo.calibrate import CalibrationError, load_camera_calibration
    from milo.robot.base import BackendError
    from milo.robot.go2 import AP_MODE_IP, CAMERA_CALIBRATION_ENV, DEFAULT_CAMERA_CALIBRATION, Go2Config, read_key

    needed = args.robot == "go2"
    ip = args.go2_ip or (AP_MODE_IP if args.go2_ap else None)
    if ip is None:
        yield Check(area="robot", item="Go2 reachable", status="missing" if needed else "skipped", needed=needed,
                    detail="no address given", fix="milo doctor --go2-ip IP (or --go2-ap on the robot's own Wi-Fi)")
    else:
        open_port = next((p for p in SIGNALLING_PORTS if _port_open(ip, p, args.timeout_s)), None)
        yield Check(area="robot", item="Go2 reachable", status="ok" if open_port else "missing", needed=needed,
                    detail=f"{ip}: signalling port {open_port} open" if open_port else
                    f"{ip}: ports {', '.join(map(str, SIGNALLING_PORTS))} closed",
                    fix="" if open_port else "check the address, that the robot is on and that this computer is "
                                             "on its network")
    try:
        key, source = read_key(Go2Config(key_file=args.go2_key_file))
    except BackendError as e:
        yield Check(area="robot", item="AES key", status="missing", needed=needed, detail=str(e).removeprefix("go2: "),
                    fix="docs/robot.md, 'The AES key'")
    else:
        yield Check(area="robot", item="AES key", status="ok" if key else "warning" if needed else "skipped",
                    detail=source, fix="" if key else "firmware 1.1.15 and later need one: docs/robot.md, "
                                                      "'The AES key'")
    path = args.camera_calibration or os.environ.get(CAMERA_CALIBRATION_ENV) or DEFAULT_CAMERA_CALIBRATION
    try:
        cal = load_camera_calibration(path)
    except CalibrationError as e:
        yield Check(area="robot", item="camera calibration", status="missing", needed=needed, detail=str(e),
                    fix="milo calibrate camera (docs/robot.md)")
    else:
        k = cal.camera.intrinsics
        rms = f"RMS {cal.rms_px:.2f} px over {cal.images} views" if cal.rms_px is not None else "typed in"
        good = cal.rms_px is None or cal.rms_px <= 1.0
        yield Check(area="robot", item="camera calibration", status="ok" if good else "warning", needed=needed,
                    detail=f"{cal.path}: {rms}, rectified {k.width_px} x {k.height_px}",
                    fix="" if good else "calibrate again with sharper, better spread views")


def _port_open(host: str, port: int, timeout_s: float) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def check_handle(args: argparse.Namespace) -> Iterator[Check]:
    """The handle's calibration file and its device sending frames."""
    from milo.robot.handle import HandleDeviceCalibration, HandleError, SerialHandle, calibration_path

    needed = args.robot == "go2"
    try:
        cal = HandleDeviceCalibration.load(calibration_path(args.handle_calibration))
    except HandleError as e:
        yield Check(area="handle", item="calibration", status="missing", needed=needed, detail=str(e),
                    fix="milo calibrate handle --handle-port PORT")
    else:
        yield Check(area="handle", item="calibration", status="ok", needed=needed,
                    detail=f"directions {cal.azimuth_direction:+d}/{cal.elevation_direction:+d}, "
                           f"length {cal.length_m:.2f} m")
    port = args.handle_port or os.environ.get("MILO_HANDLE_PORT")
    if port is None:
        yield Check(area="handle", item="device", status="missing" if needed else "skipped", needed=needed,
                    detail="no port given; serial ports here: " + (", ".join(_serial_ports()) or "none"),
                    fix="milo doctor --handle-port /dev/ttyACM0 (the board's port)")
        return
    device = SerialHandle(port)
    try:
        device.open()
        n0, t0 = device.status().frames, time.monotonic()
        time.sleep(0.5)
        device.raw()
        rate = (device.status().frames - n0) / (time.monotonic() - t0)
        error = device.status().error
    except HandleError as e:
        yield Check(area="handle", item="device", status="missing", needed=needed, detail=str(e),
                    fix="check the port and that firmware/ is on the board (docs/robot.md, 'The handle')")
        return
    finally:
        device.close()
    yield Check(area="handle", item="device", status="warning" if error else "ok", needed=needed,
                detail=f"{port}: {rate:.0f} frames/s" + (f"; {error}" if error else ""),
                fix="see the detail" if error else "")


def _serial_ports() -> list[str]:
    try:
        from serial.tools import list_ports
    except ModuleNotFoundError:
        return []
    return [f"{p.device} ({p.description})" for p in list_ports.comports()]


CHECKS: tuple[Callable[[argparse.Namespace], Iterator[Check]], ...] = (
    lambda a: check_packages(a.robot), lambda a: check_backends(), lambda a: check_policy(),
    lambda a: check_weights(), lambda a: check_threads(), check_robot, check_handle)
"""Every group of rows, in table order."""


def run_checks(args: argparse.Namespace) -> list[Check]:
    return [c for group in CHECKS for c in group(args)]


def format_table(checks: list[Check]) -> str:
    """The rows as an aligned text table, each fix on the line below its row; a needed missing item is marked !."""
    rows = [("area", "item", "status", "detail")]
    rows += [(c.area, c.item, c.status + ("!" if c.needed and c.status == "missing" else ""), c.detail)
             for c in checks]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = []
    for r, c in zip(rows, [None, *checks], strict=True):
        lines.append("  ".join(v.ljust(w) for v, w in zip(r[:3], widths, strict=True)) + "  " + r[3])
        if c is not None and c.fix and c.status != "ok":
            lines.append(" " * (sum(widths) + 6) + "fix: " + c.fix)
    return "\n".join(lines)


def _doctor(args: argparse.Namespace) -> int:
    checks = run_checks(args)
    blocking = [c for c in checks if c.needed and c.status == "missing"]
    if args.json:
        print(json.dumps({"robot": args.robot, "ok": not blocking, "checks": [asdict(c) for c in checks]}, indent=1))
    else:
        print(format_table(checks))
        print(f"\n{len(blocking)} needed item(s) missing for --robot {args.robot}" if blocking else
              f"\nnothing needed is missing for --robot {args.robot}")
    return 1 if blocking else 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="what this installation can do and what is missing, each with the fix")
    p.add_argument("--robot", default="sim", choices=["sim", "go2"],
                   help="what it must be able to run: sim (default) or go2 (the real robot and handle)")
    p.add_argument("--go2-ip", default=None, help="check that the robot answers at this address")
    p.add_argument("--go2-ap", action="store_true", help="check the robot on its own Wi-Fi (192.168.12.1)")
    p.add_argument("--go2-key-file", default="~/.config/milo/go2_aes_key", help="the AES key file to check")
    p.add_argument("--camera-calibration", default=None, help="the camera calibration file to check")
    p.add_argument("--handle-port", default=None, help="the handle's serial port to read for a moment")
    p.add_argument("--handle-calibration", default=None, help="the handle calibration file to check")
    p.add_argument("--timeout-s", type=float, default=1.0, help="how long to wait for the robot's ports")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(func=_doctor)
