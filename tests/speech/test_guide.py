"""``milo guide`` speaks: a short run on the simulated Go2 acknowledges a scripted D-pad press within 0.5 s
in guide.json's ``speech`` and in the recording's ``/speech`` topic; ``--speech none`` says nothing."""

from __future__ import annotations

import json

import yaml

from milo.cli import main
from milo.runtime.recording import read_recording


def _scenario(tmp_path):
    path = tmp_path / "press.yaml"
    path.write_text(yaml.safe_dump({
        "name": "press", "paths": [{"kind": "polyline", "points": [[0, 0], [30, 0]], "width_m": 2.0}],
        "start": [1.0, 0.0, 0.0], "goal": {"center": [29.0, 0.0], "radius_m": 1.0}, "time_limit_s": 40,
        "dpad": [{"t_s": 2.0, "button": "up"}]}))
    return path


def test_a_dpad_press_is_acknowledged_in_guide_json_within_half_a_second(tmp_path, capsys):
    out = tmp_path / "g"
    code = main(["guide", "--scenario", str(_scenario(tmp_path)), "--sensors", "small", "--duration-s", "4",
                 "--quiet", "--no-movie", "--out", str(out)])
    assert code == 0
    (ep,) = json.loads((out / "guide.json").read_text())["episodes"]
    acks = [s for s in ep["speech"] if s["kind"] == "state"]
    assert acks and acks[0]["text"] == "speed 1.0", ep["speech"]
    assert 2.0 <= acks[0]["t_s"] <= 2.5
    assert all(set(s) == {"t_s", "text", "kind", "clock", "distance_m"} for s in ep["speech"])
    recorded = read_recording(out / "guide.mcap").other["/speech"]
    assert [m.data["text"] for m in recorded] == [s["text"] for s in ep["speech"]]
    assert "speech    2.00 s [state] speed 1.0" in capsys.readouterr().err


def test_speech_none_says_nothing(tmp_path):
    out = tmp_path / "g"
    assert main(["guide", "--scenario", str(_scenario(tmp_path)), "--sensors", "small", "--duration-s", "3",
                 "--quiet", "--no-movie", "--no-record", "--speech", "none", "--out", str(out)]) == 0
    (ep,) = json.loads((out / "guide.json").read_text())["episodes"]
    assert ep["speech"] == []
