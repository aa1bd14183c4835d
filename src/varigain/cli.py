"""The ``varigain`` command: argument parsing and exit codes only."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from varigain import __version__
from varigain.errors import ConfigError, SimulationError, VarigainError
from varigain.models.registry import MODELS

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_SIMULATION = 0, 1, 2, 3


def _models(_: argparse.Namespace) -> int:
    print(f"{'name':<10} {'dof':>3}  description")
    for name in sorted(MODELS):
        robot = MODELS[name]()
        print(f"{name:<10} {robot.dof:>3}  {robot.description}")
    return EXIT_OK


def _run(args: argparse.Namespace) -> int:
    from varigain import runner, scenario

    doc, _ = scenario.load_document(args.scenario)
    doc = scenario.apply_overrides(doc, args.set or [])
    exp = scenario.build(doc, args.controller or None)
    out = Path(args.out) if args.out else Path("results") / exp.name
    words = ["varigain", args.command, *([args.scenario] if args.command == "run" else [])]
    words += [f"--set {s}" for s in args.set or []]
    words += [f"--controller {c}" for c in args.controller or []]
    runner.run(exp, out, force=args.force, csv=args.csv, command=" ".join(words),
               checks=not args.no_checks)  # fmt: skip
    return EXIT_OK


def _scenario_show(args: argparse.Namespace) -> int:
    from varigain import scenario

    print(scenario.embedded_text(args.name), end="")
    return EXIT_OK


def _scenario_check(args: argparse.Namespace) -> int:
    from varigain import scenario

    doc, _ = scenario.load_document(args.file)
    exp = scenario.build(scenario.apply_overrides(doc, args.set or []))
    names = ", ".join(c.name for c in exp.controllers)
    print(f"{args.file}: valid; robot {exp.robot.name}, controllers {names}, "
          f"{exp.settings.steps} samples")  # fmt: skip
    return EXIT_OK


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", help="results folder (default results/NAME)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")  # fmt: skip
    p.add_argument("--controller", action="append", metavar="NAME",
                   help="run only this controller of the scenario (repeatable)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing results folder")
    p.add_argument("--csv", action="store_true", help="also write one CSV per controller")
    p.add_argument("--no-checks", action="store_true",
                   help="skip the exact-model and plane-above-path checks")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = argparse.ArgumentParser(
        prog="varigain",
        description="Inverse-dynamics control with saturating PD gains: simulate and compare.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of failures")
    parser.add_argument("--version", action="version", version=f"varigain {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("paper", help="reproduce the paper's Section III (= run paper)")
    _add_run_options(p)
    p.set_defaults(func=_run, scenario="paper")
    p = sub.add_parser("run", help="run a scenario: an embedded name or a TOML file")
    p.add_argument("scenario", metavar="SCENARIO")
    _add_run_options(p)
    p.set_defaults(func=_run)
    p = sub.add_parser("scenario", help="show or check scenario files")
    ssub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = ssub.add_parser("show", help="print an embedded scenario's TOML")
    q.add_argument("name", metavar="NAME")
    q.set_defaults(func=_scenario_show)
    q = ssub.add_parser("check", help="validate a scenario file without running it")
    q.add_argument("file", metavar="FILE")
    q.add_argument("--set", action="append", metavar="KEY=VALUE")
    q.set_defaults(func=_scenario_check)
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
        print("varigain: interrupted; no results were written", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: say so briefly, details with --debug
        if debug:
            raise
        print(f"varigain: internal error: {type(exc).__name__}: {exc} (rerun with --debug for "
              "the traceback)", file=sys.stderr)  # fmt: skip
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
