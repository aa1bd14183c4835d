"""The checks beside the main runs: friction sweep, exact model, raised gains, pressed plane.

Every check runs its simulations on all cores and keeps only their metrics: a job that needs
only the summary streams its run window by window (:func:`varigain.sim.simulate.windows`), and the
others turn their Result into a small dict before they return, so no check holds a run's
records beyond the runs in flight (:func:`varigain.app.runner.peak_memory`). A run that a guard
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

from varigain.analysis import metrics
from varigain.control.controller import Controller
from varigain.control.gains import (
    CONSTANT,
    SATURATING,
    SaturatingGains,
    constant_gains,
    eq11_bound,
    saturating_gains,
)
from varigain.errors import ConfigError, SimulationError
from varigain.plant.plant import Plant
from varigain.scenario import Experiment
from varigain.sim.result import Result
from varigain.sim.settings import Settings
from varigain.sim.simulate import WINDOW, simulate
from varigain.sweep.evaluate import in_threads, peer_summary, run_peer, streamed
from varigain.sweep.points import combine

Progress = Callable[[str], None]
#: The exact-model check simulates at most this long [s]: its claim (the residual of the
#: zero-order hold, and V never rising) is settled well within the paper's 20 s, and at a
#: tenth of the control period a longer run would cost ten times the main run's memory.
EXACT_HORIZON = 20.0
#: The plane-above-path check lifts the plane by this much [m].
PRESSING_OFFSET = 0.003
#: ... and runs each controller again with |xdd_a| bounded by this [m/s^2] on every axis: a
#: third of the paper's smallest margin a_max - xdd_0 (1.27 m/s^2 on x), so that the gains keep
#: most of it (docs/modelling.md §2).
PRESSING_BOUND = 0.4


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


def coulomb_sweep(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Steady RMS error and saturated fraction of every controller at each Coulomb scale.

    The points of ``varigain sweep`` over ``plant.friction.coulomb_scale``
    (:func:`varigain.sweep.points.combine`), run on this process's threads.
    """
    m = exp.task.dimension
    names = [c.name for c in exp.controllers]
    axis = [("plant.friction.coulomb_scale", list(exp.sweep_scales))]
    # not validated apart: evaluate() builds each point anyway and reports one that does not
    points = combine(exp.source, axis, [], names, validate=False)
    rows: dict[str, dict[str, list[Any]]] = {
        c: {"steady_rms_error_m": [], "saturated_fraction": [], "failed": []} for c in names
    }
    for p, outcome in zip(points, in_threads(exp.source, points), strict=True):
        row = rows[p.controller]
        s = outcome.get("summary", {})
        failed = p.invalid or outcome.get("error", "")
        row["steady_rms_error_m"].append(s.get("steady_rms_error_m", [float("nan")] * m))
        row["saturated_fraction"].append(s.get("saturated_fraction", float("nan")))
        row["failed"].append(failed)
    progress(f"  sweep of coulomb_scale over {len(exp.sweep_scales)} values done "
             f"({', '.join(names)})")  # fmt: skip
    return {"coulomb_scales": list(exp.sweep_scales), "controllers": rows}


#: The exact-model check's periods, as multiples of the scenario's control period.
EXACT_PERIODS = (2.0, 1.0, 0.5, 0.1)
#: Pass band of the fitted order of the zero-order-hold residual in dt (first order expected).
ORDER_BAND = (0.9, 1.1)
#: V's sampling floor: the largest V over the last second of the run (the residual of the
#: zero-order hold, O(dt^2)); "above the floor" means above FLOOR_FACTOR times it.
FLOOR_FACTOR = 10.0
#: Largest rise of V between samples, relative to V(0), accepted at the scenario's period.
LYAPUNOV_TOLERANCE = 1e-6
#: The largest rise must shrink at least at this order in dt (a sampling artefact vanishes).
LYAPUNOV_MIN_ORDER = 2.0


def _exact_row(dt: float, res: Result) -> dict[str, Any]:
    tail = res.t >= res.t[-1] - 1.0
    V = res.lyapunov
    rise = metrics.lyapunov_rises(res)  # for the drives law, beyond what k_max's rise allows
    floor = float(V[tail].max())
    up = np.flatnonzero(rise > 0)
    above = up[V[up] > FLOOR_FACTOR * floor]
    at = up[V[up] <= FLOOR_FACTOR * floor]
    return {
        "control_period_s": dt,
        "final_error_m": float(np.abs(res.error[tail]).max()),
        "max_lyapunov_increase": metrics.lyapunov_increase(res),
        "lyapunov_start": float(V[0]),
        "lyapunov_end": float(V[-1]),
        "lyapunov_floor": floor,
        "rises_above_floor": int(above.size),
        "rises_above_floor_at_s": [float(res.t[k]) for k in above[:5]],
        "max_rise_above_floor": float(rise[above].max()) if above.size else 0.0,
        "max_rise_at_floor_over_floor": float(rise[at].max() / floor) if at.size else 0.0,
    }


def _order(periods: list[float], values: list[float]) -> float:
    """Fitted slope of log(values) against log(periods); NaN when a value is not positive."""
    if min(values) <= 0:
        return float("nan")
    return float(np.polyfit(np.log(periods), np.log(values), 1)[0])


def exact_model_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Proposition 1, model exact (no friction, drive limits or mismatch), with verdicts.

    Runs each controller at :data:`EXACT_PERIODS` times the scenario's control period, over the
    first :data:`EXACT_HORIZON` seconds at most, and states two things as measured:

    * the residual error of the zero-order hold (the largest |x~| over the last second) is of
      first order in dt: the fitted order lies in :data:`ORDER_BAND`;
    * V of eq. (15) rises between samples only as a sampling artefact: its largest rise is
      below :data:`LYAPUNOV_TOLERANCE` V(0) at the scenario's period and shrinks at least as
      dt^:data:`LYAPUNOV_MIN_ORDER` (a fitted order, or every period's rise below the
      envelope LYAPUNOV_TOLERANCE V(0) (dt / dt_0)^2). For the drives law the rise is the one
      beyond what k_max's own rise allows (:func:`varigain.analysis.metrics.lyapunov_increase`).
      The report also says where V rises: how often above its floor (and when), and by how
      much at the floor, relative to it.
    """
    plant = replace(
        exp.plant,
        robot=replace(exp.robot, drives=exp.plant.robot.drives),  # no mismatch either
        friction=replace(exp.plant.friction, coulomb_scale=0.0, viscous_scale=0.0),
        drive_limits=False,
    )
    base = exp.settings.control_period
    horizon = min(exp.settings.horizon, EXACT_HORIZON)
    periods = [f * base for f in EXACT_PERIODS]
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
        order = _order(periods, [r["final_error_m"] for r in rows])
        rises = [r["max_lyapunov_increase"] for r in rows]
        at_base = rises[EXACT_PERIODS.index(1.0)] / rows[0]["lyapunov_start"]
        rise_order = _order(periods, rises) if min(rises) > 0 else float("inf")
        # the envelope: at most the tolerance at the scenario's period, and below it scaled by
        # (dt / dt_0)^2 at every other one. A fitted order alone would judge rises at rounding
        # level (all far below the envelope) by their noise.
        inside = bool(all(
            r <= LYAPUNOV_TOLERANCE * rows[0]["lyapunov_start"] * (p / base) ** 2
            for r, p in zip(rises, periods, strict=True)))  # fmt: skip
        entry: dict[str, Any] = {
            "horizon_s": horizon,
            "runs": rows,
            "error_order_in_dt": order,
            "error_order_band": list(ORDER_BAND),
            "error_order_ok": bool(ORDER_BAND[0] <= order <= ORDER_BAND[1]),
            "lyapunov_rise_over_v0": at_base,
            "lyapunov_rise_order_in_dt": rise_order,
            "lyapunov_tolerance": LYAPUNOV_TOLERANCE,
            "lyapunov_envelope_ok": inside,
            "lyapunov_ok": bool(
                at_base <= LYAPUNOV_TOLERANCE and (rise_order >= LYAPUNOV_MIN_ORDER or inside)
            ),  # fmt: skip
        }
        if np.isnan(order):
            entry["error_order_note"] = "a final error is exactly zero: no order to fit"
        if np.isinf(rise_order):
            entry["lyapunov_rise_order_note"] = "V never rises at some period"
        out[c.name] = entry
    progress("  exact-model check done")
    return out


#: Friction smoothing scales of the convergence table [rad/s], besides the scenario's own and
#: a tenth of it; the default has converged when its steady RMS errors differ from those at a
#: tenth of its scale by at most SMOOTHING_TOLERANCE (relative) on every axis.
SMOOTHING_SCALES = (1e-2, 1e-3, 1e-4)
SMOOTHING_TOLERANCE = 0.10


#: What the smoothing and sensitivity tables keep of each run.
_RMS = ("steady_rms_error_m", "saturated_fraction")


def _baseline_row(metrics_of: dict[str, Any]) -> dict[str, Any]:
    return {k: metrics_of[k] for k in _RMS}


def smoothing_check(
    exp: Experiment, progress: Progress, baseline: dict[str, Any]
) -> dict[str, Any]:
    """The main metrics against the friction's smoothing scale: has the default converged?

    ``baseline`` is the main runs' metrics by controller: the row of the scenario's own scale.
    """
    if exp.plant.friction.coulomb_scale == 0:
        return {}
    own = exp.plant.friction.velocity_scale
    scales = sorted({*SMOOTHING_SCALES, own, own / 10.0}, reverse=True)
    others = [v for v in scales if v != own]
    plants = {v: replace(exp.plant, friction=replace(exp.plant.friction, velocity_scale=v))
              for v in others}  # fmt: skip
    settings = {own: exp.settings, **{v: exp.settings_for(p) for v, p in plants.items()}}
    jobs = [
        partial(streamed, exp, plants[v], c, settings[v], _RMS)
        for v in others
        for c in exp.controllers
    ]
    outcomes = iter(parallel(jobs))
    rows: dict[str, list[dict[str, Any]]] = {c.name: [] for c in exp.controllers}
    for v in scales:
        for c in exp.controllers:
            rows[c.name].append(_baseline_row(baseline[c.name]) if v == own else next(outcomes))
    substeps = [settings[v].plant_substeps for v in scales]
    out: dict[str, Any] = {"scales": scales, "default": own, "tolerance": SMOOTHING_TOLERANCE,
                           "substeps": substeps, "controllers": rows}  # fmt: skip
    i, j = scales.index(own), scales.index(own / 10.0)
    changes: dict[str, float] = {}
    for name, r in rows.items():
        if "failed" in r[i] or "failed" in r[j]:
            changes[name] = float("nan")
            continue
        a, b = np.array(r[i]["steady_rms_error_m"]), np.array(r[j]["steady_rms_error_m"])
        changes[name] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-15)))
    # one law's verdict each: a law whose error is a few micrometres of stick-slip may not
    # have converged where the paper's laws have (the drives law at v_s = 1e-4)
    out["change_by_controller"] = changes
    out["converged_by_controller"] = {
        n: bool(c <= SMOOTHING_TOLERANCE) for n, c in changes.items()
    }
    failed = any(np.isnan(c) for c in changes.values())  # a failed run: no change to give
    out["change_to_a_tenth"] = float("nan") if failed else max(changes.values(), default=0.0)
    out["converged"] = all(out["converged_by_controller"].values())
    progress("  friction-smoothing convergence done")
    return out


def sensitivity_check(
    exp: Experiment, progress: Progress, baseline: dict[str, Any]
) -> dict[str, Any]:
    """How much each modelling choice moves the steady RMS error: one run per alternative.

    ``baseline`` is the main runs' metrics by controller (the scenario's own choices).
    """
    fr = exp.plant.friction
    variants: list[tuple[str, str, Plant, Callable[[Controller], Controller | None]]] = []
    # each alternative: its label, what it changes, the plant, and the controller it runs
    same: Callable[[Controller], Controller | None] = lambda c: c  # noqa: E731
    if fr.coulomb_scale > 0:
        for label, f in (
            ("friction smoothing v_s = 1e-2 rad/s (the first default)",
             replace(fr, velocity_scale=1e-2)),
            ("friction direction by the joint (Robotics Toolbox)",
             replace(fr, direction="joint" if fr.direction == "motor" else "motor")),
            (f"coulomb_scale {fr.coulomb_scale * 2 / 3:g} (2/3 of it)",
             replace(fr, coulomb_scale=fr.coulomb_scale * 2 / 3)),
            (f"coulomb_scale {fr.coulomb_scale * 5 / 3:g} (5/3 of it)",
             replace(fr, coulomb_scale=fr.coulomb_scale * 5 / 3)),
        ):  # fmt: skip
            variants.append((label, "plant", replace(exp.plant, friction=f), same))

    def fixed_v0(c: Controller) -> Controller | None:
        g = c.gains
        if not isinstance(g, SaturatingGains) or c.room is not None:  # the drives law: its v_0
            return None
        return replace(c, gains=saturating_gains(g.kp, g.kmax, g.shape, 1.0))

    variants.append(("v_0 = 1 m/s (the first reading of eq. 10)", "controller", exp.plant,
                     fixed_v0))  # fmt: skip
    jobs, keys = [], []
    for label, _, plant, change in variants:
        for c in exp.controllers:
            alt = change(c)
            if alt is not None:
                jobs.append(partial(streamed, exp, plant, alt, exp.settings_for(plant), _RMS))
                keys.append((label, c.name))
    table: dict[str, dict[str, Any]] = {
        "as run": {name: _baseline_row(m) for name, m in baseline.items()}
    }
    for (label, name), row in zip(keys, parallel(jobs), strict=True):
        table.setdefault(label, {})[name] = row
    progress("  sensitivity of the modelling choices done")
    return {"choices": table}


def raised_gains_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Each constant-gain controller with its k_p raised to the variable law's k_p.

    The paper's claim 1: a constant-gain PD cannot simply raise its gains, because higher
    gains saturate the actuators.
    """
    target = next((c.gains.kp for c in exp.controllers if c.gains.kind == SATURATING), None)
    jobs, names = [], []
    for c in exp.controllers:
        if c.gains.kind != CONSTANT:
            continue
        kp = target if target is not None else 4.0 * c.gains.kp
        raised = replace(c, gains=constant_gains(kp), name=f"{c.name} (k_p raised)")
        jobs.append(partial(streamed, exp, exp.plant, raised, exp.settings))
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


def _pressing_row(exp: Experiment, c: Controller, res: Result) -> dict[str, Any]:
    s = exp.summary(res, c)
    sat = res.saturated.any(axis=1)
    row = {
        "saturated_fraction": s["saturated_fraction"],
        "first_saturation_s": float(res.t[sat][0]) if sat.any() else None,
        "peak_force_N": float(np.linalg.norm(res.force, axis=1).max()),
        "steady_force_mean_N": s["contact_force_mean_N"],
        "peak_xdd_adj_m_s2": float(np.abs(res.xdd_ref - res.xdd_des).max()),
        "peak_accel_cmd_m_s2": [float(v) for v in np.abs(res.accel_cmd).max(axis=0)],
        "steady_rms_error_m": s["steady_rms_error_m"],
    }
    feedback = eq11_bound(c.gains)
    if c.room is not None:  # the bound is the room at each sample, not a constant a_max
        row["room_negative_samples"] = s["drives_law"]["room_negative_samples"]
    elif feedback is not None:  # what eq. (11) promises: |a| <= xdd_0 + k_max + 2 sqrt(k_max)
        row["accel_bound_m_s2"] = [float(v) for v in exp.xdd0 + feedback]
        row["xdd0_is_a_bound"] = c.impedance.max_acceleration is not None
    return row


def pressing_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """The plane :data:`PRESSING_OFFSET` above the path: the tool presses into it from t = 0.

    Each controller runs as the scenario has it and with the impedance filter's acceleration
    bounded by :data:`PRESSING_BOUND` (``impedance.max_acceleration``; k_max from eq. (11) with
    that bound in xdd_0), unless the scenario bounds it already.
    """
    if not exp.plant.contact.enabled:
        return {}
    height = exp.plant.contact.height + PRESSING_OFFSET
    cases: dict[str, Experiment | None] = {"as run": exp}
    if exp.controllers and exp.controllers[0].impedance.max_acceleration is None:
        bounded = [f"impedance.max_acceleration={PRESSING_BOUND}"]
        try:
            cases[f"ẍ_a bounded to {PRESSING_BOUND:g} m/s²"] = exp.with_overrides(
                bounded, only=[c.name for c in exp.controllers]
            )
        except ConfigError as exc:  # the bound leaves eq. (11) no root: a finding
            cases[f"ẍ_a bounded to {PRESSING_BOUND:g} m/s²"] = None
            progress(f"  plane-above-path: no bounded case ({exc})")
    jobs, keys = [], []
    for label, case in cases.items():
        if case is None:
            continue
        plant = replace(case.plant, contact=replace(case.plant.contact, height=height))
        for c in case.controllers:
            jobs.append(partial(_run, case, plant, c, case.settings,
                                partial(_pressing_row, case, c)))  # fmt: skip
            keys.append((label, c.name))
    runs: dict[str, dict[str, Any]] = {label: {} for label, case in cases.items() if case}
    for (label, name), row in zip(keys, parallel(jobs), strict=True):
        runs[label][name] = row
    progress("  plane-above-path check done")
    return {"offset_m": PRESSING_OFFSET, "bound_m_s2": PRESSING_BOUND, "runs": runs}


#: The metrics the report sets side by side for the two plants (plant.engine = "mujoco").
PLANT_METRICS = ("steady_rms_error_m", "saturated_fraction", "normal_force_error_rms_N",
                 "steady_rms_path_error_m", "peak_force_N", "contact_losses")  # fmt: skip


def plants_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """With ``plant.engine = "mujoco"``: every controller on the built-in plant as well.

    The built-in plant runs on the robot MuJoCo runs: the balanced copy
    (:func:`varigain.sim.mujoco_plant.balanced`) when varigain built the MJCF, the robot as given
    when the scenario brings its own file. Returns per controller the built-in plant's
    :data:`PLANT_METRICS` (or ``failed``), and which robot they ran on.
    """
    from varigain.sim.mujoco_plant import balanced

    robot, changed = (exp.plant.robot, False) if exp.mjcf else balanced(exp.plant.robot)
    plant = replace(exp.plant, robot=robot)

    def keep(c: Controller, res: Result) -> dict[str, Any]:
        s = exp.summary(res, c)
        return {k: s[k] for k in PLANT_METRICS if k in s} | {"real_time_factor": s.get(
            "real_time_factor", res.real_time_factor)}  # fmt: skip

    jobs = [partial(_run, exp, plant, c, exp.settings, partial(keep, c)) for c in exp.controllers]
    rows = dict(zip((c.name for c in exp.controllers), parallel(jobs), strict=True))
    progress("  the built-in plant, beside MuJoCo's, done")
    return {"balanced": changed, "own_model": exp.mjcf is not None, "builtin": rows}


def design_run_lengths(exp: Experiment) -> list[int]:
    """Samples of the runs the paper's design check keeps in flight beside the other checks.

    Its search and its designed law's run keep their records (one at a time); its Coulomb
    sweep streams, one window a core (:func:`varigain.app.auto_design.designed_check`).
    """
    s = exp.settings
    return [s.steps + 1] + [min(WINDOW, s.steps + 1)] * workers()


def run_lengths(exp: Experiment, checks: bool) -> list[int]:
    """Samples of every auxiliary run the checks make (for the memory estimate)."""
    s = exp.settings
    streamed = min(WINDOW, s.steps + 1)  # runs reduced window by window hold one window
    lengths = [streamed] * (len(exp.sweep_scales) * len(exp.controllers))
    if checks:
        for f in EXACT_PERIODS:
            exact = int(round(min(s.horizon, EXACT_HORIZON) / (f * s.control_period))) + 1
            lengths += [exact] * len(exp.controllers)
        lengths += [s.steps + 1] * (2 * len(exp.controllers))  # pressing: full records, twice
        # raised gains, smoothing (up to 4 other scales), sensitivity (5 variants): streamed
        lengths += [streamed] * (10 * len(exp.controllers))
    return lengths


def peers_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """The peers a user would pick instead, behind the same plant, drives and sensor.

    TSID's torque-bounded task-space QP (:func:`varigain.peers.tsid_qp.for_experiment`: the
    first saturating controller's k_p, the drives' windows at ``design.utilisation``), run as a
    sweep's ``tsid`` point is (:func:`varigain.sweep.evaluate.run_peer`). Where tsid is not
    installed the row says so; a scenario it does not apply to has no row.
    """
    from varigain.peers.tsid_qp import for_experiment, need_tsid

    try:
        peer = for_experiment(exp)
    except ConfigError:
        return {}
    row: dict[str, Any] = {"kp": list(map(float, peer.kp)), "utilisation": peer.utilisation}
    try:
        need_tsid()
        progress("  the TSID peer (a torque-bounded QP, in Python) ...")
        res = run_peer(exp, "tsid")
    except ConfigError as exc:  # not installed, or not working
        return {"tsid": {**row, "skipped": str(exc)}}
    except SimulationError as exc:
        return {"tsid": {**row, "failed": str(exc)}}
    s = peer_summary(exp, res)
    row.update({k: s[k] for k in ("steady_rms_error_m", "saturated_fraction", "peak_current_A",
                                  "simulation_wall_s", "real_time_factor")})  # fmt: skip
    progress("  the TSID peer done")
    return {"tsid": row}
