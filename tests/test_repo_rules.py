"""Codebase rules as tests: the README's commands are what CI runs; heavy imports stay lazy."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    head = text.split("## ", 1)[0]
    return re.findall(r"```bash\n(.+?)\n```", head)


def test_readme_first_screen_has_a_picture_and_exactly_two_commands():
    head = (ROOT / "README.md").read_text().split("## ", 1)[0]
    assert re.search(r"!\[[^\]]+\]\((docs/[^)]+\.(png|gif))\)", head)
    for pic in re.findall(r"\]\((docs/[^)]+)\)", head):
        assert (ROOT / pic).is_file(), pic
    cmds = _readme_commands()
    assert len(cmds) == 2 and "milo guide" in cmds[0] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    assert _readme_commands()[1] in (ROOT / ".ci" / "run").read_text()


def test_cli_help_does_not_import_heavy_packages():
    code = ("import sys; from milo.cli import build_parser; build_parser(); "
            "print(','.join(m for m in ('torch', 'numba', 'rsl_rl', 'ultralytics', 'transformers', 'cv2') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def _calls(name: str) -> list[str]:
    """Modules of src/milo that call or define ``name`` (an attribute call ``x.name(...)`` or ``def name``)."""
    import ast

    found = []
    for path in sorted((ROOT / "src" / "milo").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            called = isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == name
            if called or (isinstance(node, ast.FunctionDef) and node.name == name):
                found.append(str(path.relative_to(ROOT / "src")))
                break
    return found


def test_one_distance_transform_and_one_bezier():
    # OpenCV's exact transform is not repeatable bit for bit; geometry.distance_to_occupied_px is
    assert _calls("distanceTransform") == ["milo/geometry.py"]
    assert _calls("bezier") == ["milo/geometry.py"]
