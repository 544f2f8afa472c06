"""Bad sensor messages: each ``validated()`` refuses them with one line naming the message, the field
and what was expected; streams out of order are refused where they are consumed; and a fuzzer:
a validated LiDAR scan holds only usable points, whatever it was given."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from milo.perception.camera import PinholeCamera
from milo.perception.errors import PerceptionInputError, TimestampError
from milo.perception.types import (
    MAX_LIDAR_POINTS,
    MAX_LIDAR_RANGE_M,
    CameraFrame,
    DpadPress,
    HandleReading,
    LidarScan,
    Odometry,
)
from milo.perception.voxel import VoxelMap

CAMERA = PinholeCamera()
N = 50
SCAN = LidarScan(points_odom_m=np.random.default_rng(0).uniform(-5, 5, (N, 3)).astype(np.float32),
                 point_dt_s=np.linspace(-0.2, 0.0, N, dtype=np.float32), stamp_s=1.0, sensor_origin_m=(0.0, 0.0, 0.3))
ODOM = Odometry(pose=(1.0, 2.0, 0.1), twist=(0.9, 0.0, 0.0), stamp_s=1.0)
FRAME = CameraFrame(image=np.zeros((*CAMERA.shape, 3), np.uint8), camera=CAMERA, stamp_s=1.0)
HANDLE = HandleReading(azimuth_rad=-2.4, elevation_rad=0.6, length_m=1.0, stamp_s=1.0)
PRESS = DpadPress(button="center", stamp_s=1.0)

CASES: list[tuple[str, Any, dict[str, Any], str, str]] = [
    # (case, message, fields replaced, field the error names, what it says was expected)
    ("lidar stamp nan", SCAN, {"stamp_s": math.nan}, "stamp_s", "a finite time"),
    ("lidar stamp inf", SCAN, {"stamp_s": math.inf}, "stamp_s", "a finite time"),
    ("lidar stamp text", SCAN, {"stamp_s": "1.0"}, "stamp_s", "a finite time"),
    ("lidar stamp None", SCAN, {"stamp_s": None}, "stamp_s", "a finite time"),
    ("lidar points (N, 2)", SCAN, {"points_odom_m": np.zeros((N, 2), np.float32)}, "lidar scan", "(N, 3) points"),
    ("lidar points flat", SCAN, {"points_odom_m": np.zeros(3 * N, np.float32)}, "lidar scan", "(N, 3) points"),
    ("lidar points 3-D", SCAN, {"points_odom_m": np.zeros((N, 3, 1), np.float32)}, "lidar scan", "(N, 3) points"),
    ("lidar points text", SCAN, {"points_odom_m": np.full((N, 3), "a")}, "points_odom_m", "real numbers"),
    ("lidar points bool", SCAN, {"points_odom_m": np.ones((N, 3), bool)}, "points_odom_m", "real numbers"),
    ("lidar points complex", SCAN, {"points_odom_m": np.ones((N, 3), complex)}, "points_odom_m", "real numbers"),
    ("lidar points None", SCAN, {"points_odom_m": None}, "points_odom_m", "real numbers"),
    ("lidar too many points", SCAN, {"points_odom_m": np.broadcast_to(np.float32(0), (MAX_LIDAR_POINTS + 1, 3)),
                                     "point_dt_s": np.broadcast_to(np.float32(0), (MAX_LIDAR_POINTS + 1,))},
     "points", "at most 2,000,000"),
    ("lidar dt too short", SCAN, {"point_dt_s": np.zeros(N - 1, np.float32)}, "point_dt_s", f"expected ({N},)"),
    ("lidar dt 2-D", SCAN, {"point_dt_s": np.zeros((N, 1), np.float32)}, "point_dt_s", f"expected ({N},)"),
    ("lidar dt text", SCAN, {"point_dt_s": np.full(N, "x")}, "point_dt_s", "real numbers"),
    ("lidar points after the stamp", SCAN, {"point_dt_s": np.linspace(0.0, 0.2, N, dtype=np.float32)}, "point_dt_s",
     "offsets <= 0 (out of order)"),
    ("lidar origin nan", SCAN, {"sensor_origin_m": (0.0, math.nan, 0.3)}, "sensor_origin_m[1]", "3 finite numbers"),
    ("lidar origin 2 values", SCAN, {"sensor_origin_m": (0.0, 0.0)}, "sensor_origin_m", "3 finite numbers"),
    ("lidar origin None", SCAN, {"sensor_origin_m": None}, "sensor_origin_m", "3 finite numbers"),
    ("odometry pose nan", ODOM, {"pose": (math.nan, 2.0, 0.1)}, "pose[0]", "3 finite numbers (x_m, y_m, yaw_rad)"),
    ("odometry pose inf yaw", ODOM, {"pose": (1.0, 2.0, math.inf)}, "pose[2]", "3 finite numbers"),
    ("odometry pose 2 values", ODOM, {"pose": (1.0, 2.0)}, "pose", "3 finite numbers"),
    ("odometry pose text", ODOM, {"pose": "1, 2, 0"}, "pose", "3 finite numbers"),
    ("odometry pose bool", ODOM, {"pose": (True, 2.0, 0.1)}, "pose[0]", "3 finite numbers"),
    ("odometry twist nan", ODOM, {"twist": (0.9, math.nan, 0.0)}, "twist[1]", "forward_mps, lateral_mps, yaw_radps"),
    ("odometry twist huge int", ODOM, {"twist": (10**400, 0.0, 0.0)}, "twist[0]", "3 finite numbers"),
    ("odometry twist 4 values", ODOM, {"twist": (0.9, 0.0, 0.0, 0.0)}, "twist", "3 finite numbers"),
    ("odometry stamp nan", ODOM, {"stamp_s": math.nan}, "stamp_s", "a finite time"),
    ("camera image float", FRAME, {"image": np.zeros((*CAMERA.shape, 3), np.float32)}, "camera frame",
     f"expected ({CAMERA.shape[0]}, {CAMERA.shape[1]}, 3) uint8"),
    ("camera image grey", FRAME, {"image": np.zeros(CAMERA.shape, np.uint8)}, "camera frame", "uint8"),
    ("camera image other size", FRAME, {"image": np.zeros((10, 10, 3), np.uint8)}, "camera frame", "uint8"),
    ("camera image empty", FRAME, {"image": np.zeros((0, 0, 3), np.uint8)}, "camera frame", "uint8"),
    ("camera stamp inf", FRAME, {"stamp_s": math.inf}, "stamp_s", "a finite time"),
    ("camera without a camera", FRAME, {"camera": None}, "camera", "a PinholeCamera"),
    ("handle azimuth nan", HANDLE, {"azimuth_rad": math.nan}, "azimuth_rad", "finite numbers"),
    ("handle elevation inf", HANDLE, {"elevation_rad": -math.inf}, "elevation_rad", "finite numbers"),
    ("handle length text", HANDLE, {"length_m": "1.0"}, "length_m", "finite numbers"),
    ("handle length negative", HANDLE, {"length_m": -1.0}, "length_m", "a positive length"),
    ("handle stamp nan", HANDLE, {"stamp_s": math.nan}, "stamp_s", "a finite time"),
    ("d-pad unknown button", PRESS, {"button": "jump"}, "button", "one of ['center', 'up'"),
    ("d-pad button None", PRESS, {"button": None}, "button", "one of"),
    ("d-pad button number", PRESS, {"button": 3}, "button", "one of"),
    ("d-pad stamp nan", PRESS, {"stamp_s": math.nan}, "stamp_s", "a finite time"),
]


@pytest.mark.parametrize(("case", "message", "fields", "field", "expected"), CASES, ids=[c[0] for c in CASES])
def test_a_bad_message_is_refused_in_one_line(case: str, message: Any, fields: dict[str, Any], field: str,
                                             expected: str) -> None:
    bad = replace(message, **fields)
    with pytest.raises(PerceptionInputError) as err:
        bad.validated()
    msg = str(err.value)
    kind = case.split()[0].replace("lidar", "lidar scan").replace("handle", "handle reading")
    assert msg.startswith(kind) and field in msg and expected in msg, msg
    assert "\n" not in msg and len(msg) < 300


def test_good_messages_pass_unchanged() -> None:
    for message in (SCAN, ODOM, FRAME, HANDLE, PRESS):
        assert message.validated() is message


def test_unusable_points_are_dropped_not_used() -> None:
    pts = SCAN.points_odom_m.copy()
    pts[3] = np.nan
    pts[4] = 1e30
    pts[5, 2] = MAX_LIDAR_RANGE_M + 1.0
    got = replace(SCAN, points_odom_m=pts).validated()
    assert len(got.points_odom_m) == N - 3 and len(got.point_dt_s) == N - 3
    empty = replace(SCAN, points_odom_m=np.zeros((0, 3), np.float32), point_dt_s=np.zeros(0, np.float32))
    assert len(empty.validated().points_odom_m) == 0  # an empty sweep is a message; the map reports it


@pytest.mark.parametrize("back_s", [0.5, 1e-3])
def test_a_sweep_older_than_the_map_is_refused(back_s: float) -> None:
    vm = VoxelMap()
    vm.update(SCAN, np.zeros(3))
    with pytest.raises(TimestampError, match=r"lidar scan at t=.* is older than the map"):
        vm.update(replace(SCAN, stamp_s=SCAN.stamp_s - back_s), np.zeros(3))


# -- fuzzing -------------------------------------------------------------------------------------

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(points=hnp.arrays(np.float32, st.tuples(st.integers(0, 40), st.sampled_from([3, 3, 3, 2])), elements=FLOATS),
       dt=hnp.arrays(np.float32, st.integers(0, 40), elements=FLOATS),
       stamp=st.one_of(st.floats(), st.integers(), st.none(), st.text(max_size=3)),
       origin=st.lists(st.one_of(st.floats(), st.integers(-10, 10)), min_size=2, max_size=4))
def test_fuzz_a_validated_scan_holds_only_usable_points(points: np.ndarray, dt: np.ndarray, stamp: Any,
                                                        origin: list) -> None:
    scan = LidarScan(points_odom_m=points, point_dt_s=dt, stamp_s=stamp, sensor_origin_m=tuple(origin))
    try:
        got = scan.validated()
    except PerceptionInputError as e:
        assert "\n" not in str(e) and str(e).startswith("lidar scan")
        return
    p, d = np.asarray(got.points_odom_m), np.asarray(got.point_dt_s)
    assert p.ndim == 2 and p.shape[1] == 3 and d.shape == (len(p),)
    assert np.isfinite(p).all() and np.isfinite(d).all() and (d <= 1e-3).all()
    assert (np.abs(p - np.asarray(got.sensor_origin_m, dtype=np.float64)) <= MAX_LIDAR_RANGE_M).all()
    assert math.isfinite(got.stamp_s)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(pose=st.lists(st.one_of(st.floats(), st.integers(), st.text(max_size=2), st.none()), max_size=4),
       twist=st.lists(st.one_of(st.floats(), st.integers()), max_size=4),
       stamp=st.one_of(st.floats(), st.integers(), st.none()))
def test_fuzz_validated_odometry_is_finite(pose: list, twist: list, stamp: Any) -> None:
    odo = Odometry(pose=tuple(pose), twist=tuple(twist), stamp_s=stamp)
    try:
        got = odo.validated()
    except PerceptionInputError as e:
        assert "\n" not in str(e) and str(e).startswith("odometry")
        return
    values = [*got.pose, *got.twist, got.stamp_s]
    assert len(values) == 7 and all(math.isfinite(float(v)) for v in values)
