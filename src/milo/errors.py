"""One-line error text shared by every loader of user files (scenarios, calibrations)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def yaml_problem(error: Any) -> str:
    """A ``yaml.YAMLError`` on one line: where, and what the parser expected."""
    mark = getattr(error, "problem_mark", None)
    problem = getattr(error, "problem", None)
    if mark is not None and problem:
        return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"
    return " ".join(str(error).split())


def read_yaml(path: Path, what: str, error: type[Exception]) -> Any:
    """The YAML document in ``path``, or ``error`` on one line: "PATH: cannot read the WHAT (why)" or
    "PATH: not YAML (where, what the parser expected)"."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise error(f"{path}: cannot read the {what} ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise error(f"{path}: not YAML ({yaml_problem(e)})") from None
