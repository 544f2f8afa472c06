"""Bad configuration files and configurations: the camera calibration (``milo calibrate camera``'s file,
read by the go2 backend and ``milo doctor``), the handle calibration (``milo calibrate handle``'s file)
and the simulator's configurations, each refused with one line naming the file or field and what was
expected."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from milo.perception.calibration import CalibrationError, CameraCalibration, load_camera_calibration
from milo.perception.camera import FisheyeModel, PinholeCamera
from milo.robot.handle import HandleDeviceCalibration, HandleError
from milo.sim.env import SimConfig
from milo.sim.generate import WorldGenConfig


@pytest.fixture(scope="module")
def camera_file(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A valid camera calibration file's content."""
    fisheye = FisheyeModel(matrix=np.array([[400.0, 0, 640], [0, 400.0, 360], [0, 0, 1]]),
                           distortion=np.array([0.01, -0.002, 0.0, 0.0]), raw_size_px=(1280, 720))
    path = CameraCalibration(fisheye=fisheye, camera=PinholeCamera(), rms_px=0.3, images=12).save(
        tmp_path_factory.mktemp("cal") / "camera.yaml")
    assert load_camera_calibration(path).images == 12
    return yaml.safe_load(path.read_text())


def _set(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    *parents, last = dotted.split(".")
    node = out
    for key in parents:
        node = node[key]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return out


CAMERA_CASES: list[tuple[str, Any, str]] = [
    ("raw.model", "pinhole", "raw.model must be 'fisheye'"),
    ("raw.matrix", [[1, 0], [0, 1]], "raw.matrix must be 3 x 3"),
    ("raw.matrix", [[math.nan, 0, 0], [0, 1, 0], [0, 0, 1]], "raw.matrix must be 3 x 3"),
    ("raw.distortion", [0.1, 0.2], "raw.distortion 4 numbers"),
    ("raw.distortion", "none", "camera calibration"),
    ("raw.size_px", None, "camera calibration"),
    ("raw.matrix", KeyError, "missing key 'matrix'"),
    ("rectified", KeyError, "missing key 'rectified'"),
    ("extrinsics", KeyError, "missing key 'extrinsics'"),
    ("extrinsics.pitch_down_rad", "down", "camera calibration"),
    ("extrinsics.position_m", None, "camera calibration"),
    ("rectified.fx_px", "wide", "rectified.fx_px must be a positive number"),
    ("rectified.fy_px", -400.0, "rectified.fy_px must be a positive number"),
    ("rectified.cx_px", math.inf, "rectified.cx_px must be a positive number"),
    ("rectified.focal_px", 400.0, "camera calibration"),
]


@pytest.mark.parametrize(("key", "value", "needle"), CAMERA_CASES, ids=[f"{k}={v!r}" for k, v, _ in CAMERA_CASES])
def test_a_bad_camera_calibration_is_one_line(key: str, value: Any, needle: str, camera_file: dict[str, Any],
                                              tmp_path: Path) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(yaml.safe_dump(_set(camera_file, key, value)))
    with pytest.raises(CalibrationError) as err:
        load_camera_calibration(path)
    assert needle in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("content", ["", "[1, 2, 3]\n", "raw: {\n", "just text\n", "\x00\x01binary"])
def test_a_camera_calibration_that_is_no_mapping_is_one_line(content: str, tmp_path: Path) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(content)
    with pytest.raises(CalibrationError) as err:
        load_camera_calibration(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_a_missing_camera_calibration_names_the_command_that_writes_it(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="run `milo calibrate camera`"):
        load_camera_calibration(tmp_path / "none.yaml")


HANDLE_CASES: list[tuple[str, str]] = [
    ("azimuth_direction: 2\n", "azimuth_direction must be 1 or -1"),
    ("elevation_direction: 0\n", "elevation_direction must be 1 or -1"),
    ("azimuth_zero_counts: .nan\n", "azimuth_zero_counts must be a finite number"),
    ("elevation_zero_counts: .inf\n", "elevation_zero_counts must be a finite number"),
    ("length_m: -.inf\n", "length_m must be a finite number"),
    ("azimuth_zero: 12\n", "unexpected ['azimuth_zero']"),
    ("- 1\n- 2\n", "unexpected list"),
    ("length_m: [1, 2]\n", "handle calibration"),
    ("length_m: {\n", "not YAML (line 2, column 1"),
]


@pytest.mark.parametrize(("content", "needle"), HANDLE_CASES, ids=[c.strip() for c, _ in HANDLE_CASES])
def test_a_bad_handle_calibration_is_one_line(content: str, needle: str, tmp_path: Path) -> None:
    path = tmp_path / "handle.yaml"
    path.write_text(content)
    with pytest.raises(HandleError) as err:
        HandleDeviceCalibration.load(path)
    assert needle in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


CONFIG_CASES: list[tuple[type, str, Any, str]] = [
    (SimConfig, "dt_s", 0.0, "SimConfig.dt_s"),
    (SimConfig, "dt_s", math.nan, "SimConfig.dt_s"),
    (SimConfig, "episode_steps", 0, "SimConfig.episode_steps"),
    (SimConfig, "episode_steps", 2.5, "SimConfig.episode_steps"),
    (SimConfig, "gap_prob", 1.5, "SimConfig.gap_prob"),
    (SimConfig, "map_res_m", "fine", "SimConfig.map_res_m"),
    (SimConfig, "handler_offset_range_rad", (1.0, 0.2), "SimConfig.handler_offset_range_rad"),
    (SimConfig, "terminate_on", ("coll_lava",), "coll_lava"),
    (WorldGenConfig, "give_way_prob", -0.1, "give_way_prob"),
    (WorldGenConfig, "cylinder_prob", math.inf, "cylinder_prob"),
]


@pytest.mark.parametrize(("cls", "name", "value", "needle"), CONFIG_CASES,
                         ids=[f"{c.__name__}.{n}={v!r}" for c, n, v, _ in CONFIG_CASES])
def test_a_bad_simulator_configuration_names_its_field(cls: type, name: str, value: Any, needle: str) -> None:
    with pytest.raises(ValueError) as err:
        cls(**{name: value})
    assert needle in str(err.value) and "\n" not in str(err.value)
