"""The layers are one-way: every import between Milo's packages, read from the code with ``ast`` (lazy
imports inside functions and ``TYPE_CHECKING`` blocks included), is one the table allows. The table is
the one in docs/design.md ("Layers"); it lists no exceptions."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "milo"

FOUNDATION = frozenset({"milo", "spec", "geometry", "rates", "errors"})
"""The package's root (its version), the contracts every layer shares and the one-line error text of user
files; they import no other layer."""

ALLOWED: dict[str, frozenset[str]] = {
    "milo": frozenset(),
    "spec": frozenset(),
    "geometry": frozenset(),
    "rates": frozenset(),
    "errors": frozenset(),
    "world": FOUNDATION,
    "bev": FOUNDATION,
    "sim": FOUNDATION | {"world", "bev"},
    "perception": FOUNDATION | {"bev"},
    "nav": FOUNDATION | {"bev", "perception"},
    "robot": FOUNDATION | {"world", "bev", "sim", "perception"},
    "speech": FOUNDATION | {"bev", "perception"},
    "runtime": FOUNDATION | {"world", "bev", "perception", "nav", "robot", "speech"},
    "scale": FOUNDATION,
    "learn": FOUNDATION | {"world", "bev", "sim", "perception", "nav", "scale"},
    "eval": FOUNDATION | {"world", "bev", "sim", "perception", "nav", "robot", "speech", "runtime", "scale"},
}
"""Layer -> the layers it may import. Commands sit on top and may import any layer."""

COMMANDS = frozenset({"cli", "bench", "calibrate", "doctor", "guide", "sweep"})
"""Top-level command modules (``milo <command>``)."""


def _layer(module: str) -> str:
    """``milo.eval.runner`` -> ``eval``; ``milo.spec`` -> ``spec``; ``milo`` -> ``milo``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every import in the file, wherever it is."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
            else:
                found.append((node.lineno, node.module or ""))
    return [(line, m) for line, m in found if m == "milo" or m.startswith("milo.")]


def test_every_layer_is_in_the_table() -> None:
    layers = {_layer(_module_name(p)) for p in SRC.rglob("*.py")}
    missing = layers - set(ALLOWED) - COMMANDS
    assert not missing, f"layers missing from the table: {sorted(missing)}"


def test_the_table_is_one_way() -> None:
    def reaches(start: str, goal: str, seen: frozenset[str] = frozenset()) -> bool:
        return any(d == goal or (d not in seen and reaches(d, goal, seen | {d})) for d in ALLOWED[start])

    assert not [layer for layer in ALLOWED if reaches(layer, layer)]


def test_imports_follow_the_layers() -> None:
    bad = []
    for path in sorted(SRC.rglob("*.py")):
        own = _layer(_module_name(path))
        if own in COMMANDS:
            continue
        for line, module in _imports(path):
            target = _layer(module)
            if target != own and target not in ALLOWED[own]:
                bad.append(f"{path.relative_to(SRC.parent)}:{line} imports {module} ({own} may import "
                           f"{', '.join(sorted(ALLOWED[own])) or 'no other layer'})")
    assert not bad, "\n".join(bad)


def test_backends_named_by_string_are_robot_modules() -> None:
    from milo.robot.base import BACKENDS

    assert {_layer(target.split(":")[0]) for target in BACKENDS.values()} == {"robot"}
