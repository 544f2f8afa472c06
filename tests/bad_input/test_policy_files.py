"""Bad policy files: each refused by ``load_policy`` (or on its first call) with one line naming the file
and what was expected; and through ``milo demo`` / ``milo eval`` with exit code 2."""

from __future__ import annotations

import dataclasses
import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from milo.eval import demo  # noqa: E402
from milo.nav.policy import METADATA_FILE, PolicyFileError, PolicyMetadata, load_policy  # noqa: E402


class Still(torch.nn.Module):
    """A policy that always answers ``value`` (N, ``width``)."""

    def __init__(self, value: float = 0.0, width: int = 3) -> None:
        super().__init__()
        self.value = value
        self.width = width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((x.shape[0], self.width), self.value)


GOOD = json.loads(PolicyMetadata().to_json())


def _script(path: Path, metadata: str | None, module: torch.nn.Module | None = None) -> None:
    extra = {} if metadata is None else {METADATA_FILE: metadata}
    torch.jit.save(torch.jit.script(module or Still()), str(path), _extra_files=extra)


def _zip(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("notes.txt", "a zip, not a TorchScript archive")


WRITERS: list[tuple[str, Callable[[Path], None], str]] = [
    # (case, how the file is made, what the error says)
    ("missing", lambda p: None, "policy file not found"),
    ("a folder", lambda p: p.mkdir(), "policy file not found"),
    ("empty", lambda p: p.write_bytes(b""), "not a readable TorchScript policy"),
    ("random bytes", lambda p: p.write_bytes(bytes(range(256)) * 8), "not a readable TorchScript policy"),
    ("a zip of text", _zip, "not a readable TorchScript policy"),
    ("a state dict", lambda p: torch.save({"w": torch.zeros(3)}, p), "not a readable TorchScript policy"),
    ("a truncated TorchScript file", lambda p: (_script(p, json.dumps(GOOD)), p.write_bytes(p.read_bytes()[:500])),
     "not a readable TorchScript policy"),
    ("no metadata", lambda p: _script(p, None), f"has no {METADATA_FILE} metadata"),
    ("metadata not JSON", lambda p: _script(p, "{obs_size_px: 200"), "is not valid JSON"),
    ("metadata lacking fields", lambda p: _script(p, json.dumps({"obs_size_px": 200})), "metadata lacks"),
    ("another BEV size", lambda p: _script(p, json.dumps({**GOOD, "obs_size_px": 100})),
     "obs_size_px is 100, this build needs 200"),
    ("another palette", lambda p: _script(p, json.dumps({**GOOD, "palette_version": 0})), "palette_version is 0"),
    ("another viewport", lambda p: _script(p, json.dumps({**GOOD, "viewport_m": 5.0})), "viewport_m 5.0 is not one of"),
    ("another format version", lambda p: _script(p, json.dumps({**GOOD, "format_version": 2})), "format_version is 2"),
    ("another action scale", lambda p: _script(p, json.dumps({**GOOD, "max_lateral_mps": 3.0})),
     "max_lateral_mps is 3.0"),
    ("a number as text", lambda p: _script(p, json.dumps({**GOOD, "obs_channels": "9"})), "obs_channels is '9'"),
]

NOT_AN_OBJECT = [
    pytest.param("5", id="metadata a number"),
    pytest.param("null", id="metadata null"),
    pytest.param(json.dumps(sorted(GOOD)), id="metadata a list of the field names"),
]


@pytest.mark.parametrize(("case", "write", "expected"), WRITERS, ids=[w[0] for w in WRITERS])
def test_a_bad_policy_file_is_refused_in_one_line(tmp_path: Path, case: str, write: Callable[[Path], None],
                                                  expected: str) -> None:
    path = tmp_path / "p.pt"
    write(path)
    with pytest.raises(PolicyFileError) as err:
        load_policy(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg, msg


@pytest.mark.parametrize("metadata", NOT_AN_OBJECT)
def test_metadata_that_is_not_an_object_is_refused(tmp_path: Path, metadata: str) -> None:
    path = tmp_path / "p.pt"
    _script(path, metadata)
    with pytest.raises(PolicyFileError, match="expected an object") as err:
        load_policy(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


@pytest.mark.parametrize(("module", "error", "expected"), [
    (Still(width=2), PolicyFileError, "module returned shape (1, 2), expected (1, 3)"),
    (Still(value=float("nan")), FloatingPointError, "policy produced non-finite actions"),
], ids=["wrong output shape", "nan output"])
def test_a_policy_that_answers_wrongly_is_named_on_its_first_call(tmp_path: Path, module: torch.nn.Module,
                                                                  error: type, expected: str) -> None:
    import numpy as np

    path = tmp_path / "p.pt"
    _script(path, json.dumps(GOOD), module)
    policy = load_policy(path)
    with pytest.raises(error) as err:
        policy.act(np.zeros((1, 9, 200, 200), np.uint8))
    assert str(err.value).startswith(str(path)) and expected in str(err.value)


@pytest.mark.parametrize("command", ["demo", "eval"])
def test_commands_refuse_a_corrupt_policy_with_exit_2(tmp_path: Path, run_cli, snapshot, monkeypatch,
                                                      command: str) -> None:
    monkeypatch.setattr(demo, "STARTUP_NOTICE_S", 1e9)
    path = tmp_path / "corrupt.pt"
    path.write_bytes(bytes(range(256)) * 4)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    before = snapshot(tmp_path)
    if command == "demo":
        argv = ["demo", "--policy", str(path), "--generated", "0", "--steps", "2", "--out", str(out)]
    else:
        argv = ["eval", "--controller", "policy", "--policy", str(path), "--scenarios", "s_bridge",
                "--json", str(out / "r.json"), "--no-progress"]
    code, line = run_cli(argv)
    assert code == 2 and line.startswith(f"milo {command}: {path}: not a readable TorchScript policy"), line
    assert snapshot(tmp_path) == before


def test_the_good_policy_of_this_suite_loads(tmp_path: Path) -> None:
    path = tmp_path / "p.pt"
    _script(path, json.dumps(GOOD))
    assert dataclasses.asdict(load_policy(path).metadata)["obs_size_px"] == 200
