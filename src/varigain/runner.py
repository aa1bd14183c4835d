"""Run an experiment end to end: simulations, sweep, checks, figures, report, files.

Outputs go to a temporary folder beside the destination and are moved into place only when
everything has been written, so a failed or interrupted run never leaves a half-written
results folder, and an existing folder is replaced only with ``force``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from varigain import metrics, report
from varigain.control.gains import SATURATING
from varigain.errors import ConfigError, SimulationError
from varigain.result import Result
from varigain.scenario import Experiment
from varigain.simulate import simulate

Progress = Callable[[str], None]


def _parallel(jobs: list[partial[Result]]) -> list[Result | SimulationError]:
    """Run independent simulations on every core (the compiled loop releases the GIL).

    Each job's exception is returned in its place, so one failed run does not hide the rest.
    """

    def guarded(job: partial[Result]) -> Result | SimulationError:
        try:
            return job()
        except SimulationError as exc:
            return exc

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        return list(pool.map(guarded, jobs))


@dataclass(frozen=True)
class Outcome:
    """What a run produced (also written to disk)."""

    results: dict[str, Result]
    metrics: dict[str, Any]
    sweep: dict[str, Any]
    exact: dict[str, Any]
    pressing: dict[str, Any]
    out_dir: Path
    wall_s: float


def _steady(res: Result, exp: Experiment) -> dict[str, Any]:
    return metrics.summary(res, exp.steady_start, exp.settling_band)


def coulomb_sweep(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Steady RMS error and saturated fraction of every controller at each Coulomb scale."""
    rows: dict[str, dict[str, list[Any]]] = {
        c.name: {"steady_rms_error_m": [], "saturated_fraction": [], "failed": []}
        for c in exp.controllers
    }
    jobs = []
    for scale in exp.sweep_scales:
        plant = replace(exp.plant, friction=replace(exp.plant.friction, coulomb_scale=scale))
        for c in exp.controllers:
            jobs.append(partial(simulate, plant, c, exp.trajectory, exp.q0, exp.settings))
    outcomes = iter(_parallel(jobs))
    m = len(exp.robot.task_axes)
    for _ in exp.sweep_scales:
        for c in exp.controllers:
            res = next(outcomes)
            row = rows[c.name]
            if isinstance(res, SimulationError):
                row["steady_rms_error_m"].append([float("nan")] * m)
                row["saturated_fraction"].append(float("nan"))
                row["failed"].append(str(res))
            else:
                s = _steady(res, exp)
                row["steady_rms_error_m"].append(s["steady_rms_error_m"])
                row["saturated_fraction"].append(s["saturated_fraction"])
                row["failed"].append("")
    progress(f"  sweep of coulomb_scale over {len(exp.sweep_scales)} values done")
    return {"coulomb_scales": list(exp.sweep_scales), "controllers": rows}


def exact_model_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Proposition 1 with the model exact (no friction, no drive limits).

    Runs each controller at the scenario's control period and at a tenth of it: the residual
    error of the zero-order hold shrinks with dt (the order is fitted from the two), and the
    Lyapunov function of eq. (15) rises between samples by amounts that shrink with dt too.
    """
    plant = replace(
        exp.plant,
        friction=replace(exp.plant.friction, coulomb_scale=0.0, viscous_scale=0.0),
        drive_limits=False,
    )
    base = exp.settings.control_period
    periods = [base, base / 10.0]
    jobs = [
        partial(simulate, plant, c, exp.trajectory, exp.q0,
                replace(exp.settings, control_period=dt))
        for c in exp.controllers
        for dt in periods
    ]  # fmt: skip
    outcomes = iter(_parallel(jobs))
    out: dict[str, Any] = {}
    for c in exp.controllers:
        rows = []
        for dt in periods:
            res = next(outcomes)
            if isinstance(res, SimulationError):
                raise res
            tail = res.t >= res.t[-1] - 1.0
            rows.append(
                {
                    "control_period_s": dt,
                    "final_error_m": float(np.abs(res.error[tail]).max()),
                    "max_lyapunov_increase": metrics.lyapunov_increase(res),
                    "lyapunov_start": float(res.lyapunov[0]),
                    "lyapunov_end": float(res.lyapunov[-1]),
                }
            )
        e = [r["final_error_m"] for r in rows]
        order = float(np.polyfit(np.log(periods), np.log(e), 1)[0]) if min(e) > 0 else float("inf")
        out[c.name] = {"runs": rows, "error_order_in_dt": order}
    progress("  exact-model check done")
    return out


def raised_gains_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Each constant-gain controller with its k_p raised to the variable law's k_p.

    The paper's claim 1: a constant-gain PD cannot simply raise its gains, because higher
    gains saturate the actuators.
    """
    from varigain.control.gains import CONSTANT, constant_gains

    target = next((c.gains.params[0] for c in exp.controllers if c.gains.kind == SATURATING), None)
    out: dict[str, Any] = {}
    jobs, names = [], []
    for c in exp.controllers:
        if c.gains.kind != CONSTANT:
            continue
        kp = target if target is not None else 4.0 * c.gains.params[0]
        raised = replace(c, gains=constant_gains(kp), name=f"{c.name} (k_p raised)")
        jobs.append(partial(simulate, exp.plant, raised, exp.trajectory, exp.q0, exp.settings))
        names.append((c.name, kp))
    for (name, kp), res in zip(names, _parallel(jobs), strict=True):
        if isinstance(res, SimulationError):
            out[name] = {"kp": list(map(float, kp)), "failed": str(res)}
            continue
        s = _steady(res, exp)
        out[name] = {
            "kp": list(map(float, kp)),
            "saturated_fraction": s["saturated_fraction"],
            "steady_rms_error_m": s["steady_rms_error_m"],
        }
    if out:
        progress("  raised-gains check done")
    return out


def pressing_check(exp: Experiment, progress: Progress, offset: float = 0.003) -> dict[str, Any]:
    """The plane ``offset`` [m] above the path: the tool presses into it from t = 0."""
    if not exp.plant.contact.enabled:
        return {}
    contact = replace(exp.plant.contact, height=exp.plant.contact.height + offset)
    plant = replace(exp.plant, contact=contact)
    out: dict[str, Any] = {"offset_m": offset}
    jobs = [partial(simulate, plant, c, exp.trajectory, exp.q0, exp.settings)
            for c in exp.controllers]  # fmt: skip
    for c, res in zip(exp.controllers, _parallel(jobs), strict=True):
        if isinstance(res, SimulationError):
            out[c.name] = {"failed": str(res)}
            continue
        s = _steady(res, exp)
        sat = res.saturated.any(axis=1)
        out[c.name] = {
            "saturated_fraction": s["saturated_fraction"],
            "first_saturation_s": float(res.t[sat][0]) if sat.any() else None,
            "peak_force_N": float(np.linalg.norm(res.force, axis=1).max()),
            "steady_force_mean_N": s["contact_force_mean_N"],
            "peak_xdd_adj_m_s2": float(np.abs(res.xdd_ref - res.xdd_des).max()),
        }
    progress("  plane-above-path check done")
    return out


def run(
    exp: Experiment,
    out: Path,
    force: bool = False,
    csv: bool = False,
    progress: Progress = print,
    command: str = "",
    checks: bool = True,
) -> Outcome:
    """Simulate every controller, the sweep and the checks; write the results folder."""
    out = Path(out)
    if out.exists() and not force:
        raise ConfigError(f"output folder {out} exists; choose another --out or pass --force")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output path {out} exists and is not a folder")
    start = time.perf_counter()
    progress(f"scenario {exp.name}: {len(exp.controllers)} controller(s), "
             f"{exp.settings.horizon:g} s at {1 / exp.settings.control_period:g} Hz")  # fmt: skip
    results: dict[str, Result] = {}
    for c in exp.controllers:
        # one at a time, so that the real-time factor of metrics.json is not shared cores
        progress(f"  simulating {c.name} ...")
        results[c.name] = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
        progress(f"  {c.name}: {results[c.name].real_time_factor:,.0f}x real time")
    summary = {
        "scenario": exp.name,
        "controllers": {name: _steady(r, exp) for name, r in results.items()},
    }
    sweep = coulomb_sweep(exp, progress) if exp.sweep_scales else {}
    exact = exact_model_check(exp, progress) if checks else {}
    pressing = pressing_check(exp, progress) if checks else {}
    raised = raised_gains_check(exp, progress) if checks else {}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        progress("  writing figures and report ...")
        figures = _figures(exp, results, sweep, tmp)
        for name, res in results.items():
            res.save(tmp / f"{name}.npz")
            if csv:
                res.to_csv(tmp / f"{name}.csv")
        (tmp / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
        (tmp / "checks.json").write_text(
            json.dumps(
                {"sweep": sweep, "exact_model": exact, "plane_above_path": pressing}, indent=2
            )
            + "\n"  # fmt: skip
        )
        text = report.render(exp, summary, sweep, exact, pressing, raised, figures, command)
        (tmp / "report.md").write_text(text)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    wall = time.perf_counter() - start
    progress(f"results in {out} ({wall:.1f} s)")
    return Outcome(results, summary, sweep, exact, pressing, out, wall)


# figure jobs of the current run; forked workers inherit them instead of unpickling results
_FIGURE_JOBS: list[tuple[str, Callable[[], Any]]] = []


def _render(index: int) -> None:
    from varigain import plots

    path, make = _FIGURE_JOBS[index]
    plots.save(make(), path)


def _figures(
    exp: Experiment, results: dict[str, Result], sweep: dict[str, Any], folder: Path
) -> dict[str, str]:
    """Draw every figure; on Linux forked workers (one per core) share the drawing."""
    import multiprocessing

    from varigain import plots

    drives = exp.plant.robot.drives
    assert drives is not None
    figs: dict[str, str] = {}
    jobs: list[tuple[str, Callable[[], Any]]] = []

    def keep(key: str, filename: str, make: Callable[[], Any]) -> None:
        jobs.append((str(folder / filename), make))
        figs[key] = filename

    for name, res in results.items():
        c = next(c for c in exp.controllers if c.name == name)
        label = c.gains.label
        keep(f"errors/{name}", f"errors_{name}.png", partial(
            plots.errors_figure, res, f"Position errors, {label}", exp.steady_start))  # fmt: skip
        keep(f"voltages/{name}", f"voltages_{name}.png", partial(
            plots.joint_figure, res, "voltage", drives.voltage_limit, "V [V]",
            f"Armature voltages, {label}"))  # fmt: skip
        keep(f"currents/{name}", f"currents_{name}.png", partial(
            plots.joint_figure, res, "current", drives.current_limit, "i [A]",
            f"Armature currents, {label}"))  # fmt: skip
        if c.gains.kind == SATURATING:
            keep(f"kp/{name}", f"kp_{name}.png", partial(
                plots.gains_figure, res, list(c.gains.params[0]),
                f"Proportional gains K_p, {label}"))  # fmt: skip
    listed = list(results.values())
    keep("path", "path_xy.png",
         partial(plots.path_figure, listed, "End-effector path in the x-y plane"))  # fmt: skip
    keep("force", "contact_force.png", partial(plots.force_figure, listed, "Contact force"))
    if sweep:
        keep("sweep", "coulomb_sweep.png", partial(
            plots.sweep_figure, sweep["coulomb_scales"], sweep["controllers"],
            "Coulomb friction sweep"))  # fmt: skip
    _FIGURE_JOBS[:] = jobs
    plots.preload()  # once, before forking: each worker would otherwise import matplotlib
    try:
        workers = min(os.cpu_count() or 1, len(jobs))
        # fork shares the results with the workers for free; only Linux forks safely here
        if workers > 1 and sys.platform.startswith("linux"):
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                pool.map(_render, range(len(jobs)))
        else:
            for i in range(len(jobs)):
                _render(i)
    finally:
        _FIGURE_JOBS.clear()
    return figs
