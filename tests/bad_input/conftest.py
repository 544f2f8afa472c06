"""Helpers of the bad-input campaign: run a command in-process, read its one-line error, and check
that a folder is left as it was."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from milo.cli import main


def error_line(err: str) -> str:
    """The error a command printed on stderr: its last line; argparse's usage lines may come before
    it, nothing else (no traceback, no second line of error)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines, "nothing on stderr"
    assert "Traceback" not in err, err
    assert all(ln.startswith(("usage:", " ")) for ln in lines[:-1]), err
    return lines[-1]


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]) -> Callable[[list[str]], tuple[int, str]]:
    """``run(argv) -> (exit code, error line)`` of ``milo ARGV`` run in this process."""
    def run(argv: list[str]) -> tuple[int, str]:
        try:
            code = main(argv)
        except SystemExit as e:  # argparse's own refusals
            code = e.code
        return int(code or 0), error_line(capsys.readouterr().err)
    return run


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def snapshot() -> Callable[[Path], dict[str, bytes]]:
    """``snapshot(folder)``: every file under it with its bytes, to compare before and after a command."""
    return _snapshot
