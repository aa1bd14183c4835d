"""The ``varigain`` command: argument parsing and exit codes only."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from varigain.errors import ConfigError, SimulationError, VarigainError
from varigain.models.registry import MODELS

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_SIMULATION = 0, 1, 2, 3


def _models(_: argparse.Namespace) -> int:
    print(f"{'name':<10} {'dof':>3}  description")
    for name in sorted(MODELS):
        robot = MODELS[name]()
        print(f"{name:<10} {robot.dof:>3}  {robot.description}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = argparse.ArgumentParser(
        prog="varigain",
        description="Inverse-dynamics control with saturating PD gains: simulate and compare.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of failures")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("models", help="list the registered robots")
    p.set_defaults(func=_models)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 1 internal, 2 input, 3 simulation)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its usage message
        return EXIT_OK if exc.code == 0 else EXIT_INPUT
    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args))
    except ConfigError as exc:
        if debug:
            raise
        print(f"varigain: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except SimulationError as exc:
        if debug:
            raise
        print(f"varigain: simulation failed: {exc}", file=sys.stderr)
        return EXIT_SIMULATION
    except VarigainError as exc:
        if debug:
            raise
        print(f"varigain: error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("varigain: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
