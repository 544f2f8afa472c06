"""One-line error text shared by every loader of user files (scenarios, calibrations)."""

from __future__ import annotations

from typing import Any


def yaml_problem(error: Any) -> str:
    """A ``yaml.YAMLError`` on one line: where, and what the parser expected."""
    mark = getattr(error, "problem_mark", None)
    problem = getattr(error, "problem", None)
    if mark is not None and problem:
        return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"
    return " ".join(str(error).split())
