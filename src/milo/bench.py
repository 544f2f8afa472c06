"""``milo bench NAME``: run ``bench/NAME.py`` of the source checkout (benchmarks print JSON)."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path


def bench_dir() -> Path:
    """The repository's ``bench/`` folder (benchmarks are not installed with the package)."""
    for base in (Path(__file__).resolve().parents[2], Path.cwd()):
        if (base / "bench").is_dir():
            return base / "bench"
    raise FileNotFoundError("milo bench needs a source checkout with a bench/ folder (run it from the repository)")


def _run(args: argparse.Namespace) -> int:
    folder = bench_dir()
    script = folder / f"{args.name}.py"
    if not script.is_file():
        names = sorted(p.stem for p in folder.glob("*.py") if not p.stem.startswith("_"))
        print(f"milo bench: no benchmark {args.name!r}; available: {', '.join(names)}", file=sys.stderr)
        return 2
    sys.argv = [str(script), *args.rest]
    sys.path.insert(0, str(folder))
    runpy.run_path(str(script), run_name="__main__")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark from bench/ (JSON output)")
    p.add_argument("name", help="benchmark name, e.g. sim or train")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments passed to the benchmark")
    p.set_defaults(func=_run)
