"""Bad scenario files: each refused with one line naming the file, the key and what was expected;
and a fuzzer: any YAML mapping loads into a world the simulator runs, or raises ``ScenarioError``."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from milo.world.scenario import LIMITS, ScenarioError, load_scenario, world_from_dict

BASE: dict[str, Any] = {
    "name": "t",
    "paths": [{"kind": "polyline", "points": [[0, 0], [10, 0]], "width_m": 2.0, "walls": "both"},
              {"kind": "bezier", "points": [[5, 0], [5, 4], [8, 6]], "width_m": 1.5}],
    "obstacles": [{"shape": "box", "center": [6.0, 0.5], "size_m": [0.5, 0.5], "yaw_rad": 0.3},
                  {"shape": "cylinder", "center": [8.0, -0.5], "radius_m": 0.3, "height_m": 1.0}],
    "pedestrians": [{"route": [[10, 0.3], [0, 0.3]], "speed_mps": 1.2, "start_s": 2.0, "gives_way": True},
                    {"trajectory": "pedestrians/biwi_eth.txt", "id": 4, "offset": [2.0, -1.0], "rotate_rad": 0.5}],
    "start": [1.0, 0.0, 0.0],
    "goal": {"center": [9.0, 0.0], "radius_m": 1.0},
    "handler": {"side": "left", "handle_length_m": 1.1},
    "speed_mps": 1.2,
    "time_limit_s": 25,
    "dpad": [{"t_s": 4.0, "button": "right"}],
}
"""A valid scenario with every kind of entry; each case below breaks one thing in it."""

DELETE = object()

BEZIER_13 = [[float(i), float(i % 2)] for i in range(13)]

EDITS: list[tuple[str, Any, str, str]] = [
    # (dotted key to set, value, key the error names, what it says was expected)
    ("speed_mps", 100, "speed_mps", "walking speed in [0.5, 1.5] m/s"),
    ("speed_mps", 0, "speed_mps", "walking speed in [0.5, 1.5] m/s"),
    ("speed_mps", -1, "speed_mps", "walking speed"),
    ("speed_mps", float("nan"), "speed_mps", "a finite number"),
    ("speed_mps", float("inf"), "speed_mps", "a finite number"),
    ("speed_mps", "fast", "speed_mps", "a finite number"),
    ("speed_mps", True, "speed_mps", "a finite number"),
    ("speed_mps", 10**400, "speed_mps", "a finite number"),
    ("handler.handle_length_m", 0.05, "handler.handle_length_m", "telescopic handle in [0.8, 1.2] m"),
    ("handler.handle_length_m", 3.0, "handler.handle_length_m", "telescopic handle in [0.8, 1.2] m"),
    ("handler.elevation_rad", 1.4, "handler.elevation_rad", "handle elevation in [0, 0.8] rad"),
    ("handler.azimuth_offset_rad", -0.5, "handler.azimuth_offset_rad", "angle from straight back"),
    ("handler.side", "middle", "handler.side", "one of ['left', 'right']"),
    ("handler", {"handle_length_m": 0.8, "azimuth_offset_rad": 0.55, "elevation_rad": 0.8}, "handler",
     "clear of the robot"),
    ("handler", [1, 2], "handler", "a mapping"),
    ("handler.grip", "soft", "handler.grip", "known keys"),
    ("pedestrians.0.route", [[1, 1], [1, 1]], "pedestrians[0].route", "a route that moves"),
    ("pedestrians.0.route", [[1, 1], [1, 1], [1.01, 1]], "pedestrians[0].route", "a route that moves"),
    ("pedestrians.0.route", [[0, 0]], "pedestrians[0].route", "2 to 1000"),
    ("pedestrians.0.route", "north", "pedestrians[0].route", "[x, y] points"),
    ("pedestrians.0.speed_mps", 10, "pedestrians[0].speed_mps", "pedestrian speed in [0.1, 3] m/s"),
    ("pedestrians.0.speed_mps", 0, "pedestrians[0].speed_mps", "pedestrian speed"),
    ("pedestrians.0.speed_mps", DELETE, "pedestrians[0].speed_mps", "a finite number"),
    ("pedestrians.0.radius_m", 2.0, "pedestrians[0].radius_m", "pedestrian radius in [0.1, 0.6] m"),
    ("pedestrians.0.start_s", 500, "pedestrians[0].start_s", "present between 0 and the time limit"),
    ("pedestrians.0.start_s", -400, "pedestrians[0].start_s", "present between 0 and the time limit"),
    ("pedestrians.0.start_s", 1e9, "pedestrians[0].start_s", "a start time in [-1800, 1800] s"),
    ("pedestrians.0.trajectory", "pedestrians/biwi_eth.txt", "pedestrians[0]", "exactly one of 'route' or"),
    ("pedestrians.0.gives_way", "yes", "pedestrians[0].gives_way", "true or false"),
    ("pedestrians.1.id", 4.5, "pedestrians[1].id", "an integer pedestrian id"),
    ("pedestrians.1.id", -1, "pedestrians[1].id", "an integer pedestrian id"),
    ("pedestrians.1.id", True, "pedestrians[1].id", "an integer pedestrian id"),
    ("pedestrians.1.id", 99999, "pedestrians[1].id", "an id present in the trajectory file"),
    ("pedestrians.1.trajectory", 42, "pedestrians[1].trajectory", "a file name"),
    ("pedestrians.1.trajectory", "nowhere.txt", "pedestrians[1].trajectory", "a file relative to"),
    ("pedestrians.1.trajectory", "garbage.txt", "pedestrians[1].trajectory", "ETH/UCY table"),
    ("pedestrians.1.offset", [1e7, 0], "pedestrians[1].offset[0]", "a coordinate in [-10000, 10000] m"),
    ("pedestrians", {"a": 1}, "pedestrians", "a list"),
    ("pedestrians", [{"route": [[0, 0], [1, 0]], "speed_mps": 1.0}] * 1001, "pedestrians", "at most 1000 items"),
    ("paths.0.width_m", 0.05, "paths[0].width_m", "path width in [0.5, 20] m"),
    ("paths.0.width_m", 100, "paths[0].width_m", "path width in [0.5, 20] m"),
    ("paths.0.points", [[0, 0], [0, 0]], "paths[0].points", "points spanning 0.5 to 5000 m"),
    ("paths.1.points", BEZIER_13, "paths[1].points", "a list of 2 to 12"),
    ("paths.0.points", [[0, 0], [1e9, 0]], "paths[0].points[1][0]", "a coordinate in [-10000, 10000] m"),
    ("paths.0.points", [[0, 0], [10, "a"]], "paths[0].points[1][1]", "a finite number"),
    ("paths.0.points", [[0, 0], [10]], "paths[0].points[1]", "a list of 2 numbers"),
    ("paths.0.points", [[0, 0], [1000, 0], [1000, 1000]], "paths", "a map of at most 20000 m^2"),
    ("paths.0.points", [[0, 0], [4000, 0], [0, 0], [4000, 0]], "paths[0].points", "points spanning 0.5 to 5000 m"),
    ("paths.0.kind", "spline", "paths[0].kind", "one of ['bezier', 'polyline']"),
    ("paths.0.walls", "top", "paths[0].walls", "one of ['none', 'left', 'right', 'both']"),
    ("paths", "none", "paths", "a list"),
    ("paths", [], "paths", "at least one path"),
    ("paths", DELETE, "paths", "this key to be present"),
    ("obstacles.0.size_m", [0.001, 0.5], "obstacles[0].size_m[0]", "box side in [0.02, 50] m"),
    ("obstacles.0.size_m", [100, 1], "obstacles[0].size_m[0]", "box side in [0.02, 50] m"),
    ("obstacles.0.size_m", DELETE, "obstacles[0].size_m", "a list of 2 numbers"),
    ("obstacles.1.radius_m", -0.3, "obstacles[1].radius_m", "cylinder radius in [0.02, 50] m"),
    ("obstacles.0.height_m", 0, "obstacles[0].height_m", "obstacle height in [0.05, 10] m"),
    ("obstacles.0.shape", "sphere", "obstacles[0].shape", "one of ['box', 'cylinder']"),
    ("obstacles.0.center", [1e5, 0], "obstacles[0].center[0]", "a coordinate"),
    ("goal.radius_m", 0, "goal.radius_m", "goal radius in [0.1, 10] m"),
    ("goal.center", [30, 30], "goal", "a goal reachable on the paths from the start"),
    ("start", [1.0, 5.0, 0.0], "start", "a point on a path"),
    ("start", [1.0, float("inf"), 0.0], "start[1]", "a finite number"),
    ("start", [1.0, 0.0], "start", "a list of 3 numbers"),
    ("start", DELETE, "start", "this key to be present"),
    ("time_limit_s", 0, "time_limit_s", "episode length in [1, 1800] s"),
    ("time_limit_s", 1e7, "time_limit_s", "episode length in [1, 1800] s"),
    ("dpad.0.t_s", 100, "dpad[0].t_s", "press time within the time limit in [0, 25] s"),
    ("dpad.0.button", "jump", "dpad[0].button", "one of ['center'"),
    ("bounds", [0, 0, 1000, 1000], "bounds", "a map of at most 20000 m^2"),
    ("bounds", [0, 0, -1, 5], "bounds", "xmax > xmin"),
    ("bounds", [0, 0, 5], "bounds", "a list of 4 numbers"),
    ("name", [1, 2], "name", "a string"),
    ("description", {"a": 1}, "description", "a string"),
    ("colour", "red", "colour", "one of the known keys"),
]

RAW: list[tuple[str, bytes, str]] = [
    # (case, file content, what the error says)
    ("invalid YAML", b"paths: [unclosed\n", "not valid YAML (line 2, column 1"),
    ("a YAML list", b"- just\n- a list\n", "top level: expected a mapping of scenario keys"),
    ("an empty file", b"", "top level: expected a mapping of scenario keys (an empty file?)"),
    ("a tab indent", b"paths:\n\t- a\n", "not valid YAML (line 2"),
    ("an undefined alias", b"paths: *nope\n", "found undefined alias"),
    ("a Python object tag", b'paths: !!python/object/apply:os.system ["echo hi"]\n',
     "could not determine a constructor"),
    ("not UTF-8", b"\xff\xfe paths", "expected a UTF-8 text file"),
    ("nested too deeply", b"paths: " + b"[" * 3000 + b"]" * 3000 + b"\n", "nested too deeply"),
    ("an exponent YAML reads as text", yaml.safe_dump({**BASE, "speed_mps": 0}).encode().replace(b"speed_mps: 0",
                                                                                                 b"speed_mps: 1.2e0"),
     "YAML reads this as text"),
    ("a top-level number key", b"1: 2\n", "key '1': expected one of the known keys"),
    ("over 5 MB", b"# " + b"x" * LIMITS.file_bytes + b"\n", "at most 5,000,000 bytes"),
]


def _set(data: dict, dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node: Any = data
    for k in parents:
        node = node[int(k)] if isinstance(node, list) else node[k]
    if value is DELETE:
        del node[int(last) if isinstance(node, list) else last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def test_the_base_scenario_loads(tmp_path: Path) -> None:
    path = tmp_path / "base.yaml"
    path.write_text(yaml.safe_dump(BASE))
    assert load_scenario(path).speed_mps == 1.2


@pytest.mark.parametrize(("dotted", "value", "key", "expected"), EDITS,
                         ids=[f"{e[0]}={str(e[1])[:30]}" for e in EDITS])
def test_a_bad_value_is_refused_with_file_key_and_expectation(tmp_path: Path, dotted: str, value: Any, key: str,
                                                             expected: str) -> None:
    (tmp_path / "garbage.txt").write_text("this is not a table of pedestrians\n")
    data = copy.deepcopy(BASE)
    _set(data, dotted, value)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data, width=10**6))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: key '{key}': expected ") and expected in msg, msg
    assert "\n" not in msg and len(msg) < 400


@pytest.mark.parametrize(("case", "content", "expected"), RAW, ids=[r[0] for r in RAW])
def test_a_file_that_is_not_a_scenario_is_refused_in_one_line(tmp_path: Path, case: str, content: bytes,
                                                              expected: str) -> None:
    path = tmp_path / "s.yaml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg, msg


@pytest.mark.parametrize("where", ["missing", "folder"])
def test_a_path_that_is_no_file_is_named(tmp_path: Path, where: str) -> None:
    path = tmp_path / "s.yaml"
    if where == "folder":
        path.mkdir()
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    expected = "no such scenario file" if where == "missing" else "cannot read scenario file (Is a directory)"
    assert str(err.value).startswith(str(path)) and expected in str(err.value)


# -- fuzzing: any mapping loads into a world the simulator runs, or raises ScenarioError ----------

def _key_paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _key_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _key_paths(v, (*prefix, i))
    return out


KEY_PATHS = [*_key_paths(BASE), ("bounds",), ("handler", "elevation_rad"), ("handler", "azimuth_offset_rad")]
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=6),
                    st.floats(-30, 30), st.integers(-3, 30), st.sampled_from(["box", "cylinder", "both", "left"]))
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=6), inner,
                                                                                          max_size=3), max_leaves=10)


@st.composite
def mutated_scenarios(draw: st.DrawFn) -> dict:
    """The base scenario with one to three values replaced by anything or removed."""
    data = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        *parents, last = draw(st.sampled_from(KEY_PATHS))
        node: Any = data
        for k in parents:
            if not isinstance(node, dict | list) or (isinstance(node, list) and not isinstance(k, int)) \
                    or (isinstance(node, list) and k >= len(node)) or (isinstance(node, dict) and k not in node):
                break
            node = node[k]
        else:
            if isinstance(node, dict) and draw(st.booleans()) and last in node:
                del node[last]
            elif isinstance(node, dict) or (isinstance(node, list) and isinstance(last, int) and last < len(node)):
                node[last] = draw(VALUES)
    return data


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.one_of(mutated_scenarios(), VALUES, st.dictionaries(st.sampled_from(sorted(BASE)), VALUES, max_size=6)))
def test_fuzz_any_mapping_loads_or_raises_scenario_error(data: Any) -> None:
    try:
        world = world_from_dict(data)
    except ScenarioError as e:
        assert "\n" not in str(e)
        return
    lo, hi = LIMITS.walking_speed_mps
    assert lo <= world.speed_mps <= hi and world.paths
    assert all(LIMITS.path_width_m[0] <= p.width_m <= LIMITS.path_width_m[1] for p in world.paths)
    assert all(len(t.times_s) >= 2 for t in world.pedestrians)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(mutated_scenarios())
def test_fuzz_a_loaded_world_resets_and_steps_in_the_simulator(data: dict) -> None:
    from milo.sim import make_vec_env

    try:
        world = world_from_dict(data)
    except ScenarioError:
        return
    env = make_vec_env(1, seed=0, scenario=world)
    env.reset()
    obs, *_ = env.step(np.zeros((1, 3), np.float32))
    assert obs.shape == (1, 9, 200, 200)
