"""The Markdown report: the claims checked, the metrics, the figures, every modelling choice."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from varigain.app import side_by_side
from varigain.app.wording import axes as _axes
from varigain.app.wording import fmt as _fmt
from varigain.app.wording import vec as _vec
from varigain.control.controller import Controller
from varigain.control.gains import CONSTANT, SATURATING, eq11_bound, feedback_bound
from varigain.plant.stiffness import AUTO_MOST, HL_TARGET
from varigain.scenario import Experiment
from varigain.scenario.build import plant_stiffness
from varigain.tasks.error import AXES, POSE


def _task_lines(exp: Experiment) -> list[str]:
    """For a pose task: what its orientation rows are, and the unit their columns are in."""
    task = exp.task
    if task.kind != POSE:
        return []
    z = np.round(task.data().frame[:, 2], 4) + 0.0  # + 0.0: no "-0"
    return [
        f"Task: a pose, {_axes(exp)}. The last three axes are the tool's orientation, the "
        "rotation vector of its frame relative to the task frame R_f (its z axis, the last "
        f"joint's, held along ({_vec(list(z), 1, 4)}) in the base frame); their errors are "
        "rotation vectors of the remaining rotation. In every table below their columns "
        "marked mm are in mrad (mm s: mrad s; mm² s: mrad² s; m/s²: rad/s²), and the "
        "settling band applies to them in mrad.",
        "",
    ]


def _joints(exp: Experiment) -> str:
    return "(" + ", ".join(str(j + 1) for j in range(exp.robot.dof)) + ")"


@dataclass(frozen=True)
class Checks:
    """What the checks beside the main runs found (each ``{}`` when not run)."""

    sweep: dict[str, Any]
    exact: dict[str, Any]
    pressing: dict[str, Any]
    raised: dict[str, Any]
    smoothing: dict[str, Any]
    sensitivity: dict[str, Any]
    failed: dict[str, str]
    plants: dict[str, Any] = field(default_factory=dict)
    peers: dict[str, Any] = field(default_factory=dict)


def _yes(ok: bool) -> str:
    return "**yes**" if ok else "**no**"


#: Samples a window must hold before a claim on it gets a verdict: a steady window's quarters
#: and the run's last 10 % each need this many to say anything.
MIN_CLAIM_SAMPLES = 40


def _judged(ok: bool, samples: int, window: str) -> str:
    """A verdict, or "not enough samples" when ``window`` holds too few to judge."""
    if samples < MIN_CLAIM_SAMPLES:
        return (f"**not enough samples** ({window} holds {samples}; a verdict needs at least "
                f"{MIN_CLAIM_SAMPLES}: a longer simulation.horizon or an earlier "
                "metrics.steady_start)")  # fmt: skip
    return _yes(ok)


def _window_samples(exp: Experiment) -> tuple[int, int]:
    """Samples in the steady window's quarter and in the run's last 10 %."""
    dt, horizon = exp.settings.control_period, exp.settings.horizon
    steady = int(round((horizon - exp.steady_start) / dt))
    return steady // 4, int(round(horizon / dt)) // 10


def _saturation_words(exp: Experiment, m: dict[str, Any]) -> str:
    """Which limit saturated on which joint, with its fraction of the samples."""
    parts = []
    for j in range(exp.robot.dof):
        for kind in ("current", "voltage"):
            f = m[f"saturated_fraction_{kind}"][j]
            if f > 0:
                parts.append(f"joint {j + 1} {kind} {100 * f:.2f} %")
    return ", ".join(parts) if parts else "none"


def _claims(exp: Experiment, summary: dict[str, Any], found: Checks) -> list[str]:
    """The paper's claims, each with what was measured, its criterion and a verdict."""
    ms = summary["controllers"]
    const = [c for c in exp.controllers if c.gains.kind == CONSTANT]
    var = [c for c in exp.controllers if c.gains.kind == SATURATING]
    band = exp.settling_band
    quarter, tail = _window_samples(exp)
    lines: list[str] = []
    for c in const:
        m = ms[c.name]
        ratio = m["steady_late_to_early_max_ratio"]
        holds = any(r > 0.5 for r in ratio)
        lines.append(
            f"- **Claim 1a, {c.name}: the constant-gain PD stays in an error band.** Steady RMS "
            f"error ({_vec(m['steady_rms_error_m'], 1e3)}) mm on {_axes(exp)}; the largest "
            f"error of the steady window's last quarter over that of its first quarter is "
            f"({_vec(ratio, 1, 2)}). Criterion: above 0.5 on some axis (no decay). "
            f"Verdict: {_judged(holds, quarter, 'a quarter of the steady window')}. "
            f"Drives saturated in {100 * m['saturated_fraction']:.2f} % "
            f"of the samples ({_saturation_words(exp, m)})."
        )
        r = found.raised.get(c.name)
        if r and "failed" not in r:
            more = r["saturated_fraction"] > m["saturated_fraction"]
            lines.append(
                f"- **Claim 1b, {c.name}: raising its gains saturates the actuators.** With "
                f"k_p = ({_vec(r['kp'])}) s⁻² it saturates in {100 * r['saturated_fraction']:.2f} "
                f"% of the samples (against {100 * m['saturated_fraction']:.2f} %), steady RMS "
                f"error ({_vec(r['steady_rms_error_m'], 1e3)}) mm. Criterion: more saturated "
                f"samples than with its own gains. Verdict: {_yes(more)}."
            )
        elif r:
            lines.append(f"- **Claim 1b, {c.name}**, gains raised to ({_vec(r['kp'])}): the run "
                         f"failed: {r['failed']}")  # fmt: skip
    for v in var:
        m = ms[v.name]
        never = m["saturated_fraction"] == 0
        lines.append(
            f"- **Claim 2a, {v.name}: the variable-gain PD never saturates.** Saturated in "
            f"{100 * m['saturated_fraction']:.2f} % of the samples "
            f"({_saturation_words(exp, m)}). Verdict: {_yes(never)}."
        )
        for c in const:
            mc = ms[c.name]
            ratio = np.array(m["steady_rms_error_m"]) / np.array(mc["steady_rms_error_m"])
            iae = np.array(m["iae_m_s"]) / np.array(mc["iae_m_s"])
            lines.append(
                f"- **Claim 2b, {v.name} against {c.name}: a much smaller error.** Steady RMS "
                f"ratio ({_vec(list(ratio), 1, 2)}) on {_axes(exp)}. Criterion: at most 1/3 on "
                f"every axis. Verdict: "
                f"{_judged(bool(np.all(ratio <= 1 / 3)), 4 * quarter, 'the steady window')}. "
                f"Over the whole run "
                f"(transient included) the IAE ratio is ({_vec(list(iae), 1, 2)}): "
                + (f"{v.name} is also better in the transient"
                   if np.all(iae < 1) else f"{v.name} is slower in the transient on "
                   + ", ".join(AXES[exp.task.rows[i]] for i in np.flatnonzero(iae >= 1)))
                + f". Each first enters and stays within {band * 1e3:g} mm at t = "
                f"({_vec(m['settling_time_s'], 1, 3)}) s ({v.name}) and "
                f"({_vec(mc['settling_time_s'], 1, 3)}) s ({c.name}); the steady window starts "
                f"at {exp.steady_start:g} s."
            )  # fmt: skip
            r = found.raised.get(c.name)
            if r and "failed" not in r:
                rr = np.array(m["steady_rms_error_m"]) / np.array(r["steady_rms_error_m"])
                if np.all((rr > 2 / 3) & (rr < 3 / 2)):
                    verdict = "at equal small-error stiffness the tracking is alike"
                elif np.all(rr <= 2 / 3):
                    verdict = "the variable gains track better even at equal stiffness"
                else:
                    verdict = "the comparison differs between axes"
                lines.append(
                    f"  - against {c.name} with raised gains: RMS ratio ({_vec(list(rr), 1, 2)})"
                    f": {verdict}; what the variable gains buy is that stiffness without the "
                    f"{100 * r['saturated_fraction']:.2f} % saturated samples."
                )
        kp = v.gains.kp
        low = bool(np.any(np.array(m["kp_start_1_s2"]) < 0.5 * kp))
        high = bool(np.all(np.array(m["kp_end_min_1_s2"]) > 0.9 * kp))
        lines.append(
            f"- **Claim 3, {v.name}: K_p is low while the error is large and rises to k_p.** "
            f"K_p at t = 0: ({_vec(m['kp_start_1_s2'], 1, 3)}) s⁻²; smallest K_p over the last "
            f"10 % of the run: ({_vec(m['kp_end_min_1_s2'], 1, 4)}) s⁻², k_p = ({_vec(list(kp))})"
            f". Criterion: below k_p/2 on some axis at the start, above 0.9 k_p on every axis at "
            f"the end. Verdict: {_judged(low and high, tail, 'the last 10 % of the run')}."
        )
        if v.room is not None:
            lines += _drives_claim(exp, v, m)
            continue
        bound = feedback_bound(v.gains)
        eq11 = eq11_bound(v.gains)
        assert bound is not None and eq11 is not None
        peak = np.array(m["peak_feedback_accel_m_s2"])
        lines.append(
            f"- **The bound of eq. (11), {v.name}.** Largest |a − ẍ_o| over the run "
            f"({_vec(list(peak), 1, 4)}) m/s² against the bound k_max + 2√k_p·v_0 = "
            f"({_vec(list(bound), 1, 4)}) m/s². Verdict: {_yes(bool(np.all(peak <= bound)))}."
            + ("" if np.all(bound <= eq11 * (1 + 1e-12)) else
               f" **Warning:** the explicit v_0 makes that bound exceed what eq. (11) assumes, "
               f"k_max + 2√k_max = ({_vec(list(eq11), 1, 4)}) m/s², so a_max is not respected.")
        )  # fmt: skip
    for name, e in found.exact.items():
        lines += _exact_claim(exp, name, e)
    return lines


def _drives_claim(exp: Experiment, v: Controller, m: dict[str, Any]) -> list[str]:
    """The drives law's own promises (``docs/modelling.md`` §9.2), as measured."""
    d = m["drives_law"]
    room = v.room
    assert room is not None
    u = d["utilisation"]
    peak = max(max(d["commanded_current_utilisation"]), max(d["commanded_voltage_utilisation"]))
    within = peak <= u * (1 + 1e-9)
    fb = d["feedback_over_eq11_max"]
    rise, budget = max(d["kmax_log_rise"]), room.rise_budget
    floor_note = (
        "" if d["room_below_floor_samples"] == 0 else
        f" The room asked for a k_max below the floor {room.floor:g} m/s² in "
        f"{d['room_below_floor_samples']} sample(s) ({d['room_negative_samples']} with no room "
        "at all): there the bound is the floor's, not the drives'."
    )  # fmt: skip
    if d.get("governed_samples", 0):
        floor_note += (
            f" The reference governor slowed the reference's clock in {d['governed_samples']} "
            f"sample(s); the reference lost {d['time_lost_s']:.3g} s."
        )
    elif not room.governor:
        floor_note += " The reference governor is off (governor = false)."
    return [
        f"- **The drives law, {v.name}: k_max follows the room the drives leave.** k_max "
        f"ranged over [{_vec(d['kmax_min_m_s2'], 1, 3)}] to [{_vec(d['kmax_max_m_s2'], 1, 3)}] "
        f"m/s². Largest commanded current and voltage, as a fraction of the limits: "
        f"({_vec(d['commanded_current_utilisation'], 1, 3)}) and "
        f"({_vec(d['commanded_voltage_utilisation'], 1, 3)}). Criterion: at most the "
        f"utilisation {u:g} (in the controller's model). Verdict: {_yes(within)}." + floor_note,
        f"- **The bound of eq. (11) at each sample, {v.name}.** Largest |a − ẍ_o| over "
        f"k_max(t) + 2√k_max(t): {fb:.4f}. Criterion: at most 1. Verdict: "
        f"{_yes(fb <= 1 + 1e-9)}. Total logarithmic rise of k_max per axis "
        f"({_vec(d['kmax_log_rise'], 1, 3)}) against the law's budget {budget:g} per axis, "
        f"which bounds V by V(0)·exp(2·{sum(d['kmax_log_rise']):.3g}) whatever the state "
        f"(docs/modelling.md §9.2). Verdict: {_yes(rise <= budget * (1 + 1e-12))}.",
    ]


def _exact_claim(exp: Experiment, name: str, e: dict[str, Any]) -> list[str]:
    runs = e["runs"]
    span = "" if e["horizon_s"] >= exp.settings.horizon else f", the first {e['horizon_s']:g} s"
    periods = ", ".join(f"{r['control_period_s']:g}" for r in runs)
    order = e["error_order_in_dt"]
    order_text = (
        e.get("error_order_note", "") if math.isnan(order) else f"fitted order {order:.2f}"
    )
    lo, hi = e["error_order_band"]
    out = [
        f"- **Claim 4a, {name}: with the model exact (no friction, ideal drives{span}) x̃ → 0, "
        f"up to the zero-order hold.** Largest |x̃| over the last second: "
        + ", ".join(f"{_fmt(r['final_error_m'])} m" for r in runs)
        + f" at dt = {periods} s; {order_text} in dt. Criterion: order in [{lo:g}, {hi:g}] "
        f"(the residual is the hold's, first order). Verdict: {_yes(e['error_order_ok'])}."
    ]
    base = next(r for r in runs if abs(r["control_period_s"] - exp.settings.control_period)
                <= 1e-12 * exp.settings.control_period)  # fmt: skip
    where = (
        "it never rises while above its floor"
        if base["rises_above_floor"] == 0
        else f"above its floor it rises in {base['rises_above_floor']} sample(s) (t = "
        + ", ".join(f"{t:.3f}" for t in base["rises_above_floor_at_s"])
        + " s)"
    )
    rise_order = e["lyapunov_rise_order_in_dt"]
    c = next((c for c in exp.controllers if c.name == name), None)
    beyond = (
        (
            " (for this law: V's rise beyond the (k_new/k_old)² that a rise of k_max "
            "allows, docs/modelling.md §9.2)"
        )
        if c is not None and c.room
        else ""
    )
    out.append(
        f"- **Claim 4b, {name}: the Lyapunov function of eq. (15) never increases{beyond}.** "
        f"At dt = "
        f"{exp.settings.control_period:g} s V falls from {_fmt(base['lyapunov_start'])} to its "
        f"floor {_fmt(base['lyapunov_floor'])} m²/s² (the largest V of the last second: the "
        f"hold's residual, O(dt²)); {where}, and at the floor it rises by at most "
        f"{100 * base['max_rise_at_floor_over_floor']:.3g} % of the floor. Largest rise: "
        f"{_fmt(e['lyapunov_rise_over_v0'])} V(0), shrinking as dt^"
        + (f"{rise_order:.2f}" if math.isfinite(rise_order) else "∞")
        + f" over dt = {periods} s"
        + (
            ""
            if not e.get("lyapunov_envelope_ok")
            else f", and below the envelope {e['lyapunov_tolerance']:g} V(0)·(dt/dt₀)² at every "
            "period"
        )
        + f". Criterion: every rise is a sampling artefact, at most "
        f"{e['lyapunov_tolerance']:g} V(0) and shrinking at least as dt² (fitted, or inside "
        f"that envelope). Verdict: {_yes(e['lyapunov_ok'])}."
    )
    return out


def render(
    exp: Experiment,
    summary: dict[str, Any],
    found: Checks,
    figures: dict[str, str],
    command: str,
    source: str = "",
) -> str:
    """The report as Markdown text; ``source`` says what ran (embedded scenario or file)."""
    ms = summary["controllers"]
    out: list[str] = [f"# varigain report: {exp.name}", ""]
    if exp.description:
        out += [exp.description, ""]
    if source:
        out += [f"Scenario: {source}.", ""]
    if command:
        out += [f"Produced by `{command}`.", ""]
    out += _task_lines(exp)
    if found.failed:
        out += ["## Checks that could not be completed", "",
                "The main runs below are complete; these checks are missing from the report:",
                ""]  # fmt: skip
        out += [f"- {name}: {why}" for name, why in found.failed.items()] + [""]
    out += ["## The paper's claims, with verdicts", "",
            "Each claim is computed from the runs of this report, with its criterion; a "
            "**no** is a finding, not an error.", ""]  # fmt: skip
    out += _claims(exp, summary, found) + [""]
    out += side_by_side.section(exp, summary, found.sweep, found.raised, found.peers)
    out += _interaction_section(exp, ms)
    if exp.engine == "mujoco":
        out += _plants_section(exp, ms, found.plants)

    out += ["## Metrics", "", f"Errors per axis {_axes(exp)}; voltages and currents per joint "
            f"{_joints(exp)}. Steady window t ≥ {exp.steady_start:g} s.", ""]  # fmt: skip
    names = list(ms)
    out.append("| metric | " + " | ".join(names) + " |")
    out.append("|---|" + "---|" * len(names))
    rows = [
        ("steady RMS error [mm]", "steady_rms_error_m", 1e3),
        ("steady max error [mm]", "steady_max_error_m", 1e3),
        ("RMS error, whole run [mm]", "rms_error_m", 1e3),
        ("max error, whole run [mm]", "max_error_m", 1e3),
        ("IAE [mm s]", "iae_m_s", 1e3),
        ("ISE [mm² s]", "ise_m2_s", 1e6),
        ("ITAE [mm s²]", "itae_m_s2", 1e3),
        (
            f"time it enters and stays within {exp.settling_band * 1e3:g} mm [s]",
            "settling_time_s",
            1.0,
        ),  # fmt: skip
        ("peak voltage [V]", "peak_voltage_V", 1.0),
        ("peak current [A]", "peak_current_A", 1.0),
        ("current-limited fraction per joint", "saturated_fraction_current", 1.0),
        ("voltage-limited fraction per joint", "saturated_fraction_voltage", 1.0),
        ("peak feedback acceleration abs(a − ẍ_o) [m/s²]", "peak_feedback_accel_m_s2", 1.0),
    ]
    for label, key, scale in rows:
        out.append(f"| {label} | " + " | ".join(_vec(ms[n][key], scale) for n in names) + " |")
    for label, key in (
        ("saturated fraction of samples", "saturated_fraction"),
        ("contact force mean, steady [N]", "contact_force_mean_N"),
        ("contact force RMS, steady [N]", "contact_force_rms_N"),
        ("RMS of abs(f_m − f_d), steady [N]", "force_error_rms_N"),
        ("peak contact force [N]", "peak_force_N"),
        ("fraction of samples in contact", "contact_fraction"),
        ("losses of contact", "contact_losses"),
        ("work against the surface's drag [J]", "sliding_work_J"),
        ("real-time factor", "real_time_factor"),
    ):
        out.append(f"| {label} | " + " | ".join(_fmt(ms[n][key], 1, 4) for n in names) + " |")
    out.append("")

    out += ["## Figures", ""]
    captions = {
        "errors": "Position errors x̃: the whole run and the steady window",
        "voltages": "Armature voltages with the ±limit",
        "currents": "Armature currents with the ±limit",
        "torques": "Joint torques with the ±effort limit (the URDF's)",
        "kp": "Variable proportional gains K_p",
        "room": "The drives' room at each sample and the feedback bound k_max + 2√k_max it took",
        "path": "End-effector path in the x-y plane",
        "force": "Contact force magnitude against time and along the path",
        "sweep": "Coulomb-friction sweep",
        "arm": "The arm at the start, mid-run and at the end, with the desired path (dashed), "
        "the plane (grey, where there is one) and the tool frame (x, y, z: red, green, blue)",
        "animation": "The runs animated",
    }
    paper_fig = {"errors/variable": 3, "errors/constant": 4, "voltages/constant": 5,
                 "voltages/variable": 6, "kp/variable": 7}  # fmt: skip
    for key, filename in figures.items():
        kind, _, who = key.partition("/")
        caption = captions.get(kind, kind)
        tag = f" (the paper's Fig. {paper_fig[key]})" if key in paper_fig else ""
        out += [f"**{caption}{', ' + who if who else ''}**{tag}", "", f"![{key}]({filename})", ""]

    if exp.designs:
        out += _design_section(exp, summary, found.sweep)
    if found.sweep:
        out += _sweep_section(exp, found.sweep)
    if found.smoothing:
        out += _smoothing_section(found.smoothing)
    if found.sensitivity:
        out += _sensitivity_section(exp, found.sensitivity)
    if found.pressing:
        out += _pressing_section(found.pressing)
    out += _choices(exp)
    return "\n".join(out) + "\n"


_PLANT_ROWS = (
    ("steady RMS error [mm]", "steady_rms_error_m", 1e3),
    ("saturated fraction of samples", "saturated_fraction", 1.0),
    ("RMS normal-force error, steady [N]", "normal_force_error_rms_N", 1.0),
    ("steady RMS path error x − x_d [mm]", "steady_rms_path_error_m", 1e3),
    ("peak contact force [N]", "peak_force_N", 1.0),
    ("losses of contact", "contact_losses", 1.0),
    ("real-time factor", "real_time_factor", 1.0),
)


def _cell(v: Any, scale: float) -> str:
    """A metric for a table: a vector per axis, a number, or a dash when it does not apply."""
    if v is None:
        return "–"
    return _vec(v, scale) if np.ndim(v) else _fmt(v, scale, 4)


def _plants_section(exp: Experiment, ms: dict[str, Any], plants: dict[str, Any]) -> list[str]:
    """The main runs on MuJoCo beside the same controllers on varigain's compiled plant."""
    from varigain.sim.mujoco_plant import version

    model = (f"the scenario's own MJCF file (`{exp.mjcf}`)" if exp.mjcf else
             "an MJCF model varigain built from the robot's data (joints, inertias, armature, "
             "joint friction as `frictionloss`, the plane as a soft contact that yields like "
             "its spring; docs/modelling.md §10)")  # fmt: skip
    out = ["## Two plants: MuJoCo and varigain's own", "",
           f"The main runs of this report (metrics, figures, the `.npz` files) ran on MuJoCo "
           f"{version()} (`plant.engine = \"mujoco\"`), with {model}. The checks further "
           "down (sweeps, the exact model, the sensitivities) run varigain's compiled plant.",
           ""]  # fmt: skip
    if plants.get("balanced"):
        out += ["MuJoCo refuses inertia tensors whose principal moments break the triangle "
                "inequality, and the data sheet's link 3 does; both plants below ran on a copy "
                "whose offending moments are raised just enough (`mujoco_plant.balanced`).",
                ""]  # fmt: skip
    rows = plants.get("builtin", {})
    if not rows:
        return out + ["The built-in plant's runs are missing (see the checks that could not "
                      "be completed).", ""]  # fmt: skip
    names = [n for n in ms if n in rows]
    out.append("| metric | " + " | ".join(f"{n}, MuJoCo | {n}, built-in" for n in names) + " |")
    out.append("|---|" + "---|---|" * len(names))
    for label, key, scale in _PLANT_ROWS:
        cells = []
        for n in names:
            b = rows[n]
            cells += [_cell(ms[n].get(key), scale), "failed" if "failed" in b else
                      _cell(b.get(key), scale)]  # fmt: skip
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    failed = {n: rows[n]["failed"] for n in names if "failed" in rows[n]}
    out += [""] + [f"- {n} on the built-in plant: {why}" for n, why in failed.items()]
    return out + ([""] if failed else [])


def _interaction_section(exp: Experiment, ms: dict[str, Any]) -> list[str]:
    """What each controller achieves against its force target, when one is set."""
    targets = {c.name: np.asarray(c.impedance.force_target, float) for c in exp.controllers
               if c.name in ms}  # fmt: skip
    if not exp.plant.contact.enabled or not any(np.any(t != 0) for t in targets.values()):
        return []
    env = exp.plant.contact
    k = {c.name: np.diag(c.impedance.stiffness) for c in exp.controllers}
    out = ["## Interaction: the force target", "",
           f"The plane (K_m = {env.stiffness:g} N/m, D_m = {env.damping:g} N s/m, drag "
           f"coefficient mu = {env.friction:g}) and the impedance filter driven by f_m − f_d "
           "(eq. 5 with a target). The filter settles where f_m − f_d = K (x_d − x), so the "
           "steady force misses f_d by the impedance stiffness times how far the path lies "
           "from where the tool touches (K per axis: "
           + ", ".join(f"{n} {_vec(list(v))} N/m" for n, v in k.items()) + ").", "",
           "| controller | target abs(f_d) [N] | steady mean abs(f_m) [N] | RMS of abs(f_m − f_d) "
           "[N] | RMS of its normal part [N] | path error x − x_d, steady RMS [mm] | peak [N] "
           "| in contact | losses of contact | drag work [J] | saturated |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, m in ms.items():
        out.append(
            f"| {name} | {np.linalg.norm(targets[name]):.3g} | {m['contact_force_mean_N']:.3g} "
            f"| {m['force_error_rms_N']:.3g} | {m['normal_force_error_rms_N']:.3g} "
            f"| {_vec(m['steady_rms_path_error_m'], 1e3)} | {m['peak_force_N']:.3g} "
            f"| {100 * m['contact_fraction']:.1f} % | {m['contact_losses']} "
            f"| {m['sliding_work_J']:.3g} | {100 * m['saturated_fraction']:.2f} % |"
        )
    best = min(ms, key=lambda n: ms[n]["normal_force_error_rms_N"])
    out += ["", f"Closest to the target along the normal in the steady window: **{best}** "
            f"(RMS {ms[best]['normal_force_error_rms_N']:.3g} N). The full error "
            "abs(f_m − f_d) also holds the surface's drag, which a normal target does not ask "
            "for; the path error says whether the tool polished where it was sent.",
            ""]  # fmt: skip
    return out


def _design_section(exp: Experiment, summary: dict[str, Any], sweep: dict[str, Any]) -> list[str]:
    """a_max designed from the drives: what the design certified, beside the other a_max."""
    drives = exp.robot.drives
    assert drives is not None  # a design needs them
    limit = np.asarray(drives.current_limit)
    out = ["## a_max designed from the drives", "",
           "The largest a_max such that, over the region of states the loop visits (positions "
           "within the design margin of the path, the start segment and its runs; joint speeds "
           "from its own runs), no commanded acceleration |a_i| ≤ a_max,i can ask a drive for "
           "more than the utilisation times its current and voltage limits. The bound is "
           "certified over every state of the region by interval arithmetic with branch and "
           "prune (docs/modelling.md §9); the same boxes judge the scenario's own a_max. "
           "Utilisation is the worst current over the limit.", ""]  # fmt: skip
    for name, d in exp.designs.items():
        out += _design_table(name, d, limit)
        m = d.get("run") or summary["controllers"].get(name)
        label = f"{name} with the designed a_max" if "run" in d else name
        if m:
            peak = np.array(m["peak_current_A"])
            within = bool(np.all(peak <= np.array(d["current_A"]["certified"]) * (1 + 1e-9)))
            out.append(
                f"- The run of {label}: saturated in {100 * m['saturated_fraction']:.2f} % of "
                f"the samples; peak current ({_vec(list(peak))}) A, within the certified worst "
                f"case: {_yes(within)}; steady RMS error ({_vec(m['steady_rms_error_m'], 1e3)}) "
                f"mm. The design's own check run stayed "
                f"{100 * d['check']['states_inside_region']:.1f} % inside the region."
            )
            for other, mo in summary["controllers"].items():
                ratio = np.array(m["steady_rms_error_m"]) / np.array(mo["steady_rms_error_m"])
                out.append(f"- Steady RMS error of {label} over {other}'s: "
                           f"({_vec(list(ratio), 1, 2)}) on {_axes(exp)}.")  # fmt: skip
        for other, g in d.get("given", {}).items():
            worst = max(g["current_utilisation"]["certified"])
            out.append(
                f"- {other}'s own a_max: its certified worst current reaches {worst:.2g} times "
                "a limit"
                + (
                    " — no guarantee that the drives never saturate: its runs stay out of "
                    "saturation only while the law commands less than its bound"
                    if worst > 1
                    else ", within the limits"
                )
                + "."
            )
        out.append("")
        if d.get("sweep") and sweep:
            out += _designed_sweep(exp, label, d["sweep"], sweep)
    return out


def _design_table(name: str, d: dict[str, Any], limit: np.ndarray) -> list[str]:
    def row(who: str, a: list[float], cur: dict[str, list[float]]) -> str:
        c, s = np.array(cur["certified"]), np.array(cur["sampled"])
        return (f"| {who}: ({_vec(a, 1, 3)}) | ({_vec(list(c))}) | "
                f"({_vec(list(c / limit), 1, 2)}) | ({_vec(list(s))}) | "
                f"({_vec(list(s / limit), 1, 2)}) |")  # fmt: skip

    out = [
        f"**{name}**: designed a_max = ({_vec(d['a_max_m_s2'], 1, 4)}) m/s², k_max = "
        f"({_vec(d['k_max_m_s2'], 1, 3)}) m/s², v_0 = ({_vec(d['v0_m_s'], 1, 3)}) m/s; margin "
        f"{d['region']['margin_m']:g} m, utilisation {d['spec']['utilisation']:g}, contact "
        f"force up to {d['spec']['max_force_N']:g} N; certified scale "
        f"{d['scale']['certified']:.4g} against {d['scale']['sampled']:.4g} sampled "
        f"(tightness {d['scale']['tightness']:.2f}); binding joint {d['binding']['joint']}"
        f"{' (from the cache)' if d.get('cached') else ''}.", "",
        "| a_max [m/s²] | worst current, certified [A] | utilisation, certified | "
        "worst current, sampled [A] | utilisation, sampled |", "|---|---|---|---|---|",
        row("designed", d["a_max_m_s2"], d["current_A"]),
    ]  # fmt: skip
    for other, g in d.get("given", {}).items():
        out.append(row(f"{other} (the scenario's)", g["a_max_m_s2"], g["current_A"]))
    return out + [""]


def _designed_sweep(exp: Experiment, label: str, designed: dict[str, Any],
                    sweep: dict[str, Any]) -> list[str]:  # fmt: skip
    """The Coulomb sweep with the designed a_max, beside the scenario's controllers."""
    scales = designed["coulomb_scales"]
    (row,) = designed["controllers"].values()
    base = sweep["controllers"]
    out = ["With the designed a_max, over the same Coulomb scales (steady RMS error [mm], "
           "saturated fraction):", "",
           "| coulomb_scale | " + " | ".join(f"{n} RMS [mm]" for n in base)
           + f" | {label} RMS [mm] | {label} sat. |",
           "|---|" + "---|" * (len(base) + 2)]  # fmt: skip

    def rms(r: dict[str, Any], k: int) -> str:
        return "failed" if r["failed"][k] else _vec(r["steady_rms_error_m"][k], 1e3)

    for k, sc in enumerate(scales):
        sat = "failed" if row["failed"][k] else _fmt(row["saturated_fraction"][k], 1, 3)
        out.append(f"| {sc:g} | " + " | ".join(rms(r, k) for r in base.values())
                   + f" | {rms(row, k)} | {sat} |")  # fmt: skip
    out.append("")
    for n, r in base.items():
        better = [
            sc for k, sc in enumerate(scales)
            if not row["failed"][k] and not r["failed"][k]
            and np.all(np.array(row["steady_rms_error_m"][k])
                       < np.array(r["steady_rms_error_m"][k]))
        ]  # fmt: skip
        out.append(
            f"- {label} has a smaller steady RMS error than {n} on every axis at "
            + (", ".join(f"{s:g}" for s in better) if better else "no Coulomb scale")
            + f" (of {', '.join(f'{s:g}' for s in scales)})."
        )
    return out + [""]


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
    out += _sweep_sentences(exp, sweep)
    for n in names:
        for s, failed in zip(sweep["coulomb_scales"], sweep["controllers"][n]["failed"],
                             strict=True):  # fmt: skip
            if failed:
                out.append(f"- coulomb_scale = {s:g}: {failed}.")  # the message names the run
    out.append("")
    return out


def _sweep_sentences(exp: Experiment, sweep: dict[str, Any]) -> list[str]:
    """Where the variable-gain advantage holds, shrinks or reverses, in words from the numbers."""
    rows = sweep["controllers"]
    scales = sweep["coulomb_scales"]
    out = []
    if 0.0 in scales:
        k = scales.index(0.0)
        alone = "; ".join(
            f"{n} ({_vec(r['steady_rms_error_m'][k], 1e3)}) mm" for n, r in rows.items()
            if not r["failed"][k]
        )  # fmt: skip
        out.append(f"- Without friction (coulomb_scale 0) the steady errors are the zero-order "
                   f"hold's residual alone: {alone}.")  # fmt: skip
    for v in (c for c in exp.controllers if c.gains.kind == SATURATING):
        for c in (c for c in exp.controllers if c.gains.kind == CONSTANT):
            for i, axis in enumerate(AXES[a] for a in exp.task.rows):
                ratios = []
                for k, scale in enumerate(scales):
                    a, b = rows[c.name]["steady_rms_error_m"][k][i], rows[v.name][
                        "steady_rms_error_m"][k][i]  # fmt: skip
                    if a is None or b is None or math.isnan(a) or math.isnan(b) or b == 0:
                        continue
                    ratios.append((scale, a / b))
                if not ratios:
                    continue
                better = [s for s, r in ratios if r > 1]
                worse = [s for s, r in ratios if r <= 1]
                best = max(ratios, key=lambda x: x[1])
                text = (f"- On {axis}, {c.name}'s steady RMS error over {v.name}'s: "
                        + ", ".join(f"{r:.2g} at {s:g}" for s, r in ratios))  # fmt: skip
                if not worse:
                    text += f"; {v.name} is better at every scale, most at {best[0]:g}."
                elif not better:
                    text += f"; {v.name} is not better at any scale."
                else:
                    listed = [", ".join(f"{s:g}" for s in group) for group in (better, worse)]
                    text += f"; {v.name} is better at {listed[0]} and not at {listed[1]}."
                out.append(text)
    return out + ([""] if out else [])


def _smoothing_section(sm: dict[str, Any]) -> list[str]:
    names = list(sm["controllers"])
    out = ["## Does the friction's smoothing matter? (convergence)", "",
           "The Coulomb friction's sign is smoothed as tanh(q̇/v_s). Steady RMS error [mm] "
           "at each smoothing scale v_s [rad/s]; the scenario's own is marked. Each scale "
           "runs at the RK4 steps per period its own stiffness asks for (unless the scenario "
           "fixes the step): a steeper sign is a stiffer plant.", "",
           "| v_s [rad/s] | RK4 steps | " + " | ".join(f"{n} RMS [mm]" for n in names) + " |",
           "|---|---|" + "---|" * len(names)]  # fmt: skip
    steps = sm["substeps"]
    for k, v in enumerate(sm["scales"]):
        cells = []
        for n in names:
            row = sm["controllers"][n][k]
            cells.append(
                row["failed"] if "failed" in row else _vec(row["steady_rms_error_m"], 1e3)
            )
        mark = " (this run)" if v == sm["default"] else ""
        out.append(f"| {v:g}{mark} | {steps[k]} | " + " | ".join(cells) + " |")
    ok = sm["converged_by_controller"]
    verdicts = "; ".join(f"{n}: {100 * c:.3g} %, "
                         + ("converged" if ok[n] else "**not converged**")
                         for n, c in sm["change_by_controller"].items())  # fmt: skip
    out += ["", f"From the scenario's v_s = {sm['default']:g} rad/s to a tenth of it, the "
            "largest change of a steady RMS error on any axis, law by law (criterion: at most "
            f"{100 * sm['tolerance']:g} %): {verdicts}. "
            f"Converged: {_yes(sm['converged'])}."]  # fmt: skip
    if not sm["converged"]:
        out.append(f"A law that has not converged keeps the friction's smoothing in its steady "
                   f"error: read its numbers with the change above, or run with "
                   f"plant.friction.velocity_scale = {sm['default'] / 10:g} (the RK4 steps "
                   "follow the steeper sign).")  # fmt: skip
    return out + [""]


def _sensitivity_section(exp: Experiment, sens: dict[str, Any]) -> list[str]:
    table = sens["choices"]
    base = table["as run"]
    names = list(base)
    out = ["## Which modelling choices move the result", "",
           "Each row changes one choice from the run above and gives the steady RMS errors "
           f"{_axes(exp)} [mm] and the largest change on any axis against this run:", "",
           "| choice | " + " | ".join(f"{n} RMS [mm] | {n} change" for n in names) + " |",
           "|---|" + "---|---|" * len(names)]  # fmt: skip
    for label, rows in table.items():
        cells = []
        for n in names:
            row = rows.get(n)
            if row is None:
                cells += ["(unchanged)", ""]
            elif "failed" in row:
                cells += [row["failed"], ""]
            else:
                a = np.array(row["steady_rms_error_m"])
                b = np.array(base[n]["steady_rms_error_m"])
                change = float(np.max(np.abs(a - b) / np.maximum(b, 1e-15)))
                cells += [_vec(list(a), 1e3), "" if label == "as run" else f"{100 * change:.3g} %"]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def _pressing_section(p: dict[str, Any]) -> list[str]:
    out = ["## The plane a few millimetres above the path", "",
           f"With the plane {p['offset_m'] * 1e3:g} mm above the desired path the tool presses "
           "into it from t = 0. The impedance filter's acceleration ẍ_a enters the commanded "
           "acceleration through ẍ_o = ẍ_d − ẍ_a, outside the saturating gains: the bounded-gain "
           "guarantee covers the feedback part only. `impedance.max_acceleration` bounds ẍ_a "
           "(docs/modelling.md §2); eq. (11) then counts that bound in ẍ_0, so that "
           "|a| ≤ max|ẍ_d| + a_b + k_max + 2√k_max = a_max holds for every state. Each case below "
           "runs both ways.", "",
           "| case | controller | saturated | first saturation [s] | peak \\|ẍ_a\\| [m/s²] "
           "| peak \\|a\\| [m/s²] | its bound [m/s²] | peak force [N] | steady mean force [N] "
           "| steady RMS error [mm] |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    failed: list[str] = []
    verdicts: list[str] = []
    for label, rows in p["runs"].items():
        for name, row in rows.items():
            if "failed" in row:
                failed.append(f"- {label}, {name}: the run failed: {row['failed']}")
                continue
            first = row["first_saturation_s"]
            bound = row.get("accel_bound_m_s2")
            if "room_negative_samples" in row:
                words = (f"the drives' room at each sample; ẍ_o alone outside it in "
                         f"{row['room_negative_samples']} sample(s)")  # fmt: skip
            elif bound is None:
                words = "none (constant gains)"
            else:
                words = f"({_vec(bound, 1, 3)})" + ("" if row["xdd0_is_a_bound"] else
                                                   ", not kept: ẍ_a is unbounded")  # fmt: skip
                if row["xdd0_is_a_bound"]:
                    within = all(a <= b * (1 + 1e-12) for a, b in
                                 zip(row["peak_accel_cmd_m_s2"], bound, strict=True))  # fmt: skip
                    verdicts.append(
                        f"- {name} with ẍ_a bounded: peak |a| within a_max on every axis: "
                        f"{_yes(within)}; a drive saturated: "
                        f"{_yes(row['saturated_fraction'] > 0)}."
                    )
            out.append(
                f"| {label} | {name} | {_fmt(row['saturated_fraction'], 1, 3)} "
                f"| {'—' if first is None else f'{first:.3f}'} "
                f"| {row['peak_xdd_adj_m_s2']:.3g} | ({_vec(row['peak_accel_cmd_m_s2'], 1, 3)}) "
                f"| {words} | {row['peak_force_N']:.1f} | {row['steady_force_mean_N']:.2f} "
                f"| ({_vec(row['steady_rms_error_m'], 1e3)}) |"
            )
    out += ["", *verdicts] if verdicts else []
    out += ["", *failed] if failed else []
    out.append("")
    return out


def _drives_line(d: Any, gear: np.ndarray) -> str:
    if d.torque_only:
        effort = np.asarray(d.current_limit) * np.asarray(d.torque_constant) * np.abs(gear)
        return (f"- Drives: the robot's data have only effort limits ({_vec(list(effort))} N·m): "
                "the drive model clips the joint torque there and has no voltage limit (its "
                "voltages and currents are not a motor's).")  # fmt: skip
    return (f"- Drives: Km = {_vec(list(d.torque_constant))} N·m/A, R = "
            f"{_vec(list(d.resistance))} Ω (assumed), current limit "
            f"{_vec(list(d.current_limit))} A, voltage limit {_vec(list(d.voltage_limit))} V; "
            "inductance neglected.")  # fmt: skip


def _choices(exp: Experiment) -> list[str]:
    d = exp.plant.robot.drives
    assert d is not None
    q0 = np.degrees(exp.q0)
    out = ["## Modelling choices", "",
           "Every value of the scenario as run (after `--set` overrides):", "",
           "| key | value |", "|---|---|"]  # fmt: skip
    for key, value in exp.listing():
        out.append(f"| `{key}` | `{value}` |")
    for name, kmax in exp.kmax.items():
        out.append(f"| k_max of `{name}` from eq. (11) [m/s²] | `{_vec(kmax, 1, 5)}` |")
    out += [
        "",
        "Fixed by the model (varigain's `docs/modelling.md` gives the reasons):",
        "",
        f"- Robot: {exp.robot.description}; gravity {exp.robot.gravity_vector.tolist()} m/s²; "
        "motor armature G²·Jm in M.",
        f"- Start q0 = ({_vec(list(q0), 1, 5)}) deg ("
        f"{'closed-form' if exp.robot.ik is not None else 'numerical, damped least-squares'} "
        "IK), at rest.",
        "- Eq. (10) read as K_v,i = 2·sqrt(k_p,i·P_i(x̃_i))·σ(ẋ̃_i/v_0)/(ẋ̃_i/v_0): as printed it "
        "is dimensionally inconsistent and singular at x̃_i = 0.",
        "- Controller: eq. (4) in joint form τ = M J⁻¹(a − J̇q̇) + C q̇ + g + Jᵀ f_m; no friction "
        "term (friction is the unmodelled dynamics).",
        "- Impedance filter eq. (5) discretised exactly (zero-order hold on f_m).",
        "- Plant friction: motor-side Coulomb (Tc+, Tc−) and viscous B mapped through the gear, "
        f"sign smoothed as tanh(q̇/v_s) with v_s = {exp.plant.friction.velocity_scale:g} rad/s, "
        f"Tc+ or Tc− picked by the {exp.plant.friction.direction}'s direction of motion.",
        "- Variable gains: v_0 of eq. (10) is √(k_max/k_p) unless the scenario gives it, so that "
        "|a − ẍ_o| ≤ k_max + 2√k_max = a_max − ẍ_0 for every state (eq. 11).",
        _drives_line(d, exp.robot.gear),
        _integration_line(exp),
        "",
    ]
    return out


def _integration_line(exp: Experiment) -> str:
    """The RK4 steps per period, and why: the plant's stiffness at the start, or the scenario."""
    st = plant_stiffness(exp.plant, exp.q0, exp.settings, exp.controllers)
    k, h = exp.settings.plant_substeps, exp.settings.control_period
    hl = h / k * st.total
    if exp.step_fixed:
        why = "as the scenario fixes"
    elif not hl <= HL_TARGET:  # the plant asks more than the automatic choice takes
        why = (f"capped at {AUTO_MOST}: h·|λ| ≤ {HL_TARGET:g} would take more, and RK4 is "
               "inaccurate above it; set simulation.plant_substeps to refine")  # fmt: skip
    else:
        why = f"the fewest with h·|λ| ≤ {HL_TARGET:g}"
    return (
        f"- Integration: classical Runge-Kutta 4, {k} step(s) per control period of "
        f"{h:g} s ({why}; h·|λ| = {hl:.3g}, from the plant's fastest rate at rest at the "
        f"start: |λ| = {st.total:.4g} 1/s, friction {st.friction:.4g}, contact "
        f"{st.contact:.4g}), torque held between samples."
    )
