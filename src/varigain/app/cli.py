"""The ``varigain`` command: argument parsing and exit codes only."""

from __future__ import annotations

import _thread
import argparse
import os
import shlex
import signal
import sys
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from varigain import __version__
from varigain.errors import (
    ConfigError,
    OutputError,
    ResultFileError,
    SimulationError,
    VarigainError,
)
from varigain.robots.registry import MODELS

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_SIMULATION, EXIT_CHECKS = 0, 1, 2, 3, 4
#: Disk a design's folder needs at most [bytes]: two JSON and Markdown files, one figure, and
#: design.html with the check run's replay.html (runner.PAGES_BYTES bounds the pages).
DESIGN_BYTES = 45_000_000
#: Signals that end a run like Ctrl-C does: the temporary folder is removed, the exit code is
#: 128 + the signal's number.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Stopped(BaseException):
    """A stop signal arrived (a BaseException, like KeyboardInterrupt, so no handler eats it)."""

    def __init__(self, signum: int) -> None:
        """Keep the signal's number."""
        super().__init__(signum)
        self.signum = signum


def _stop(signum: int, _frame: object) -> None:
    _RECEIVED.append(signum)
    raise Stopped(signum)


def _show_warning(message: Warning | str, *_: object, **__: object) -> None:
    """A warning as one line of varigain's, not Python's file:line form."""
    print(f"varigain: warning: {message}", file=sys.stderr)


def _interrupt(signum: int, _frame: object) -> None:
    _RECEIVED.append(signum)
    raise KeyboardInterrupt


def _unraisable(hook: Any, after: float = 0.02) -> Any:
    """A sys.unraisablehook that does not let an interrupt be swallowed.

    A stop signal's exception raised while Python runs a garbage-collector callback or a
    finaliser (Dask installs one) is "ignored": printed as a traceback, and the command goes
    on. This hook prints nothing for it and has the signal delivered to the main thread again
    ``after`` seconds later, from a thread of its own: delivered at once, inside the hook, the
    handler's exception would be swallowed by the hook's own caller. Should the second delivery
    land in a callback too, the hook runs again. Any other unraisable exception goes to ``hook``.
    """

    def deliver_again(signum: int) -> None:
        time.sleep(after)
        if not _DONE:  # the command has not ended meanwhile (by this interrupt or otherwise)
            _thread.interrupt_main(signal.Signals(signum))

    def unraisable(info: Any) -> None:
        if isinstance(info.exc_value, KeyboardInterrupt | Stopped) and _RECEIVED:
            threading.Thread(target=deliver_again, args=(_RECEIVED[-1],), daemon=True).start()
            return
        hook(info)

    return unraisable


#: The stop signals this process received: a library that turns the interrupt into another
#: error (an import cut short) is still reported as the interrupt it was.
_RECEIVED: list[int] = []
#: True once :func:`main` has ended: an interrupt delivered again after that would end the
#: interpreter's finalisation by SIGINT, after the command had said it was interrupted.
_DONE = False
#: The command's ``--profile`` measurements (:mod:`varigain.app.profiling`), while it runs.
_PROFILE: list[Any] = []


def say(text: str) -> None:
    """Print a line of progress; a closed standard output does not stop the run.

    After the reader has gone (``varigain paper | head -1``) the rest is discarded: standard
    output is pointed at the null device, so neither this nor the exit's flush fails.
    """
    if _PROFILE:
        text = _PROFILE[0].stamp(text)
    try:
        print(text, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _models(_: argparse.Namespace) -> int:
    say(f"{'name':<10} {'dof':>3}  description")
    for name in sorted(MODELS):
        try:
            robot = MODELS[name]()
        except ConfigError as exc:  # a robot of an extra that is not installed
            say(f"{name:<10} {'?':>3}  {exc}")
            continue
        say(f"{name:<10} {robot.dof:>3}  {robot.description}")
    from varigain.systems.shipped import SUMMARIES

    say("")
    say(f"{'system':<10} {'n':>3}  description (beyond arms: varigain run NAME)")
    for name, (n, line) in SUMMARIES.items():
        say(f"{name:<10} {n:>3}  {line}")
    return EXIT_OK


def _run(args: argparse.Namespace) -> int:
    from varigain import scenario
    from varigain.app import auto_design, background, runner

    doc, _ = scenario.load_document(args.scenario)
    doc = scenario.apply_overrides(doc, args.set or [])
    if "system" in doc:  # a system beyond arms (varigain.systems)
        return _run_system(args, doc)
    # the loop's compile is most of a first run: in a process of its own while this one builds
    stand_in = auto_design.placeholders(doc)
    background.compile_ahead(stand_in)
    # bad input first; then what the run compiles after its main runs, while the loop compiles
    background.rehearse_meanwhile(scenario.build(stand_in, args.controller or None))
    doc, designs = auto_design.resolve(doc, say, args.controller or None)
    exp = replace(scenario.build(doc, args.controller or None), designs=designs)
    # the paper's report sets its a_max beside one designed from the drives (a check)
    design_check = _paper_design if args.command == "paper" else None
    out = args.out if args.out is not None else os.path.join("results", exp.name)
    outcome = runner.run(exp, out, force=args.force, csv=args.csv, progress=say,
                         command=args.invocation, checks_on=not args.no_checks,
                         source=scenario.describe_source(args.scenario),
                         design_check=design_check, animate=args.animate)  # fmt: skip
    if outcome.note:
        print(f"varigain: {outcome.note}", file=sys.stderr)
        if outcome.elsewhere:
            return EXIT_INPUT
    if outcome.checks.failed:
        names = ", ".join(outcome.checks.failed)
        print(f"varigain: the results are written, but these checks could not be completed: "
              f"{names} (see report.md)", file=sys.stderr)  # fmt: skip
        return EXIT_CHECKS
    return EXIT_OK


def _run_system(args: argparse.Namespace, doc: dict[str, Any]) -> int:
    from varigain import scenario
    from varigain.app import system_run
    from varigain.scenario.system import build_system

    if args.command == "paper":
        raise ConfigError("varigain paper runs the paper's scenario; a system's runs with "
                          "varigain run")  # fmt: skip
    if args.animate:
        raise ConfigError(
            "--animate draws an arm's motion; a system beyond arms has no picture "
            "of its own (its report has the output, error and input figures)"
        )
    exp = build_system(doc, args.controller or None)
    out = args.out if args.out is not None else os.path.join("results", exp.name)
    outcome = system_run.run(exp, out, force=args.force, csv=args.csv, progress=say,
                             command=args.invocation,
                             source=scenario.describe_source(args.scenario),
                             checks_on=not args.no_checks)  # fmt: skip
    if outcome.note:
        print(f"varigain: {outcome.note}", file=sys.stderr)
        if outcome.elsewhere:
            return EXIT_INPUT
    return EXIT_OK


def _design_system(args: argparse.Namespace, doc: dict[str, Any]) -> int:
    from varigain.app import system_design
    from varigain.scenario.system import build_system

    exp = build_system(doc)
    names = system_design.designable(exp)
    name = args.controller or (names[0] if names else "")
    out = args.out if args.out is not None else os.path.join("results", f"{exp.name}-design")
    say(f"system {exp.system.name}: designing k_max of {name or '(none)'} from the input limits")
    found = system_design.design(exp, name, progress=say)
    final = system_design.write(exp, found, out, args.force, args.invocation)
    check = found["check"]
    say(f"  k_max = {found['k_max'][0]:.6g} from {found['states_sampled']} sampled states; its "
        f"run clipped {100 * check['clipped_fraction']:.3g} % of the samples")  # fmt: skip
    say(f"design in {final}")
    return EXIT_OK


def _paper_design(exp: Any, progress: Any) -> dict[str, Any]:
    """The paper report's design check: its first saturating controller's a_max designed."""
    from varigain.app import auto_design
    from varigain.control.gains import SATURATING

    names = [c.name for c in exp.controllers if c.gains.kind == SATURATING]
    return auto_design.designed_check(exp, names[0], progress) if names else {}


def _design(args: argparse.Namespace) -> int:
    from varigain import scenario
    from varigain.app import auto_design, background, design_job
    from varigain.output import folders

    doc, _ = scenario.load_document(args.scenario)
    doc = scenario.apply_overrides(doc, args.set or [])
    if "system" in doc:  # a system beyond arms: a sampled design (varigain.app.system_design)
        return _design_system(args, doc)
    stand_in = auto_design.placeholders(doc)  # an "auto" a_max is what is designed
    background.compile_ahead(stand_in)  # as a run's (_run)
    exp = scenario.build(stand_in)
    background.rehearse_meanwhile(exp)
    out = args.out if args.out is not None else os.path.join("results", f"{exp.name}-design")
    # the folder is claimed before anything is computed, as for a run
    with folders.claim(out, args.force, DESIGN_BYTES) as claim:
        c = design_job.pick(exp, args.controller)
        if c.room is not None:  # a drives law: its design is the floor of its room
            f, check, res = design_job.run_floor(exp, c, say)
            for line in design_job.floor_table(f, check):
                say(line)
            final = design_job.write_floor(claim, exp, f, check, res, args.invocation)
        else:
            d, check, res = design_job.run_design(exp, c.name, say)
            for line in design_job.table(d):
                say(line)
            final = design_job.write(claim, exp, d, check, res, args.invocation)
    say(f"design in {final}")
    return EXIT_OK


def _sweep(args: argparse.Namespace) -> int:
    from varigain import scenario, sweep
    from varigain.app import auto_design
    from varigain.sweep import study
    from varigain.sweep.points import MAX_POINTS
    from varigain.sweep.report import redraw

    if args.report:
        say(f"report in {redraw(args.report)}")
        return EXIT_OK
    plan = study.load(args.study) if args.study else None
    source = args.scenario or (plan.scenario if plan else None)
    if not source:
        shipped = ", ".join(study.names())
        raise ConfigError(f"varigain sweep needs a SCENARIO, a --study NAME (one of {shipped}) "
                          "or --report DIR to redraw a store")  # fmt: skip
    doc, _ = scenario.load_document(source)
    doc = scenario.apply_overrides(doc, [*(plan.set if plan else []), *(args.set or [])])
    controllers = args.controller or (plan.controllers if plan else None)
    # an "auto" a_max of the base is designed once, for the nominal plant, as a study's values
    doc, _ = auto_design.resolve(doc, say, only=controllers)
    # a --grid of a study's key sweeps it instead of the study's values, as --set overrides
    given = {g.split("=", 1)[0].strip() for g in args.grid or []}
    grids = [*(g for g in (plan.grid if plan else []) if g.split("=", 1)[0].strip() not in given),
             *(args.grid or [])]  # fmt: skip
    randoms = [*(plan.random if plan else []), *(args.random or [])]
    samples = args.samples or (plan.samples if plan else 0)
    seed = args.seed if args.seed is not None else (plan.seed if plan else 0)
    axes = auto_design.study_values(doc, plan.values, say) if plan else []
    name = (plan.name if plan and "/" not in plan.name else None) or doc.get("name", "scenario")
    out = args.out if args.out is not None else os.path.join("results", f"{name}-sweep")
    max_points = MAX_POINTS if args.max_points is None else args.max_points
    res = sweep.sweep(doc, out, grids, randoms, samples, seed, controllers, args.scheduler,
                      args.workers, args.retry_failed, args.invocation, say, args.batch, axes,
                      args.records, max_points)  # fmt: skip
    for p in res.invalid:
        print(f"varigain: invalid point {p.values} ({p.controller}): {p.invalid}", file=sys.stderr)
    say(f"store in {res.store.path}: {res.total} points, {res.stored} already stored, "
        f"{res.ran} run now ({res.failed} failed), {len(res.invalid)} invalid")  # fmt: skip
    return EXIT_OK


def _scenario_show(args: argparse.Namespace) -> int:
    from varigain import scenario
    from varigain.app import auto_design

    doc, text = scenario.load_document(args.name)
    say(text.rstrip("\n"))
    if auto_design.autos(doc):
        _, designs = auto_design.resolve(doc, say)
        say("")
        for name, d in designs.items():
            a, k = d["a_max_m_s2"], d["k_max_m_s2"]
            say(f"# designed: controllers.{name}.a_max = [{', '.join(f'{v:.6g}' for v in a)}] "
                f"m/s^2, k_max = [{', '.join(f'{v:.4g}' for v in k)}] m/s^2 "
                f"({'cached' if d['cached'] else 'designed now'}; varigain design "
                f"{args.name} --controller {name} writes the whole design)")  # fmt: skip
    return EXIT_OK


def _scenario_check(args: argparse.Namespace) -> int:
    from varigain import scenario
    from varigain.app import auto_design, runner

    doc, _ = scenario.load_document(args.file)
    doc = scenario.apply_overrides(doc, args.set or [])
    if "system" in doc:
        from varigain.scenario.system import build_system

        sys_exp = build_system(doc)
        say(f"{scenario.describe_source(args.file)}: valid; system {sys_exp.system.name}, "
            f"controllers {', '.join(c.name for c in sys_exp.controllers)}, "
            f"{sys_exp.settings.steps} samples")  # fmt: skip
        return EXIT_OK
    # a_max = "auto" is designed by a run; validating needs only a stand-in
    exp = scenario.build(auto_design.placeholders(doc))
    runner.check_memory(exp)
    names = ", ".join(c.name for c in exp.controllers)
    peak = runner.peak_memory(exp)["total"] / 1e9
    say(f"{scenario.describe_source(args.file)}: valid; robot {exp.robot.name}, "
        f"controllers {names}, {exp.settings.steps} samples, about {peak:.2g} GB of memory "
        "at the peak")  # fmt: skip
    return EXIT_OK


def _view(args: argparse.Namespace) -> int:
    from pathlib import Path

    from varigain.app import view
    from varigain.output import replay

    replay.need_meshcat()
    folder = Path(args.results)
    rp = view.of_point(folder, args.point) if args.point else view.of_results(folder)
    try:
        view.serve(rp, args.port, args.controller, say)
    except (KeyboardInterrupt, Stopped):  # the way a replay's serving ends
        _RECEIVED.clear()
        say("replay stopped")
    return EXIT_OK


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", help="results folder (default results/NAME)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")  # fmt: skip
    p.add_argument("--controller", action="append", metavar="NAME",
                   help="run only this controller of the scenario (repeatable)")  # fmt: skip
    p.add_argument("--force", action="store_true",
                   help="replace an existing results folder that varigain wrote")  # fmt: skip
    p.add_argument("--csv", action="store_true", help="also write one CSV per controller")
    p.add_argument(
        "--animate",
        action="store_true",
        help="also write animation.gif, the runs animated (a few seconds, < 2 MB)",
    )
    p.add_argument("--no-checks", action="store_true",
                   help="skip the exact-model and plane-above-path checks")  # fmt: skip
    _add_profile_option(p)


def _add_profile_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", action="store_true",
                   help="time each progress line and end with where the time went (CPU, "
                        "numba's compiles)")  # fmt: skip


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
    p = sub.add_parser("design", help="design a_max from the drives, certified over a region")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--out", metavar="DIR", help="results folder (default results/NAME-design)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario value by its dotted path (repeatable)")  # fmt: skip
    p.add_argument("--controller", metavar="NAME",
                   help="the saturating-gain controller (default: the first)")  # fmt: skip
    p.add_argument("--force", action="store_true",
                   help="replace an existing results folder that varigain wrote")  # fmt: skip
    _add_profile_option(p)
    p.set_defaults(func=_design)
    p = sub.add_parser("sweep", help="run a scenario over a grid or random sample of its values")
    p.add_argument("scenario", metavar="SCENARIO", nargs="?")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="fixed for every point")
    p.add_argument(
        "--grid",
        action="append",
        metavar="KEY=SPEC",
        help="a,b,c | start:stop:count | log:start:stop:count (a full factorial)",
    )
    p.add_argument(
        "--random",
        action="append",
        metavar="KEY=DIST",
        help="uniform:a:b | normal:mu:sigma | loguniform:a:b",
    )
    p.add_argument("--samples", type=int, default=0, metavar="N", help="draws of --random")
    p.add_argument("--seed", type=int, metavar="S", help="seed of --random (default 0)")
    p.add_argument("--controller", action="append", metavar="NAME")
    p.add_argument("--out", metavar="DIR", help="the store (default results/NAME-sweep)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    p.add_argument("--workers", type=int, metavar="N", help="local workers (default: cores)")
    p.add_argument("--retry-failed", action="store_true", help="run failed points again")
    p.add_argument("--batch", type=int, metavar="N", help="points per task (default: ~2 s)")
    p.add_argument("--max-points", type=int, metavar="N",
                   help="refuse sweeps of more points (default 1e6), counted before anything "
                   "is built")  # fmt: skip
    p.add_argument("--report", metavar="DIR", help="redraw the report of a store, run nothing")
    p.add_argument(
        "--study",
        metavar="NAME|FILE",
        help="a shipped study (robustness) or a study file: its scenario and keys",
    )
    p.add_argument("--records", action="store_true",
                   help="keep each run's full records in the store's records/ (npz)")  # fmt: skip
    p.set_defaults(func=_sweep)
    p = sub.add_parser("scenario", help="show or check scenario files")
    ssub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = ssub.add_parser(
        "show", help="print a scenario's TOML (embedded name or file) and any a_max it designs"
    )
    q.add_argument("name", metavar="NAME")
    q.set_defaults(func=_scenario_show)
    q = ssub.add_parser("check", help="validate a scenario without running it")
    q.add_argument("file", metavar="SCENARIO")
    q.add_argument("--set", action="append", metavar="KEY=VALUE")
    q.set_defaults(func=_scenario_check)
    p = sub.add_parser("view", help="serve the 3-D replay of a results folder or a store's point")
    p.add_argument("results", metavar="RESULTS", help="a results folder, or a sweep store")
    p.add_argument("--controller", metavar="NAME", help="show only this law's arm")
    p.add_argument("--point", metavar="KEY",
                   help="a store's point (its key; run the sweep with --records)")  # fmt: skip
    p.add_argument("--port", type=int, default=7070, metavar="N",
                   help="serve on 127.0.0.1:N (default 7070)")  # fmt: skip
    p.set_defaults(func=_view)
    p = sub.add_parser("models", help="list the registered robots")
    p.set_defaults(func=_models)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    0 ok, 1 internal error, 2 bad input or output, 3 a simulation failed, 4 results written
    but a check could not be completed, 128 + N stopped by signal N (130 for Ctrl-C).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its usage message
        return EXIT_OK if exc.code == 0 else EXIT_INPUT
    debug = bool(getattr(args, "debug", False))
    # the command that ran, every flag included, for the manifests and reports
    args.invocation = "varigain " + shlex.join(list(sys.argv[1:] if argv is None else argv))
    global _DONE
    previous = {sig: signal.signal(sig, _stop) for sig in STOP_SIGNALS}
    _RECEIVED.clear()  # one command's signals: main() may run many times in one process
    _DONE = False
    previous[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    shown, unraisable = warnings.showwarning, sys.unraisablehook
    warnings.showwarning = _show_warning
    sys.unraisablehook = _unraisable(unraisable)
    if getattr(args, "profile", False):
        from varigain.app.profiling import Profile

        _PROFILE.append(Profile())
    try:
        code = int(args.func(args))
        if _PROFILE:
            for line in _PROFILE.pop().account():
                say(line)
        if signal.SIGINT in _RECEIVED:  # a library caught the interrupt and the command went on
            print("varigain: interrupted; a library swallowed the interrupt, so the command ran "
                  "to its end and its results are complete", file=sys.stderr)  # fmt: skip
            return 128 + signal.SIGINT
        return code
    except (ConfigError, OutputError, ResultFileError) as exc:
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
    except KeyboardInterrupt as exc:
        kept = getattr(exc, "kept", "no results were written")
        print(f"varigain: interrupted; {kept}", file=sys.stderr)
        return 128 + signal.SIGINT
    except Stopped as exc:
        name = signal.Signals(exc.signum).name
        kept = getattr(exc, "kept", "no results were written")
        print(f"varigain: stopped by {name}; {kept}", file=sys.stderr)
        return 128 + exc.signum
    except Exception as exc:  # a bug: say so briefly, details with --debug
        if _RECEIVED and not debug:  # the error an interrupt caused on its way out
            name = signal.Signals(_RECEIVED[0]).name
            print(f"varigain: stopped by {name}; no results were written", file=sys.stderr)
            return 128 + _RECEIVED[0]
        if debug:
            raise
        print(f"varigain: internal error: {type(exc).__name__}: {exc} (rerun with --debug for "
              "the traceback)", file=sys.stderr)  # fmt: skip
        return EXIT_INTERNAL
    finally:
        if _PROFILE:  # the command failed: no account printed, but its numba listener removed
            _PROFILE.pop().account()
        _DONE = True
        warnings.showwarning = shown
        sys.unraisablehook = unraisable
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
