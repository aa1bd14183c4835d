"""The Markdown report: the claims checked, the metrics, the figures, every modelling choice."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from varigain.control.gains import CONSTANT, SATURATING
from varigain.scenario import Experiment

AXES = ("x", "y", "z")


def _axes(exp: Experiment) -> str:
    """'(x, y, z)' for the task axes of the experiment's robot."""
    return "(" + ", ".join(AXES[a] for a in exp.robot.task_axes) + ")"


def _joints(exp: Experiment) -> str:
    return "(" + ", ".join(str(j + 1) for j in range(exp.robot.dof)) + ")"


def _fmt(v: Any, unit_scale: float = 1.0, digits: int = 3) -> str:
    if v is None:
        return "never"
    if isinstance(v, float) and math.isnan(v):
        return "failed"
    return f"{v * unit_scale:.{digits}g}"


def _vec(values: list[Any], scale: float = 1.0, digits: int = 3) -> str:
    return ", ".join(_fmt(v, scale, digits) for v in values)


def _flatten(doc: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in doc.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            rows.extend(_flatten(value, path))
        else:
            rows.append((path, value))
    return rows


def _claims(
    exp: Experiment, summary: dict[str, Any], exact: dict[str, Any], raised: dict[str, Any]
) -> list[str]:
    ms = summary["controllers"]
    const = [c for c in exp.controllers if c.gains.kind == CONSTANT]
    var = [c for c in exp.controllers if c.gains.kind == SATURATING]
    lines = []
    for c in const:
        m = ms[c.name]
        lines.append(
            f"- **{c.name}** (constant gains): steady RMS error "
            f"({_vec(m['steady_rms_error_m'], 1e3)}) mm on {_axes(exp)}; drives saturated in "
            f"{100 * m['saturated_fraction']:.2f} % of the samples."
        )
        r = raised.get(c.name)
        if r and "failed" not in r:
            lines.append(
                f"  - with its gains raised to k_p = ({_vec(r['kp'])}) s⁻²: saturated in "
                f"{100 * r['saturated_fraction']:.2f} % of the samples, steady RMS error "
                f"({_vec(r['steady_rms_error_m'], 1e3)}) mm."
            )
        elif r:
            lines.append(f"  - with its gains raised to k_p = ({_vec(r['kp'])}): {r['failed']}")
    for v in var:
        m = ms[v.name]
        verdict = (
            "never saturates"
            if m["saturated_fraction"] == 0
            else (f"saturates in {100 * m['saturated_fraction']:.2f} % of the samples")
        )
        lines.append(f"- **{v.name}** (variable gains) {verdict}; steady RMS error "
                     f"({_vec(m['steady_rms_error_m'], 1e3)}) mm.")  # fmt: skip
        for c in const:
            ratio = np.array(ms[v.name]["steady_rms_error_m"]) / np.array(
                ms[c.name]["steady_rms_error_m"]
            )
            ok = bool(np.all(ratio <= 1 / 3))
            lines.append(
                f"  - against {c.name}: RMS ratio ({_vec(list(ratio), 1, 2)}) on {_axes(exp)}; "
                f"at most 1/3 on every axis: **{'yes' if ok else 'no'}**."
            )
            r = raised.get(c.name)
            if r and "failed" not in r:
                rr = np.array(ms[v.name]["steady_rms_error_m"]) / np.array(r["steady_rms_error_m"])
                if np.all((rr > 2 / 3) & (rr < 3 / 2)):
                    verdict = "at equal small-error stiffness the tracking is alike"
                elif np.all(rr <= 2 / 3):
                    verdict = "the variable gains track better even at equal stiffness"
                else:
                    verdict = "the comparison differs between axes"
                lines.append(
                    f"  - against {c.name} with raised gains: RMS ratio ({_vec(list(rr), 1, 2)})"
                    f": {verdict}; saturated samples: {100 * r['saturated_fraction']:.2f} % "
                    f"with the raised constant gains, {100 * m['saturated_fraction']:.2f} % with "
                    "the variable ones."
                )
    for name, e in exact.items():
        runs = e["runs"]
        span = (
            ""
            if e["horizon_s"] >= exp.settings.horizon
            else f" over the first {e['horizon_s']:g} s"
        )
        order = e["error_order_in_dt"]
        order_text = (
            e.get("error_order_note", "") if math.isnan(order) else f"order {order:.2f} in dt"
        )
        lines.append(
            f"- Exact model (no friction, ideal drives){span}, **{name}**: final |x̃| "
            + ", ".join(
                f"{_fmt(r['final_error_m'])} m at dt = {r['control_period_s']:g} s" for r in runs
            )  # fmt: skip
            + f" ({order_text}); largest rise of V between samples "
            + ", ".join(_fmt(r["max_lyapunov_increase"]) for r in runs)
            + " m²/s² at the same periods."
        )
    return lines


def render(
    exp: Experiment,
    summary: dict[str, Any],
    sweep: dict[str, Any],
    exact: dict[str, Any],
    pressing: dict[str, Any],
    raised: dict[str, Any],
    figures: dict[str, str],
    command: str,
    source: str = "",
    failed: dict[str, str] | None = None,
) -> str:
    """The report as Markdown text.

    ``source`` says what ran (:func:`varigain.scenario.describe_source`); ``failed`` names
    the checks that could not be completed, with why.
    """
    ms = summary["controllers"]
    out: list[str] = [f"# varigain report: {exp.name}", ""]
    if exp.description:
        out += [exp.description, ""]
    if source:
        out += [f"Scenario: {source}.", ""]
    if command:
        out += [f"Produced by `{command}`.", ""]
    if failed:
        out += ["## Checks that could not be completed", "",
                "The main runs below are complete; these checks are missing from the report:",
                ""]  # fmt: skip
        out += [f"- {name}: {why}" for name, why in failed.items()] + [""]
    out += ["## The paper's claims, computed from these runs", ""]
    out += _claims(exp, summary, exact, raised) + [""]

    out += ["## Metrics", "", f"Errors per axis {_axes(exp)}; voltages and currents per joint "
            f"{_joints(exp)}. Steady window t ≥ {exp.steady_start:g} s.", ""]  # fmt: skip
    names = list(ms)
    out.append("| metric | " + " | ".join(names) + " |")
    out.append("|---|" + "---|" * len(names))
    rows = [
        ("steady RMS error [mm]", "steady_rms_error_m", 1e3),
        ("steady max error [mm]", "steady_max_error_m", 1e3),
        ("IAE [mm s]", "iae_m_s", 1e3),
        ("ISE [mm² s]", "ise_m2_s", 1e6),
        ("ITAE [mm s²]", "itae_m_s2", 1e3),
        (f"settling time into {exp.settling_band * 1e3:g} mm [s]", "settling_time_s", 1.0),
        ("peak voltage [V]", "peak_voltage_V", 1.0),
        ("peak current [A]", "peak_current_A", 1.0),
    ]
    for label, key, scale in rows:
        out.append(f"| {label} | " + " | ".join(_vec(ms[n][key], scale) for n in names) + " |")
    for label, key in (
        ("saturated fraction of samples", "saturated_fraction"),
        ("contact force mean, steady [N]", "contact_force_mean_N"),
        ("contact force RMS, steady [N]", "contact_force_rms_N"),
        ("real-time factor", "real_time_factor"),
    ):
        out.append(f"| {label} | " + " | ".join(_fmt(ms[n][key], 1, 4) for n in names) + " |")
    out.append("")

    out += ["## Figures", ""]
    captions = {
        "errors": "Position errors x̃: the whole run and the steady window",
        "voltages": "Armature voltages with the ±limit",
        "currents": "Armature currents with the ±limit",
        "kp": "Variable proportional gains K_p",
        "path": "End-effector path in the x-y plane",
        "force": "Contact force magnitude",
        "sweep": "Coulomb-friction sweep",
    }
    paper_fig = {"errors/variable": 3, "errors/constant": 4, "voltages/constant": 5,
                 "voltages/variable": 6, "kp/variable": 7}  # fmt: skip
    for key, filename in figures.items():
        kind, _, who = key.partition("/")
        caption = captions.get(kind, kind)
        tag = f" (the paper's Fig. {paper_fig[key]})" if key in paper_fig else ""
        out += [f"**{caption}{', ' + who if who else ''}**{tag}", "", f"![{key}]({filename})", ""]

    if sweep:
        out += _sweep_section(exp, sweep)
    if pressing:
        out += _pressing_section(pressing)
    out += _choices(exp)
    return "\n".join(out) + "\n"


def _sweep_section(exp: Experiment, sweep: dict[str, Any]) -> list[str]:
    peak = np.abs(exp.robot.gear[:, None] * exp.robot.coulomb).max()
    out = ["## How the result depends on the unmodelled friction", "",
           "The paper gives no friction numbers; `plant.friction.coulomb_scale` scales the "
           f"robot's Coulomb friction data (1 = the data as given, up to {peak:.3g} N m at a "
           f"joint). Steady RMS error {_axes(exp)} [mm] and saturated fraction:", ""]  # fmt: skip
    names = list(sweep["controllers"])
    out.append("| coulomb_scale | " + " | ".join(f"{n} RMS [mm] | {n} sat." for n in names) + " |")
    out.append("|---|" + "---|---|" * len(names))
    for k, s in enumerate(sweep["coulomb_scales"]):
        cells = []
        for n in names:
            row = sweep["controllers"][n]
            cells.append(_vec(row["steady_rms_error_m"][k], 1e3))
            cells.append(_fmt(row["saturated_fraction"][k], 1, 3))
        out.append(f"| {s:g} | " + " | ".join(cells) + " |")
    out.append("")
    for n in names:
        for s, failed in zip(sweep["coulomb_scales"], sweep["controllers"][n]["failed"],
                             strict=True):  # fmt: skip
            if failed:
                out.append(f"- coulomb_scale = {s:g}: {failed}.")  # the message names the run
    out.append("")
    return out


def _pressing_section(p: dict[str, Any]) -> list[str]:
    out = ["## The plane a few millimetres above the path", "",
           f"With the plane {p['offset_m'] * 1e3:g} mm above the desired path the tool presses "
           "into it from t = 0. The impedance filter's acceleration ẍ_a enters the commanded "
           "acceleration through ẍ_o = ẍ_d − ẍ_a, outside the saturating gains: the bounded-gain "
           "guarantee covers the feedback part only.", ""]  # fmt: skip
    for name, row in p.items():
        if name == "offset_m":
            continue
        if "failed" in row:
            out.append(f"- {name}: the run failed: {row['failed']}")
            continue
        first = row["first_saturation_s"]
        out.append(
            f"- {name}: saturated fraction {_fmt(row['saturated_fraction'], 1, 3)}"
            + (f", first saturation at t = {first:.3f} s" if first is not None else "")
            + f"; peak force {row['peak_force_N']:.1f} N; peak |ẍ_a| "
            f"{row['peak_xdd_adj_m_s2']:.2f} m/s²; steady mean force "
            f"{row['steady_force_mean_N']:.2f} N."
        )
    out.append("")
    return out


def _choices(exp: Experiment) -> list[str]:
    d = exp.plant.robot.drives
    assert d is not None
    q0 = np.degrees(exp.q0)
    out = ["## Modelling choices", "",
           "Every value of the scenario as run (after `--set` overrides):", "",
           "| key | value |", "|---|---|"]  # fmt: skip
    for key, value in _flatten(exp.document):
        out.append(f"| `{key}` | `{value}` |")
    for name, kmax in exp.kmax.items():
        out.append(f"| k_max of `{name}` from eq. (11) [m/s²] | `{_vec(kmax, 1, 5)}` |")
    out += [
        "",
        "Fixed by the model (`shared/design/paper-scenario.md`):",
        "",
        f"- Robot: {exp.robot.description}; gravity {exp.robot.gravity_vector.tolist()} m/s²; "
        "motor armature G²·Jm in M.",
        f"- Start q0 = ({_vec(list(q0), 1, 5)}) deg (closed-form IK), at rest.",
        "- Eq. (10) read as K_v,i = 2·sqrt(k_p,i·P_i(x̃_i))·σ(ẋ̃_i/v_0)/(ẋ̃_i/v_0): as printed it "
        "is dimensionally inconsistent and singular at x̃_i = 0.",
        "- Controller: eq. (4) in joint form τ = M J⁻¹(a − J̇q̇) + C q̇ + g + Jᵀ f_m; no friction "
        "term (friction is the unmodelled dynamics).",
        "- Impedance filter eq. (5) discretised exactly (zero-order hold on f_m).",
        "- Plant friction: motor-side Coulomb (Tc+, Tc−) and viscous B mapped through the gear, "
        f"sign smoothed as tanh(q̇/v_s) with v_s = {exp.plant.friction.velocity_scale:g} rad/s.",
        f"- Drives: Km = {_vec(list(d.torque_constant))} N·m/A, R = "
        f"{_vec(list(d.resistance))} Ω (assumed), current limit {_vec(list(d.current_limit))} A,"
        f" voltage limit {_vec(list(d.voltage_limit))} V; inductance neglected.",
        f"- Integration: classical Runge-Kutta 4, {exp.settings.plant_substeps} step(s) per "
        f"control period of {exp.settings.control_period:g} s, torque held between samples.",
        "",
    ]
    return out
