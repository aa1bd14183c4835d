"""Run an experiment end to end: the main runs, the checks, figures, report, files.

Before anything is simulated the run's peak memory is estimated against the budget and the
destination is claimed (:mod:`varigain.output.folders`): a run that cannot finish or cannot be
written stops in the first second, not after minutes of simulation. Files are written into
the claim's temporary folder and moved into place only when all are written; a failed or
interrupted run leaves nothing behind. A main run that a guard stops fails the whole run
(exit 3); a check that cannot be completed is recorded as failed, and the main results are
written all the same (``Outcome.checks.failed``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

from varigain import __version__
from varigain.app import checks, figures, report
from varigain.app.background import Check, apart, beside, can_fork, failure
from varigain.control.controller import Controller
from varigain.errors import ConfigError, OutputError
from varigain.output import files, folders
from varigain.scenario import Experiment
from varigain.sim.mujoco_plant import simulate_mujoco
from varigain.sim.result import ARRAYS, Result
from varigain.sim.simulate import record_bytes, simulate

Progress = Callable[[str], None]


#: Resident memory of a run before its records [bytes]: the interpreter with NumPy, SciPy,
#: numba's compiled loop and matplotlib. Measured: 330-380 MB for `varigain paper` with a
#: 0.1 s horizon (Linux, Python 3.11); rounded up.
BASE_MEMORY = 450_000_000
#: (samples, m) float arrays alive at once while metrics.summary reduces a run (|e|, e^2,
#: t |e|, the steady slice, the force norm and their reductions).
METRICS_TEMPORARIES = 8
#: Bytes per number of a CSV file (``%.10g`` and a comma), and figures' size on disk.
CSV_BYTES_PER_VALUE = 18
FIGURES_BYTES = 20_000_000
#: replay.html and report.html, the figures inline and the viewer twice (1.2 MB a replay of
#: the paper's two laws for 6 s, measured): a bound
PAGES_BYTES = 40_000_000
#: A check that runs in a forked process of its own (:func:`varigain.app.background.apart`):
#: its private memory beside the parent's shared pages. Measured 73-104 MB for TSID's peer
#: and the design check of the paper (Linux, Python 3.11, sampled every 0.2 s); rounded up.
APART_MEMORY = 150_000_000


@dataclass(frozen=True)
class Outcome:
    """What a run produced (also written to disk).

    Attributes:
        checks: what the checks found; ``checks.failed`` names those that could not be
            completed, with why (empty when all ran).
        out_dir: where the results are; another name than asked when the destination
            appeared or changed during the run (then :attr:`note` says so).
        note: what the final move did that the user should know ("" normally).
        elsewhere: the results are not at the destination asked for (see :attr:`note`).
    """

    results: dict[str, Result]
    metrics: dict[str, Any]
    checks: report.Checks
    out_dir: Path
    wall_s: float
    note: str = ""
    elsewhere: bool = False


def _columns(exp: Experiment) -> int:
    """Columns of a Result's CSV file: one per scalar, joint or task axis of each array."""
    n, m = exp.robot.dof, exp.task.dimension
    joint = {"q", "qd", "tau_cmd", "tau", "voltage", "current", "saturation"}
    return sum(1 if k in ("t", "lyapunov") else n if k in joint else m for k in ARRAYS)


def peak_memory(exp: Experiment, with_checks: bool = True, csv: bool = False,
                design: bool = False, apart: bool | None = None) -> dict[str, int]:  # fmt: skip
    """Estimated peak resident memory of :func:`run` [bytes], by part, and the total.

    The main runs' records are kept until they are written; the checks keep only metrics,
    so on top of the main runs they need the records of the runs in flight at once (one per
    core, the longest first), and ``design``: those of the design check, which runs beside
    them. Writing a CSV file builds its table in memory. ``apart``: the Python checks (TSID's
    peer, and the design check with ``design``) run in processes of their own, each
    :data:`APART_MEMORY` more; None: where :func:`can_fork` holds, as :func:`run` decides.
    The total is over all the run's processes.
    """
    n, m = exp.robot.dof, exp.task.dimension
    samples = exp.settings.steps + 1
    main = len(exp.controllers) * record_bytes(samples, n, m)
    lengths = sorted(checks.run_lengths(exp, with_checks), reverse=True)[: checks.workers()]
    if with_checks and design:
        lengths += checks.design_run_lengths(exp)
    # each run in flight also reduces its records to metrics: a few (samples, m) temporaries
    in_flight = sum(record_bytes(k, n, m) + METRICS_TEMPORARIES * k * m * 8 for k in lengths)
    writing = 2 * samples * _columns(exp) * 8 if csv else 0  # the table and its text
    forked = can_fork() if apart is None else apart
    processes = APART_MEMORY * (1 + design) if with_checks and forked else 0
    total = BASE_MEMORY + main + max(in_flight, writing) + processes
    return {"base": BASE_MEMORY, "main_runs": main, "checks_in_flight": in_flight,
            "writing": writing, "checks_apart": processes, "total": total}  # fmt: skip


def disk_bytes(exp: Experiment, csv: bool = False) -> int:
    """Estimated size of the results folder [bytes]: npz (uncompressed), CSV, figures."""
    n, m = exp.robot.dof, exp.task.dimension
    samples = exp.settings.steps + 1
    per_run = record_bytes(samples, n, m)
    if csv:
        per_run += samples * _columns(exp) * CSV_BYTES_PER_VALUE
    return len(exp.controllers) * per_run + FIGURES_BYTES + PAGES_BYTES


def check_memory(exp: Experiment, with_checks: bool = True, csv: bool = False,
                 design: bool = False) -> None:  # fmt: skip
    """Refuse, before anything runs, a run whose estimated peak memory exceeds the budget."""
    est = peak_memory(exp, with_checks, csv, design)
    budget = exp.settings.memory_budget
    if est["total"] > budget:
        gb = {k: v / 1e9 for k, v in est.items()}
        raise ConfigError(
            f"the run needs about {gb['total']:.3g} GB of memory (main runs "
            f"{gb['main_runs']:.3g} GB, checks in flight {gb['checks_in_flight']:.3g} GB, "
            f"writing {gb['writing']:.3g} GB, checks in processes of their own "
            f"{gb['checks_apart']:.3g} GB, base {gb['base']:.3g} GB), more than the budget "
            f"of {budget / 1e9:.3g} GB (simulation.max_memory_gb); shorten "
            "simulation.horizon, lengthen simulation.control_period, pass --no-checks, or "
            "raise the budget"
        )


def write_pages(exp: Experiment, results: dict[str, Result], text: str, folder: Path,
                name: str = "report") -> None:  # fmt: skip
    """``name``.html of the Markdown ``text`` into ``folder``, with the runs' replay.

    replay.html of ``results`` is written beside it and embedded, where the replay's extra
    (meshcat) is installed.
    """
    from varigain.output import html_report, replay

    page = None
    if replay.available() and results:
        contact = exp.plant.contact if exp.plant.contact.enabled else None
        scene = replay.Scene(exp.plant.robot, results, contact, f"varigain: {exp.name}",
                             exp.task.axes)  # fmt: skip
        page = replay.page(scene)
        files.create(folder / "replay.html", page)
    else:
        text += ("\n(No 3-D replay: it needs the view extra, pip install 'varigain[view]'.)\n"
                 if results else "")  # fmt: skip
    files.create(folder / f"{name}.html",
                 html_report.page(text, folder, f"varigain: {exp.name}", page))  # fmt: skip


def save_results(results: dict[str, Result], folder: Path, csv: bool) -> None:
    """Each run as ``NAME.npz`` in ``folder``, and as ``NAME.csv`` too when ``csv``."""
    for name, res in results.items():
        with files.open_new(folder / f"{name}.npz") as fh:
            res.save(fh)
        if csv:
            with files.open_new(folder / f"{name}.csv") as fh:
                res.to_csv(fh)


def simulate_main(exp: Experiment, c: Controller) -> Result:
    """One of the scenario's main runs, on the plant ``plant.engine`` names."""
    if exp.engine == "mujoco":
        return simulate_mujoco(exp.plant, c, exp.trajectory, exp.q0, exp.settings, exp.mjcf)
    return simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)


def run(
    exp: Experiment,
    out: str | Path,
    force: bool = False,
    csv: bool = False,
    progress: Progress = print,
    command: str = "",
    checks_on: bool = True,
    source: str = "",
    design_check: Check | None = None,
    animate: bool = False,
) -> Outcome:
    """Simulate every controller and the checks, and write the results folder ``out``.

    ``design_check``: one more check (the paper's a_max against one designed from the drives,
    :func:`varigain.app.auto_design.designed_check`, which lies above this module); what it
    returns joins ``exp.designs`` for the report. ``animate``: also ``animation.gif``.

    Raises:
        ConfigError: the estimated memory exceeds the budget.
        OutputError: ``out`` cannot be claimed or written (:func:`varigain.output.folders.claim`).
        SimulationError: a main run stopped at a guard; nothing is written.
    """
    check_memory(exp, checks_on, csv, design_check is not None)
    start = time.perf_counter()
    with folders.claim(out, force, disk_bytes(exp, csv)) as claim, ExitStack() as later:
        rate = 1 / exp.settings.control_period
        progress(f"scenario {exp.name}: {len(exp.controllers)} controller(s), "
                 f"{exp.settings.horizon:g} s at {rate:g} Hz")  # fmt: skip
        failed: dict[str, str] = {}

        def attempt(name: str, check: Check) -> Any:
            try:
                return check(exp, progress)
            except Exception as exc:  # a check that cannot be made must not cost the results
                why = failure(exc)
                failed[name] = why
                progress(f"  the {name} check failed: {why}")
                return {}

        def alongside(name: str, check: Check) -> Callable[[], Any]:
            """Start a check that is Python through and through; returns the wait for it.

            In a forked process where that is safe (:func:`can_fork`), so that it runs on a
            core of its own and never holds the GIL against the run's other Python; else in
            a thread. Either way a failure is the check's, as :func:`attempt` records it.
            """
            if not can_fork():
                return beside(partial(attempt, name, check))
            job = apart(check, exp, progress)
            later.callback(job.stop)  # a failed run does not leave it running
            return partial(attempt, name, lambda *_: job.result())

        # TSID's peer, apart from the start, runs on the second core while the loop compiles
        peers_job = alongside("peers", checks.peers_check) if checks_on and can_fork() else None
        results: dict[str, Result] = {}
        for c in exp.controllers:
            # one at a time, so that the real-time factor of metrics.json is not shared cores
            # (TSID's peer, apart, runs on another)
            progress(f"  simulating {c.name} ...")
            results[c.name] = simulate_main(exp, c)
            progress(f"  {c.name}: {results[c.name].real_time_factor:,.0f}x real time")
        summary: dict[str, Any] = {
            "scenario": exp.name,
            "controllers": {
                c.name: exp.summary(results[c.name], c)
                for c in exp.controllers
                if c.name in results
            },
        }
        # the design's certificate and TSID's peer (where it has not started yet) beside the
        # other checks, which run in the compiled loop without the GIL
        if checks_on and peers_job is None:
            peers_job = alongside("peers", checks.peers_check)
        design_job = (alongside("design", design_check)
                      if checks_on and design_check is not None else None)  # fmt: skip
        sweep = attempt("sweep", checks.coulomb_sweep) if exp.sweep_scales else {}
        plants = attempt("built-in plant", checks.plants_check) if exp.engine == "mujoco" else {}
        exact = attempt("exact-model", checks.exact_model_check) if checks_on else {}
        pressing = attempt("plane-above-path", checks.pressing_check) if checks_on else {}
        raised = attempt("raised-gains", checks.raised_gains_check) if checks_on else {}
        base = summary["controllers"]
        smoothing = (attempt("friction-smoothing", partial(checks.smoothing_check, baseline=base))
                     if checks_on else {})  # fmt: skip
        sensitivity = (attempt("sensitivity", partial(checks.sensitivity_check, baseline=base))
                       if checks_on else {})  # fmt: skip
        progress("  writing figures and report ...")
        try:
            # the figures and the runs' files need the runs alone: written while the design
            # check and TSID's peer may still run in their processes (a cold run's design
            # check ends seconds after the other checks)
            figs = figures.draw(exp, results, sweep, claim.tmp, animate)
            save_results(results, claim.tmp, csv)
            files.create(claim.tmp / "metrics.json", folders.strict_json(summary))
            # what the report shows: the scenario, and the designs the design check made
            designed = design_job() if design_job is not None else {}
            shown = replace(exp, designs={**exp.designs, **designed}) if designed else exp
            peers = peers_job() if peers_job is not None else {}
            found = report.Checks(sweep, exact, pressing, raised, smoothing, sensitivity, failed,
                                  plants, peers)  # fmt: skip
            files.create(claim.tmp / "checks.json", folders.strict_json({
                "sweep": sweep, "exact_model": exact, "plane_above_path": pressing,
                "raised_gains": raised, "friction_smoothing": smoothing,
                "sensitivity": sensitivity, "plants": plants, "peers": peers,
                "failed_checks": failed}))  # fmt: skip
            text = report.render(shown, summary, found, figs, command, source=source)
            files.create(claim.tmp / "report.md", text)
            write_pages(shown, results, text, claim.tmp)
            final = claim.commit({"varigain": __version__, "scenario": exp.name,
                                  "source": source, "command": command})  # fmt: skip
        except OSError as exc:
            where = exc.filename or claim.tmp
            raise OutputError(f"cannot write the results to {claim.out}: "
                              f"{exc.strerror or exc} ({where})") from None  # fmt: skip
    wall = time.perf_counter() - start
    progress(f"results in {final} ({wall:.1f} s)")
    return Outcome(results, summary, found, final, wall, claim.note, claim.elsewhere)
