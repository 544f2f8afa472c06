"""Scenario files: loading, real pedestrian trajectories, and errors that name file and key."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from milo.world.pedestrians import DATA_DIR, load_track, trajectory_ids
from milo.world.scenario import ScenarioError, list_scenarios, load_scenario

BASE = """
name: t
paths:
  - {kind: polyline, points: [[0, 0], [10, 0]], width_m: 2.0, walls: both}
start: [1.0, 0.0, 0.0]
goal: {center: [9.0, 0.0], radius_m: 1.0}
"""


def _write(tmp_path, text: str, name: str = "s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_shipped_scenarios_load():
    files = list_scenarios()
    assert files
    for f in files:
        w = load_scenario(f)
        assert w.paths and w.time_limit_s > 0


def test_design_example_fields(tmp_path):
    p = _write(tmp_path, BASE + """
obstacles:
  - {shape: box, center: [6.0, 0.5], size_m: [0.5, 0.5], yaw_rad: 0.3}
  - {shape: cylinder, center: [8.0, -0.5], radius_m: 0.3}
pedestrians:
  - {route: [[10, 0.3], [0, 0.3]], speed_mps: 1.25, start_s: 2.0, gives_way: true}
  - {trajectory: pedestrians/biwi_eth.txt, id: 4, offset: [2.0, -1.0], rotate_rad: 0.5}
handler: {side: left, handle_length_m: 1.1}
speed_mps: 1.2
time_limit_s: 25
dpad: [{t_s: 4.0, button: right}, {t_s: 1.0, button: up}]
""")
    w = load_scenario(p)
    assert [o.shape for o in w.obstacles] == ["box", "cylinder"]
    route, real = w.pedestrians
    assert route.times_s[0] == 2.0 and route.times_s[-1] == pytest.approx(2.0 + 10.0 / 1.25)
    assert route.gives_way and not real.gives_way
    assert np.allclose(real.xy[0], [2.0, -1.0]) and real.times_s[0] == 0.0
    assert w.handler.side == "left" and w.speed_mps == 1.2
    assert [e.button for e in w.dpad] == ["up", "right"]  # sorted by time


def test_eth_trajectory_timing_and_rotation():
    path = DATA_DIR / "pedestrians" / "biwi_eth.txt"
    ids = trajectory_ids(path)
    assert 4 in ids
    a = load_track(path, 4)
    b = load_track(path, 4, offset_xy_m=(1.0, 2.0), rotate_rad=np.pi / 2)
    assert np.allclose(np.diff(a.times_s), 0.4)  # 2.5 Hz
    d = a.xy[-1] - a.xy[0]
    assert np.allclose(b.xy[-1] - b.xy[0], [-d[1], d[0]])
    assert np.allclose(b.xy[0], [1.0, 2.0])
    zara = load_track(DATA_DIR / "pedestrians" / "crowds_zara01_train.txt", 4)
    speed = np.linalg.norm(np.diff(zara.xy, axis=0), axis=1).mean() / 0.4
    assert 0.3 < speed < 2.0  # a person walking


@pytest.mark.parametrize(("edit", "key", "expected"), [
    ("paths: []", "paths", "at least one path"),
    ("paths: [{kind: spline, points: [[0, 0], [1, 0]], width_m: 1}]", "paths[0].kind", "one of"),
    ("paths: [{kind: polyline, points: [[0, 0], [10, 0]], width_m: -1}]", "paths[0].width_m", "in [0.5, 20] m"),
    ("paths: [{kind: polyline, points: [[0, 0]], width_m: 1}]", "paths[0].points", "2 to 1000"),
    ("paths: [{kind: polyline, points: [[0, 0], [10, 0]], width_m: 2, walls: top}]", "paths[0].walls", "one of"),
    ("start: [1.0, 0.0]", "start", "3 numbers"),
    ("colour: red", "colour", "known keys"),
    ("obstacles: [{shape: box, center: [5, 0]}]", "obstacles[0].size_m", "2 numbers"),
    ("pedestrians: [{route: [[0, 0], [1, 1]]}]", "pedestrians[0].speed_mps", "finite number"),
    ("pedestrians: [{trajectory: nowhere.txt, id: 1}]", "pedestrians[0].trajectory", "a file"),
    ("pedestrians: [{trajectory: pedestrians/biwi_eth.txt, id: 99999}]", "pedestrians[0].id", "present"),
    ("pedestrians: [{route: [[0, 0], [1, 1]], speed_mps: 1, gives_way: maybe}]", "pedestrians[0].gives_way",
     "true or false"),
    ("dpad: [{t_s: 1.0, button: jump}]", "dpad[0].button", "one of"),
    ("start: [1.0, 5.0, 0.0]", "start", "off the walkable ground"),
    ("goal: {center: [30.0, 30.0]}", "goal", "no walkable route"),
])
def test_malformed_files_name_file_key_and_expectation(tmp_path, edit, key, expected):
    lines = [ln for ln in BASE.strip().splitlines() if not ln.startswith(edit.split(":")[0] + ":")]
    if edit.startswith("paths"):
        lines = [ln for ln in lines if not ln.startswith("  - {kind")]
    p = _write(tmp_path, "\n".join([*lines, edit]) + "\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    msg = str(err.value)
    assert str(p) in msg and f"'{key}'" in msg and expected in msg


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(_write(tmp_path, "paths: [unclosed"))
    with pytest.raises(ScenarioError, match="a mapping"):
        load_scenario(_write(tmp_path, "- just\n- a list\n"))


def test_relative_trajectory_paths_resolve_next_to_the_scenario_first(tmp_path):
    src = (DATA_DIR / "pedestrians" / "biwi_eth.txt").read_text().splitlines()
    (tmp_path / "mine.txt").write_text("\n".join(ln for ln in src if ln.split()[1] == "4.0"))
    w = load_scenario(_write(tmp_path, BASE + "pedestrians: [{trajectory: mine.txt, id: 4}]\n"))
    assert len(w.pedestrians[0].times_s) > 2
