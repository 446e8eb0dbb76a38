"""The ``flexarm`` command: ``flexarm <command> --help`` for each."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Small matrices only (4x4 plants, 5x5 exponentials): multi-threaded BLAS buys nothing and its
# spinning threads steal the core the real-time loop runs on. Set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from collections.abc import Sequence

# Each name is a module in server/commands with a register(subparsers) function.
COMMANDS = ("scenarios", "simulate", "serve", "rig", "sweep", "export")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexarm",
        description="Flexible-arm lab: algebraic omega0 identification and adaptive two-stage GPI control.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"server.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"server.commands.{name}":
                raise
            continue  # command not built yet
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
