"""The ``milo`` command line. Each subcommand lives in its own module and imports its heavy
dependencies only when it runs, so ``milo --help`` starts fast."""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS: dict[str, str] = {
    "demo": "milo.eval.demo",
    "bench": "milo.bench",
    "train": "milo.learn.cli",
    "eval": "milo.eval.cli",
    "perceive": "milo.eval.perceive",
    "guide": "milo.guide",
    "calibrate": "milo.calibrate",
    "doctor": "milo.doctor",
    "sweep": "milo.sweep",
}
"""Subcommand name -> module defining ``register(subparsers)``; the module's parser sets
``func`` (called with the parsed arguments, returning an exit code)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="milo", description="Milo robotic guide dog: simulate, train, evaluate.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in SUBCOMMANDS.values():
        try:
            importlib.import_module(module).register(sub)
        except ModuleNotFoundError as e:
            if not e.name or not e.name.startswith("milo"):
                raise
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
