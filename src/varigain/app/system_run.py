"""``varigain run`` for a system beyond arms: its runs, its checks, and a report with verdicts.

The claims are the paper's, restated for any system: the saturating gains bound the feedback
acceleration (eqs. 7-10), so that the inputs stay within limits a stiff constant PD exceeds,
while they track; and the loop's plant is the model as written (SciPy's integration of the
user's functions, period by period, within 1e-9).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from varigain import __version__
from varigain.analysis.metrics import settling_time
from varigain.app.runner import save_results
from varigain.control.gains import SATURATING, feedback_bound
from varigain.errors import OutputError
from varigain.output import files, folders, html_report, plots
from varigain.scenario.system import SystemExperiment
from varigain.sim.result import Result
from varigain.sim.simulate import record_bytes, simulate

#: How close the loop's plant must come to SciPy's integration of the model as written, per
#: control period, in the coordinates' units (the issue's bar for an independent check).
PLANT_TOLERANCE = 1e-9
#: Periods of the first run SciPy integrates (spread over the run): some 5 ms each.
SCIPY_PERIODS = 200


@dataclass(frozen=True)
class SystemOutcome:
    """What a system's run wrote: its results, metrics, checks and where they went."""

    results: dict[str, Result]
    summary: dict[str, Any]
    checks: dict[str, Any]
    folder: Path
    note: str
    elsewhere: bool


def run(exp: SystemExperiment, out: str | Path, force: bool = False, csv: bool = False,
        progress: Any = print, command: str = "", source: str = "",
        checks_on: bool = True) -> SystemOutcome:  # fmt: skip
    """Simulate every controller, check the plant, and write the results folder ``out``.

    Raises:
        OutputError: ``out`` cannot be claimed or written.
        SimulationError: a run stopped at a guard; nothing is written.
    """
    n, m = exp.system.dof, len(exp.system.outputs)
    samples = exp.settings.steps + 1
    need = len(exp.controllers) * ((4 if csv else 2) * record_bytes(samples, n, m))
    start = time.perf_counter()
    with folders.claim(out, force, need) as claim:
        rate = 1 / exp.settings.control_period
        progress(f"system {exp.system.name}: {len(exp.controllers)} controller(s), "
                 f"{exp.settings.horizon:g} s at {rate:g} Hz")  # fmt: skip
        results: dict[str, Result] = {}
        for c in exp.controllers:
            progress(f"  simulating {c.name} ...")
            results[c.name] = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings,
                                       qd0=exp.qd0)  # fmt: skip
            progress(f"  {c.name}: {results[c.name].real_time_factor:,.0f}x real time")
        summary = {"scenario": exp.name, "system": exp.system.name,
                   "controllers": {c.name: _metrics(exp, c, results[c.name])
                                   for c in exp.controllers}}  # fmt: skip
        checks: dict[str, Any] = {}
        if checks_on:
            first = exp.controllers[0].name
            progress(f"  checking the plant against SciPy on {first}'s run ...")
            checks["plant_vs_scipy"] = plant_check(exp, results[first])
        progress("  writing figures and report ...")
        try:
            figures = _figures(exp, results, claim.tmp)
            save_results(results, claim.tmp, csv)
            files.create(claim.tmp / "metrics.json", folders.strict_json(summary))
            files.create(claim.tmp / "checks.json", folders.strict_json(checks))
            text = render(exp, summary, checks, figures, command, source)
            files.create(claim.tmp / "report.md", text)
            # the same page as HTML, its figures inlined (a system has no 3-D replay)
            files.create(claim.tmp / "report.html",
                         html_report.page(text, claim.tmp, f"varigain: {exp.name}"))  # fmt: skip
            final = claim.commit({"varigain": __version__, "scenario": exp.name,
                                  "source": source, "command": command})  # fmt: skip
        except OSError as exc:
            raise OutputError(f"cannot write the results to {claim.out}: "
                              f"{exc.strerror or exc}") from None  # fmt: skip
    progress(f"results in {final} ({time.perf_counter() - start:.1f} s)")
    return SystemOutcome(results, summary, checks, final, claim.note, claim.elsewhere)


def _metrics(exp: SystemExperiment, controller: Any, res: Result) -> dict[str, Any]:
    """A run's metrics, in the output's and the inputs' own units."""
    t, e = res.t, res.error
    steady = t >= exp.steady_start
    feedback = np.abs(res.accel_cmd - res.xdd_ref).max(axis=0)
    bound = feedback_bound(controller.gains)
    settling = settling_time(t, e, exp.settling_band)
    return {
        "rms_error": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_error": np.abs(e).max(axis=0).tolist(),
        "steady_rms_error": np.sqrt(np.mean(e[steady] ** 2, axis=0)).tolist(),
        "steady_max_error": np.abs(e[steady]).max(axis=0).tolist(),
        "settling_time_s": settling,
        "settled_s": None if None in settling else max(settling),  # type: ignore[type-var]
        "peak_input_commanded": np.abs(res.tau_cmd).max(axis=0).tolist(),
        "peak_input_delivered": np.abs(res.tau).max(axis=0).tolist(),
        "saturated_fraction": float(res.saturated.any(axis=1).mean()),
        "peak_feedback_accel": feedback.tolist(),
        "feedback_bound": None if bound is None else bound.tolist(),
        "cross_track": _cross_track(res),
        "gain_kind": "saturating" if controller.gains.kind == SATURATING else "constant",
        "real_time_factor": float(res.real_time_factor),
        **({} if controller.room is None else {"drives_law": _room_check(exp, controller, res)}),
    }


def _room_check(exp: SystemExperiment, controller: Any, res: Result) -> dict[str, Any]:
    """Whether each sample of a drives law kept to the room the input limits left it.

    Where the room w_i s* admits the sample's k_max (k + 2 sqrt(k) <= w_i s*, eq. 11 with
    v_0 = sqrt(k_max / k_p); not where k_max's floor binds or the reference alone does not
    fit), the feedback |a - (xdd_o - d^)| must lie within k + 2 sqrt(k) and the commanded
    inputs within the window the utilisation u leaves, z + u ([lower, upper] - z), z the
    box's point nearest zero (:meth:`varigain.systems.ActuatorLimits.room_rows`).
    """
    limits, u = exp.system.drives, controller.room.utilisation
    z = np.clip(0.0, limits.lower, limits.upper)
    lo, hi = z + u * (limits.lower - z), z + u * (limits.upper - z)
    kmax = res.kmax
    bound = kmax + 2.0 * np.sqrt(kmax)
    admits = np.all(bound <= res.room * (1 + 1e-9), axis=1)
    feedback = np.abs(res.accel_cmd - res.xdd_ref + res.disturbance)
    excess = np.maximum(np.maximum(lo - res.tau_cmd, res.tau_cmd - hi), 0.0) / (hi - lo)
    kept = admits.any()
    return {
        "utilisation": u,
        "window": [lo.tolist(), hi.tolist()],
        "kmax_range": [kmax.min(axis=0).tolist(), kmax.max(axis=0).tolist()],
        "samples": int(len(admits)),
        "samples_admitted": int(admits.sum()),
        "worst_feedback_ratio": float((feedback / bound)[admits].max()) if kept else None,
        "worst_input_excess": float(excess[admits].max()) if kept else None,
    }


def _cross_track(res: Result) -> float | None:
    """With a step reference and m > 1: the output's largest distance from the straight line.

    The line from its start to the target: the error's part across the first error's direction.
    """
    if res.error.shape[1] < 2 or not np.all(res.x_des == res.x_des[0]):
        return None
    e0 = res.error[0]
    size = float(np.linalg.norm(e0))
    if size == 0.0:
        return None
    d = e0 / size
    across = res.error - np.outer(res.error @ d, d)
    return float(np.linalg.norm(across, axis=1).max())


def plant_check(exp: SystemExperiment, res: Result) -> dict[str, Any]:
    """The loop's state after each of SCIPY_PERIODS periods against SciPy's, from the same state.

    SciPy integrates the model's functions as written (``System.accelerations``, no numba) with
    DOP853 at rtol 1e-12, the inputs the loop delivered held over the period.
    """
    system, n = exp.system, exp.system.dof
    dt = exp.settings.control_period
    periods = res.t.shape[0] - 1
    picked = np.unique(np.linspace(0, periods - 1, min(SCIPY_PERIODS, periods)).astype(int))
    worst, worst_rate, where = 0.0, 0.0, 0.0
    for k in picked:
        u = res.tau[k].copy()

        def rhs(_t: float, s: np.ndarray, u: np.ndarray = u) -> np.ndarray:
            return np.concatenate([s[n:], system.accelerations(s[:n], s[n:], u)])

        sol = solve_ivp(rhs, (0.0, dt), np.concatenate([res.q[k], res.qd[k]]), method="DOP853",
                        rtol=1e-12, atol=1e-15)  # fmt: skip
        gap = float(np.abs(sol.y[:n, -1] - res.q[k + 1]).max())
        rate_gap = float(np.abs(sol.y[n:, -1] - res.qd[k + 1]).max())
        if max(gap, rate_gap) > max(worst, worst_rate):
            where = float(res.t[k])
        worst, worst_rate = max(worst, gap), max(worst_rate, rate_gap)
    return {"periods": int(picked.shape[0]), "worst": worst, "worst_rate": worst_rate,
            "at_s": where, "tolerance": PLANT_TOLERANCE,
            "holds": max(worst, worst_rate) <= PLANT_TOLERANCE}  # fmt: skip


def _figures(exp: SystemExperiment, results: dict[str, Result], folder: Path) -> list[str]:
    system = exp.system
    units = system.units
    out_unit, in_unit = units.get("output", "-"), units.get("input", "-")
    inputs = [f"u{j + 1}" for j in range(system.dof)]
    made = {
        "output.png": plots.signals_figure(results, "x", system.outputs, out_unit,
                                           f"{exp.name}: the output and its reference",
                                           reference="x_des"),
        "error.png": plots.signals_figure(results, "error", system.outputs, out_unit,
                                          f"{exp.name}: the output's error"),
        "inputs.png": plots.signals_figure(results, "tau", inputs, in_unit,
                                           f"{exp.name}: the inputs delivered, and their limits",
                                           bounds=(system.drives.lower, system.drives.upper)),
    }  # fmt: skip
    for name, fig in made.items():
        plots.save(fig, folder / name)
    return list(made)


def _yes(ok: bool) -> str:
    return "**holds**" if ok else "**does not hold**"


def _vec(values: Any) -> str:
    return ", ".join(f"{v:.4g}" for v in np.atleast_1d(values))


def render(exp: SystemExperiment, summary: dict[str, Any], checks: dict[str, Any],
           figures: list[str], command: str = "", source: str = "") -> str:  # fmt: skip
    """The report: the model, the claims with what was measured and a verdict, the figures."""
    system, ms = exp.system, summary["controllers"]
    units = system.units
    out = [f"# {exp.name}: {exp.description or system.description}", ""]
    if command:
        out += [f"Made by `{command}`" + (f" from {source}" if source else "") + ".", ""]
    out += [
        "## The system", "",
        f"- **Model**: {system.name}, from {system.functions.origin} (sources' digest "
        f"`{system.functions.digest[:16]}`); M(q) qdd + h(q, qd) = G(q) u, "
        f"{'G(q) from its actuation function' if system.functions.actuated else 'G = I'}.",
        f"- **Coordinates** q: {', '.join(system.coordinates)} [{units.get('coordinate', '-')}]; "
        f"**outputs** y: {', '.join(system.outputs)} [{units.get('output', '-')}].",
        f"- **Parameters** p: {_vec(system.params)}.",
        f"- **Input limits** [{units.get('input', '-')}]: lower {_vec(system.drives.lower)}, "
        f"upper {_vec(system.drives.upper)}.",
        f"- **Runs**: {exp.settings.horizon:g} s at a control period of "
        f"{exp.settings.control_period:g} s, {exp.settings.plant_substeps} Runge-Kutta 4 "
        "step(s) per period; the plant is the model itself (an exact model: no friction, no "
        "contact, no noise), so the claims below are about the law and the limits alone.",
        "",
        "| controller | gains | k_p [1/s^2] | k_max | RMS error | steady RMS error | "
        "peak input | clipped samples | real time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for c in exp.controllers:
        mc = ms[c.name]
        kmax = _vec(c.gains.params[1]) if c.gains.kind == SATURATING else "-"
        if c.room is not None:
            lo_k, hi_k = mc["drives_law"]["kmax_range"]
            kmax = f"{_vec(lo_k)} to {_vec(hi_k)}, from the room"
        out.append(f"| {c.name} | {mc['gain_kind']} | {_vec(c.gains.kp)} | {kmax} | "
                   f"{_vec(mc['rms_error'])} | {_vec(mc['steady_rms_error'])} | "
                   f"{_vec(mc['peak_input_commanded'])} | {100 * mc['saturated_fraction']:.3g} % "
                   f"| {mc['real_time_factor']:,.0f}x |")  # fmt: skip
    out += ["", "## Claims, with verdicts", ""]
    out += _claims(exp, ms, checks)
    out += ["", "## Figures", ""]
    out += [f"![{f}]({f})" for f in figures]
    out += ["", "Errors are the reference minus the output, in the output's units; the inputs "
            "are those delivered, after the limits (dotted red).", ""]  # fmt: skip
    return "\n".join(out)


def _claims(exp: SystemExperiment, ms: dict[str, Any], checks: dict[str, Any]) -> list[str]:
    out: list[str] = []
    k = 0

    def claim(text: str) -> None:
        nonlocal k
        k += 1
        out.append(f"{k}. {text}")

    plant = checks.get("plant_vs_scipy")
    if plant is not None:
        claim(f"*The compiled loop integrates the model as written.* Over {plant['periods']} "
              f"periods of the first run, the loop's state after each period differs from "
              f"SciPy's DOP853 integration of the Python functions (not compiled, from the same "
              f"state with the same inputs) by at most {plant['worst']:.3g} in q and "
              f"{plant['worst_rate']:.3g} in qd (the larger at t = {plant['at_s']:.4g} s); "
              f"criterion: both <= {plant['tolerance']:g}: {_yes(plant['holds'])}.")  # fmt: skip
    else:
        claim("*The compiled loop integrates the model as written*: not checked (--no-checks).")
    saturating = [c for c in exp.controllers if c.gains.kind == SATURATING]
    constant = [c for c in exp.controllers if c.gains.kind != SATURATING]
    for c in saturating:
        mc = ms[c.name]
        if c.room is not None:
            claim(_room_claim(c.name, mc["drives_law"]))
            continue
        peak, bound = np.array(mc["peak_feedback_accel"]), np.array(mc["feedback_bound"])
        within = bool(np.all(peak <= bound * (1 + 1e-9)))
        claim(f"*{c.name}'s saturating gains bound the feedback acceleration* |K_p e + K_v ed| "
              f"by k_max + 2 sqrt(k_p) v_0 = {_vec(bound)} per output (eqs. 7-10). Measured "
              f"peak: {_vec(peak)}: {_yes(within)}.")  # fmt: skip
    for s in saturating:
        for c in constant:
            fs, fc = ms[s.name]["saturated_fraction"], ms[c.name]["saturated_fraction"]
            if fc > 0 and fs == 0:
                verdict = (f"{_yes(True)}: the constant PD's inputs were clipped on "
                           f"{100 * fc:.3g} % of the samples, the saturating law's "
                           "never")  # fmt: skip
            elif fc == 0 and fs == 0:
                verdict = "**not tested here**: neither law reached the limits in this scenario"
            else:
                verdict = (f"{_yes(False)}: the saturating law's inputs were clipped on "
                           f"{100 * fs:.3g} % of the samples, the constant PD's on "
                           f"{100 * fc:.3g} %")  # fmt: skip
            claim(f"*{s.name} keeps the inputs within their limits where {c.name} exceeds "
                  f"them*: {verdict}.")  # fmt: skip
            ts, tc = ms[s.name]["settled_s"], ms[c.name]["settled_s"]
            if ts is not None and tc is not None:
                claim(f"*{s.name} settles at least as fast as {c.name}* (every output within "
                      f"{exp.settling_band:g} of its reference from then on): {ts:.4g} s against "
                      f"{tc:.4g} s: {_yes(ts <= tc)}.")  # fmt: skip
            else:
                late = ", ".join(n for n, t in ((s.name, ts), (c.name, tc)) if t is None)
                claim(f"*{s.name} settles at least as fast as {c.name}*: **not judged**: {late} "
                      f"did not settle within {exp.settling_band:g} in the run.")  # fmt: skip
            dev_s, dev_c = ms[s.name].get("cross_track"), ms[c.name].get("cross_track")
            if dev_s is not None and dev_c is not None:
                claim(f"*{s.name} keeps the output on the straight line to the step's target "
                      f"at least as well as {c.name}*: the largest distance from that line is "
                      f"{dev_s:.3g} against {dev_c:.3g}: {_yes(dev_s <= dev_c)}.")  # fmt: skip
            rs, rc = np.array(ms[s.name]["rms_error"]), np.array(ms[c.name]["rms_error"])
            better = bool(np.all(rs <= rc * (1 + 1e-6)))  # alike to a part in 1e6 counts
            claim(f"*{s.name} tracks at least as well as {c.name}* over the whole run: RMS "
                  f"error {_vec(rs)} against {_vec(rc)} (ratio {_vec(rc / np.maximum(rs, 1e-300))}"
                  f"): {_yes(better)}.")  # fmt: skip
    return out


def _room_claim(name: str, check: dict[str, Any]) -> str:
    """The claim of a drives law: each sample's command within the room the limits left."""
    head = (f"*{name} keeps each sample's command within the room the input limits leave it* "
            f"(k_max(t) from that room by eq. 11, docs/modelling.md §9.2; k_max ranged over "
            f"{_vec(check['kmax_range'][0])} to {_vec(check['kmax_range'][1])}).")  # fmt: skip
    n, kept = check["samples"], check["samples_admitted"]
    if not kept:
        return (f"{head} **Not tested here**: the room admitted k_max on none of the {n} "
                "samples (its floor bound throughout).")  # fmt: skip
    ratio, excess = check["worst_feedback_ratio"], check["worst_input_excess"]
    holds = ratio <= 1 + 1e-9 and excess <= 1e-9
    lo, hi = check["window"]
    return (
        f"{head} On the {kept} of {n} samples where the room admitted k_max (on the others, "
        f"its floor bound or the reference alone did not fit), the feedback |a - xdd_o| stayed "
        f"within k_max + 2 sqrt(k_max) "
        f"(worst ratio {ratio:.6g}) and the commanded inputs within the window (lower "
        f"{_vec(lo)}, upper {_vec(hi)}) that utilisation {check['utilisation']:g} leaves (worst "
        f"excess {excess:.3g} of its width); criteria: ratio <= 1 + 1e-9, excess <= 1e-9: "
        f"{_yes(holds)}."
    )
