"""Bad recordings: files that are no Milo recording (empty, not MCAP, another MCAP, another format
version, damaged) are refused by ``read_recording`` with one line naming the file and what was expected;
files cut short or damaged after their start give what they hold, flagged ``truncated`` with a one-line
warning naming the file; ``milo replay`` answers every refusal with exit code 2 and one line."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from milo.perception.types import Odometry
from milo.runtime.record import Recorder
from milo.runtime.recording import RecordingError, read_recording

OTHER_VERSIONS = ["milo.recording/0", "milo.recording/2", "milo.recording/1.1", "MILO.RECORDING/1", "", "rosbag2"]


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The bytes of a small, complete recording: its config and 40 odometry messages over 2 s."""
    path = tmp_path_factory.mktemp("rec") / "good.mcap"
    with Recorder(path, flush_interval_s=0.05) as rec:
        rec.config({"backend": {"backend": "sim"}})
        for k in range(40):
            rec.odometry(Odometry(pose=(0.05 * k, 0.0, 0.0), twist=(0.9, 0.0, 0.0), stamp_s=k / 20))
            rec.event(k / 20, f"step {k}", "info")
    data = path.read_bytes()
    assert len(read_recording(path).odometry) == 40
    return data


def _mcap(path: Path, metadata: dict[str, str] | None, *, name: str = "milo", topic: str | None = None) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        if metadata is not None:
            w.add_metadata(name, metadata)
        if topic is not None:
            schema = w.register_schema("foxglove.Log", "jsonschema", b"{}")
            channel = w.register_channel(topic, "json", schema)
            w.add_message(channel, 0, b"{}", 0)
        w.finish()


def _versioned(path: Path, good: bytes, version: str) -> None:
    _mcap(path, {"format": version, "config": "{}"})


NOT_RECORDINGS: dict[str, tuple[Callable[[Path, bytes], None], str]] = {
    "empty": (lambda p, g: p.write_bytes(b""), "empty"),
    "one byte": (lambda p, g: p.write_bytes(b"\x89"), "not an MCAP file"),
    "text": (lambda p, g: p.write_text("time,x,y\n0,1,2\n" * 50), "not an MCAP file"),
    "json": (lambda p, g: p.write_text('{"format": "milo.recording/1"}'), "not an MCAP file"),
    "zeros": (lambda p, g: p.write_bytes(bytes(4096)), "not an MCAP file"),
    "random bytes": (lambda p, g: p.write_bytes(np.random.default_rng(0).bytes(8192)), "not an MCAP file"),
    "png": (lambda p, g: p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64)), "not an MCAP file"),
    "half the magic": (lambda p, g: p.write_bytes(g[:4]), "not an MCAP file"),
    "the magic alone": (lambda p, g: p.write_bytes(g[:8]), "no 'milo' metadata"),
    "the magic and garbage": (lambda p, g: p.write_bytes(g[:8] + b"\xff" * 500), "no 'milo' metadata"),
    "the first 40 bytes": (lambda p, g: p.write_bytes(g[:40]), "no 'milo' metadata"),
    "mcap without metadata": (lambda p, g: _mcap(p, None), "no 'milo' metadata"),
    "mcap with another tool's metadata": (lambda p, g: _mcap(p, {"format": "milo.recording/1"}, name="rosbag"),
                                          "no 'milo' metadata"),
    "mcap with foreign topics only": (lambda p, g: _mcap(p, None, topic="/rosout"), "no 'milo' metadata"),
    "metadata without a format": (lambda p, g: _mcap(p, {"config": "{}"}), "recording format None"),
    **{f"format {v!r}": (functools.partial(_versioned, version=v), f"format {v!r}") for v in OTHER_VERSIONS},
}


@pytest.mark.parametrize("case", list(NOT_RECORDINGS))
def test_what_is_no_recording_is_refused_in_one_line(case: str, good: bytes, tmp_path: Path) -> None:
    make, expected = NOT_RECORDINGS[case]
    path = tmp_path / "run.mcap"
    make(path, good)
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    message = str(err.value)
    assert expected in message and str(path) in message and "expected" in message and "\n" not in message


@pytest.mark.parametrize("path_kind", ["missing", "directory"])
def test_a_path_that_is_no_file_is_refused_in_one_line(path_kind: str, tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    if path_kind == "directory":
        path.mkdir()
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("keep", [0.98, 0.9, 0.75, 0.5, 0.3])
def test_a_file_cut_short_gives_its_first_part_and_one_warning(keep: float, good: bytes, tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    path.write_bytes(good[: int(keep * len(good))])
    rec = read_recording(path)
    assert rec.truncated and len(rec.odometry) <= 40
    assert [w for w in rec.warnings if "cut short" in w and str(path) in w and "\n" not in w]
    stamps = [o.stamp_s for o in rec.odometry]
    assert stamps == sorted(stamps) and all(s == k / 20 for k, s in enumerate(stamps))


@pytest.mark.parametrize("where", [0.3, 0.6, 0.9])
def test_a_damaged_byte_ends_the_readable_part(where: float, good: bytes, tmp_path: Path) -> None:
    data = bytearray(good)
    at = int(where * len(data))
    data[at: at + 16] = bytes(b ^ 0xFF for b in data[at: at + 16])
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    rec = read_recording(path)
    assert rec.truncated
    assert [w for w in rec.warnings if str(path) in w and "\n" not in w]
    assert all(o.pose[0] == 0.05 * k for k, o in enumerate(rec.odometry)), "what was read is what was recorded"


@pytest.mark.parametrize("case", ["empty", "text", "format 'milo.recording/2'", "mcap without metadata"])
def test_milo_replay_refuses_it_with_exit_2(case: str, good: bytes, tmp_path: Path, run_cli, snapshot) -> None:
    make, expected = NOT_RECORDINGS[case]
    path = tmp_path / "run.mcap"
    make(path, good)
    (tmp_path / "replay.mcap").write_text("an earlier replay")
    before = snapshot(tmp_path)
    code, line = run_cli(["replay", str(path), "--record", str(tmp_path / "replay.mcap")])
    assert code == 2 and expected in line and "run.mcap" in line
    assert snapshot(tmp_path) == before
