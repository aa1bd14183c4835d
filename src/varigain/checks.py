"""The checks beside the main runs: friction sweep, exact model, raised gains, pressed plane.

Every check runs its simulations on all cores and keeps only their metrics: each job turns its
Result into a small dict before it returns, so a sweep never holds its runs' records (memory
stays that of the runs in flight, see :func:`varigain.runner.peak_memory`). A run that a guard
stops is a finding, recorded with its message (``failed``) and reported; a check that cannot
be computed at all raises, and the runner records that check as failed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from varigain import metrics
from varigain.control.gains import CONSTANT, SATURATING, constant_gains
from varigain.errors import SimulationError
from varigain.result import Result
from varigain.scenario import Experiment
from varigain.simulate import Controller, Plant, Settings, simulate

Progress = Callable[[str], None]
#: The exact-model check simulates at most this long [s]: its claim (the residual of the
#: zero-order hold, and V never rising) is settled well within the paper's 20 s, and at a
#: tenth of the control period a longer run would cost ten times the main run's memory.
EXACT_HORIZON = 20.0
#: The plane-above-path check lifts the plane by this much [m].
PRESSING_OFFSET = 0.003


def parallel(jobs: Sequence[Callable[[], dict[str, Any]]]) -> list[dict[str, Any]]:
    """Run independent jobs on every core (the compiled loop releases the GIL).

    A job that a guard stops returns ``{"failed": message}`` in its place, so one failed run
    does not hide the rest. On an interrupt the jobs not yet started are cancelled.
    """

    def guarded(job: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        try:
            return job()
        except SimulationError as exc:
            return {"failed": str(exc)}

    pool = ThreadPoolExecutor(max_workers=os.cpu_count() or 1)
    try:
        return list(pool.map(guarded, jobs))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def workers() -> int:
    """How many runs :func:`parallel` keeps in flight at once."""
    return os.cpu_count() or 1


def _run(
    exp: Experiment,
    plant: Plant,
    c: Controller,
    settings: Settings,
    keep: Callable[[Result], dict[str, Any]],
) -> dict[str, Any]:
    """One simulation, reduced to its metrics by ``keep`` before the records are dropped."""
    return keep(simulate(plant, c, exp.trajectory, exp.q0, settings))


def _steady(exp: Experiment) -> Callable[[Result], dict[str, Any]]:
    return lambda res: metrics.summary(res, exp.steady_start, exp.settling_band)


def coulomb_sweep(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Steady RMS error and saturated fraction of every controller at each Coulomb scale."""
    m = len(exp.robot.task_axes)
    jobs = []
    for scale in exp.sweep_scales:
        plant = replace(exp.plant, friction=replace(exp.plant.friction, coulomb_scale=scale))
        for c in exp.controllers:
            jobs.append(partial(_run, exp, plant, c, exp.settings, _steady(exp)))
    rows: dict[str, dict[str, list[Any]]] = {
        c.name: {"steady_rms_error_m": [], "saturated_fraction": [], "failed": []}
        for c in exp.controllers
    }
    outcomes = iter(parallel(jobs))
    for _ in exp.sweep_scales:
        for c in exp.controllers:
            s = next(outcomes)
            row = rows[c.name]
            row["steady_rms_error_m"].append(s.get("steady_rms_error_m", [float("nan")] * m))
            row["saturated_fraction"].append(s.get("saturated_fraction", float("nan")))
            row["failed"].append(s.get("failed", ""))
    progress(f"  sweep of coulomb_scale over {len(exp.sweep_scales)} values done")
    return {"coulomb_scales": list(exp.sweep_scales), "controllers": rows}


def _exact_row(dt: float, res: Result) -> dict[str, Any]:
    tail = res.t >= res.t[-1] - 1.0
    return {
        "control_period_s": dt,
        "final_error_m": float(np.abs(res.error[tail]).max()),
        "max_lyapunov_increase": metrics.lyapunov_increase(res),
        "lyapunov_start": float(res.lyapunov[0]),
        "lyapunov_end": float(res.lyapunov[-1]),
    }


def exact_model_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Proposition 1 with the model exact (no friction, no drive limits).

    Runs each controller at the scenario's control period and at a tenth of it, over the first
    :data:`EXACT_HORIZON` seconds at most: the residual error of the zero-order hold shrinks
    with dt (the order is fitted from the two), and the Lyapunov function of eq. (15) rises
    between samples by amounts that shrink with dt too.
    """
    plant = replace(
        exp.plant,
        friction=replace(exp.plant.friction, coulomb_scale=0.0, viscous_scale=0.0),
        drive_limits=False,
    )
    base = exp.settings.control_period
    horizon = min(exp.settings.horizon, EXACT_HORIZON)
    periods = [base, base / 10.0]
    jobs = [
        partial(_run, exp, plant, c,
                replace(exp.settings, control_period=dt, horizon=horizon),
                partial(_exact_row, dt))
        for c in exp.controllers
        for dt in periods
    ]  # fmt: skip
    outcomes = iter(parallel(jobs))
    out: dict[str, Any] = {}
    for c in exp.controllers:
        rows = [next(outcomes) for _ in periods]
        failed = [r["failed"] for r in rows if "failed" in r]
        if failed:
            # with the model exact no guard should fire: the check cannot be made
            raise SimulationError(f"exact model, {failed[0]}")
        e = [r["final_error_m"] for r in rows]
        entry: dict[str, Any] = {"horizon_s": horizon, "runs": rows}
        if min(e) > 0:
            entry["error_order_in_dt"] = float(np.polyfit(np.log(periods), np.log(e), 1)[0])
        else:
            entry["error_order_in_dt"] = float("nan")
            entry["error_order_note"] = "a final error is exactly zero: no order to fit"
        out[c.name] = entry
    progress("  exact-model check done")
    return out


def raised_gains_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Each constant-gain controller with its k_p raised to the variable law's k_p.

    The paper's claim 1: a constant-gain PD cannot simply raise its gains, because higher
    gains saturate the actuators.
    """
    target = next((c.gains.params[0] for c in exp.controllers if c.gains.kind == SATURATING), None)
    jobs, names = [], []
    for c in exp.controllers:
        if c.gains.kind != CONSTANT:
            continue
        kp = target if target is not None else 4.0 * c.gains.params[0]
        raised = replace(c, gains=constant_gains(kp), name=f"{c.name} (k_p raised)")
        jobs.append(partial(_run, exp, exp.plant, raised, exp.settings, _steady(exp)))
        names.append((c.name, kp))
    out: dict[str, Any] = {}
    for (name, kp), s in zip(names, parallel(jobs), strict=True):
        row: dict[str, Any] = {"kp": list(map(float, kp))}
        if "failed" in s:
            row["failed"] = s["failed"]
        else:
            row["saturated_fraction"] = s["saturated_fraction"]
            row["steady_rms_error_m"] = s["steady_rms_error_m"]
        out[name] = row
    if out:
        progress("  raised-gains check done")
    return out


def _pressing_row(exp: Experiment, res: Result) -> dict[str, Any]:
    s = metrics.summary(res, exp.steady_start, exp.settling_band)
    sat = res.saturated.any(axis=1)
    return {
        "saturated_fraction": s["saturated_fraction"],
        "first_saturation_s": float(res.t[sat][0]) if sat.any() else None,
        "peak_force_N": float(np.linalg.norm(res.force, axis=1).max()),
        "steady_force_mean_N": s["contact_force_mean_N"],
        "peak_xdd_adj_m_s2": float(np.abs(res.xdd_ref - res.xdd_des).max()),
    }


def pressing_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """The plane :data:`PRESSING_OFFSET` above the path: the tool presses into it from t = 0."""
    if not exp.plant.contact.enabled:
        return {}
    contact = replace(exp.plant.contact, height=exp.plant.contact.height + PRESSING_OFFSET)
    plant = replace(exp.plant, contact=contact)
    jobs = [partial(_run, exp, plant, c, exp.settings, partial(_pressing_row, exp))
            for c in exp.controllers]  # fmt: skip
    out: dict[str, Any] = {"offset_m": PRESSING_OFFSET}
    for c, row in zip(exp.controllers, parallel(jobs), strict=True):
        out[c.name] = row
    progress("  plane-above-path check done")
    return out


def run_lengths(exp: Experiment, checks: bool) -> list[int]:
    """Samples of every auxiliary run the checks make (for the memory estimate)."""
    s = exp.settings
    lengths = [s.steps + 1] * (len(exp.sweep_scales) * len(exp.controllers))
    if checks:
        exact = int(round(min(s.horizon, EXACT_HORIZON) / (s.control_period / 10.0))) + 1
        lengths += [exact] * (2 * len(exp.controllers))
        lengths += [s.steps + 1] * (2 * len(exp.controllers))  # raised gains, pressing
    return lengths
