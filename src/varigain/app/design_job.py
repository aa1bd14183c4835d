"""The ``varigain design`` job: a scenario in; design.json, design.md and a figure out.

For one saturating-gain controller of the scenario: a search over runs of the law finds the
self-consistent scale (the region's joint speeds are those of the run with the designed a_max,
:mod:`varigain.design.region`), :func:`varigain.design.design` certifies it, and a run with
that a_max checks the claim (should that run leave the region, the design is repeated on the
states of every run so far): no drive saturates, the simulated peak current and voltage of
every joint are at or below the certified worst case, and the simulated states stayed inside
the region (a run that leaves it is reported as such: the certificate then says nothing about
it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from varigain._numerics import rounded
from varigain.app import runner
from varigain.control.gains import SATURATING
from varigain.design import Design, NoRoom, Plan, design, floor, plan
from varigain.errors import ConfigError, OutputError
from varigain.output import files, folders, plots
from varigain.scenario import Experiment
from varigain.sim.result import Result
from varigain.sim.simulate import simulate

Progress = Callable[[str], None]
#: Designs at most this many times, each on the states of every run so far.
DESIGN_ROUNDS = 3
#: Runs of the search for the self-consistent scale (its precision: 2^-(steps - 1) of the top).
SEARCH_STEPS = 5


def pick(exp: Experiment, name: str | None) -> Any:
    """The controller to design for: ``name``, or the first saturating one with a constant a_max.

    A drives law (``a_max = "drives"``) only when named: its design is its floor.
    """
    wanted = [c for c in exp.controllers if c.gains.kind == SATURATING]
    if name is not None:
        wanted = [c for c in wanted if c.name == name]
    else:
        wanted = [c for c in wanted if c.room is None]
    if not wanted:
        names = ", ".join(c.name for c in exp.controllers if c.gains.kind == SATURATING)
        raise ConfigError(
            "design: needs a controller with saturating gains"
            + (f" named {name!r}" if name else " and a constant a_max")
            + f"; the scenario {exp.name!r} has {names or 'none'}"
        )
    return wanted[0]


def run_design(
    exp: Experiment,
    controller: str | None,
    progress: Progress,
    given: dict[str, np.ndarray] | None = None,
) -> tuple[Design, dict[str, Any], Result]:
    """The design for a controller of ``exp`` and its check by simulation.

    The region's joint speeds come from a simulation, but which one? A faster a_max moves
    faster, and faster joints leave the drives less room (back-EMF, velocity terms), so the
    design must hold for the run it designs. The job searches the self-consistent scale: the
    largest s whose own run's region the samples say allows s (bisection, SEARCH_STEPS runs;
    the path's own speeds give the bracket's top). The certificate then needs to reach that
    s; the scale used is the smaller of the two, and a run with it checks the claim. Should
    that run leave the region after all, the design is repeated on every run so far (at most
    DESIGN_ROUNDS times). ``given``: a_max to judge on the certificate's boxes, by name (by
    default every saturating controller's the scenario gives as numbers).
    """
    c = pick(exp, controller)
    if c.room is not None:
        raise ConfigError(f"design: controllers.{c.name}.a_max is 'drives', which has no "
                          "constant a_max: run_floor certifies its floor")  # fmt: skip
    m = exp.task.dimension
    ratio = exp.a_max_given.get(c.name, np.ones(m))
    spec, start, branch = exp.design, exp.start, exp.branch

    def plan_on(visited: tuple[np.ndarray, np.ndarray] | None) -> Plan:
        return plan(exp.robot, exp.trajectory, start, exp.settings.horizon, branch, ratio,
                    exp.xdd0, spec, visited, task=exp.task)  # fmt: skip

    def run_with(a_max: np.ndarray) -> Result:
        designed = exp.with_a_max(c.name, a_max)
        (cd,) = designed.controllers
        return simulate(designed.plant, cd, designed.trajectory, designed.q0, designed.settings)

    progress(f"  the path's own speeds: the top of the search for {c.name}'s a_max ...")
    top = plan_on(None)
    offset, direction = top.direction
    lo, hi = 0.0, top.sampled_scale
    best: tuple[Plan, Result] | None = None
    accepted: list[tuple[np.ndarray, np.ndarray]] = []
    for step in range(SEARCH_STEPS):
        s = hi if step == 0 else 0.5 * (lo + hi)
        res = run_with(offset + s * direction)
        try:
            p = plan_on((res.q, res.qd))
            allowed, why = p.sampled_scale, f"leaves room for {p.sampled_scale:.4g}"
        except ConfigError as exc:  # its region out of reach, or no room at all: too fast
            allowed, why = -np.inf, str(exc).removeprefix("design: ")
        progress(f"  search {step + 1}/{SEARCH_STEPS}: a run with scale {s:.4g} {why}")
        if allowed >= s:
            lo, best = s, (p, res)
            accepted.append((res.q, res.qd))
            if step == 0:
                break
        else:
            hi = s
    if best is None:
        raise ConfigError(
            f"design: no self-consistent a_max: even a run with scale {hi:.3g} fails its own "
            f"region ({why}); a smaller design.margin, a slower path or stronger drives"
        )
    p, res = best
    if given is None:  # every saturating controller's a_max the scenario gives as numbers
        given = {k.name: exp.a_max_given[k.name] for k in exp.controllers
                 if k.gains.kind == SATURATING and k.name in exp.a_max_given}  # fmt: skip
    # the certificate's scale may come out below the search's: its run is then slower, and
    # its path lies between those of the slower runs the search accepted, so the region
    # holds them all
    visited = (np.concatenate([v[0] for v in accepted]), np.concatenate([v[1] for v in accepted]))
    if len(accepted) > 1:
        p = plan_on(visited)
    cap = lo
    for attempt in range(1, DESIGN_ROUNDS + 1):
        progress(f"  certificate over the region of that run (round {attempt}) ...")
        d = design(exp.robot, p, c.gains.kp, exp.xdd0, spec, cap, progress, given)
        progress(f"  certified a_max = ({', '.join(f'{v:.4g}' for v in d.a_max)}) m/s^2 "
                 f"in {d.seconds:.1f} s; checking it by simulation ...")  # fmt: skip
        if d.scale != cap:
            res = run_with(d.a_max)
        inside = d.region.holds(res.q, res.qd)
        if inside.all():
            break
        visited = (np.concatenate([visited[0], res.q]), np.concatenate([visited[1], res.qd]))
        p, cap = plan_on(visited), d.scale
    peak_i = np.abs(res.current).max(axis=0)
    peak_v = np.abs(res.voltage).max(axis=0)
    check = {
        "saturated": bool(res.saturated.any()),
        "peak_current_A": peak_i.tolist(), "peak_voltage_V": peak_v.tolist(),
        "current_within_certified": bool(np.all(peak_i <= d.current * (1 + 1e-9))),
        "voltage_within_certified": bool(np.all(peak_v <= d.voltage * (1 + 1e-9))),
        "states_inside_region": float(inside.mean()),
        "first_outside_s": None if inside.all() else float(res.t[~inside][0]),
        "design_rounds": attempt, "self_consistent_scale": lo,
    }  # fmt: skip
    return d, check, res


def run_floor(exp: Experiment, c: Any, progress: Progress) -> tuple[floor.Floor, dict[str, Any],
                                                                      Result]:  # fmt: skip
    """The certified floor of a drives law's room (:mod:`varigain.design.floor`), and its check.

    The region's joint speeds are those of the law's own run on the scenario's plant (its
    k_max follows the drives, so there is no scale to search); that run then checks the
    claim on every sample the certificate covers.
    """
    law = c.room
    spec = replace(exp.design, utilisation=law.utilisation)
    start, branch = exp.start, exp.branch
    progress(f"  a run of {c.name} for the region's joint speeds ...")
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    around = floor.centre_bound(law, exp.xdd0, exp.disturbance)
    try:
        p = plan(exp.robot, exp.trajectory, start, exp.settings.horizon, branch, law.shape,
                 exp.xdd0, spec, (res.q, res.qd), around=around, task=exp.task)  # fmt: skip
    except NoRoom as exc:
        why = str(exc).removeprefix("design: ").removesuffix("; no a_max > 0 exists")
        peak = np.abs(res.qd).max(axis=0)
        raise ConfigError(
            f"design: the drives law {c.name} has no certified floor over the region of its "
            f"run (joint speeds up to {rounded(peak)} rad/s): {why}. A planned approach "
            "(trajectory.approach = a duration [s]) keeps the opening transient slow; a "
            "smaller design.margin or design.max_force narrows what must be held"
        ) from None
    progress("  certificate of the room over the region of that run ...")
    f = floor.certify_floor(exp.robot, p, law, spec, progress)
    progress(f"  certified floor s_min = {f.s_min:.4g} m/s^2 in {f.seconds:.1f} s")
    return f, floor.coverage(f, res), res


def write_floor(claim: folders.Claim, exp: Experiment, f: floor.Floor, check: dict[str, Any],
                res: Result, command: str) -> Path:  # fmt: skip
    """design.json, design.md and room.png for a drives law, committed."""
    doc = {"scenario": exp.name, "controller": res.controller, **f.as_dict(), "check": check}
    title = f"{exp.name}: the room of {res.controller} and its certified floor"
    fig = plots.room_figure(res, title, floor=f.shape * max(f.s_min, 0.0))
    text = floor_summary(exp, f, check, command, res.controller)
    return _commit(claim, exp, doc, ("room.png", fig), text, res, command)


def _commit(claim: folders.Claim, exp: Experiment, doc: dict[str, Any], figure: tuple[str, Any],
            text: str, res: Result, command: str) -> Path:  # fmt: skip
    """A design's folder written whole and committed.

    design.json, the figure (its file name and the matplotlib figure), design.md, and
    design.html with the check run's replay.
    """
    try:
        files.create(claim.tmp / "design.json", folders.strict_json(doc))
        plots.save(figure[1], claim.tmp / figure[0])
        files.create(claim.tmp / "design.md", text)
        runner.write_pages(exp, {res.controller: res}, text, claim.tmp, "design")
        return claim.commit({"scenario": exp.name, "command": command})
    except OSError as exc:
        raise OutputError(f"cannot write the design to {claim.out}: "
                          f"{exc.strerror or exc}") from None  # fmt: skip


def floor_table(f: floor.Floor, check: dict[str, Any]) -> list[str]:
    """The terminal lines of a drives law's design."""
    small = check["smallest_room_covered_m_s2"]
    return [
        f"certified room s_min = {f.s_min:.4g} m/s^2 (samples: {f.sampled:.4g}); k_max floor "
        f"{_v(f.kmax)} m/s^2",
        f"the run: {100 * check['covered']:.1f} % of its samples covered, smallest room there "
        + ("-" if small is None else f"{small:.4g}")
        + " m/s^2, saturated: "
        + ("yes" if check["saturated"] else "no"),
    ]


def floor_summary(exp: Experiment, f: floor.Floor, check: dict[str, Any], command: str,
                  controller: str) -> str:  # fmt: skip
    """design.md for a drives law: its certified floor, what it assumes, and the run's check."""
    reg, cert = f.plan.region, f.certificate
    yes = {True: "yes", False: "no"}
    small = check["smallest_room_covered_m_s2"]
    out = [
        f"# The drives law's certified floor: {exp.name}, controller {controller}", "",
        f"Command: `{command}`", "",
        f"- certified: at every state of the region the drives leave the law a room "
        f"s* ≥ s_min = **{f.s_min:.4g} m/s²** (box shape w = {_v(f.shape, 3)}) around every "
        f"feed-forward |ẍ_o − d̂| ≤ c_0 = {_v(f.centre)} m/s², with every axis of the contact "
        f"force up to {f.spec.max_force:g} N, within {f.spec.utilisation:g} of every drive's "
        "current and voltage limits",
        f"- so k_max never falls below {_v(f.kmax)} m/s² there (eq. 11 on w s_min, as the law "
        "caps it)" if f.s_min > 0 else
        "- no positive floor: somewhere in the region the reference's own torque may not fit; "
        "the law then holds its k_max and may saturate",
        f"- the samples allow {f.sampled:.4g} m/s² (tightness "
        + (f"{f.s_min / f.sampled:.3f}" if f.sampled > 0 else "-")
        + f"); binding: joint {f.binding_joint + 1} in the box q ∈ "
        f"{np.round(f.binding_box, 4).tolist()} rad; {len(cert.boxes)} boxes after "
        f"{cert.rounds} bisection rounds, "
        f"{'converged' if cert.converged else 'box budget reached'}, {f.seconds:.1f} s",
        f"- region: margin {reg.margin:g} m around the path, the start segment and the run, "
        f"{len(reg.boxes)} joint boxes, joint speeds up to {_v(reg.qd_max.max(axis=0), 3)} rad/s "
        "(" + ("from design.max_speed" if f.spec.max_speed is not None
               else "from the law's own run on the scenario's plant") + ")",
        "", "## What it assumes, and the run that checks it", "",
        "The positions are enclosed rigorously. The joint speeds come from the law's own run: a "
        "plant with less friction or an unknown payload may move faster and leave the region, "
        "and the certificate says nothing about a state outside it. The feed-forward bound c_0 "
        "is the path's peak, plus the impedance filter's bound where it has one, plus "
        "design.disturbance (by default the observer's clip, disturbance_bound) where the law "
        "has an observer. The paper's filter has no bound of its own, so a large contact "
        "force can take ẍ_o past c_0, and so can an estimate d̂ beyond design.disturbance.", "",
        "| along the run | |", "|---|---|",
        f"| states inside the region | {100 * check['states_inside_region']:.1f} % |",
        f"| measured force within {f.spec.max_force:g} N on every axis | "
        f"{100 * check['force_within_max_force']:.1f} % |",
        f"| feed-forward within c_0 | {100 * check['centre_within_bound']:.1f} % |",
        f"| samples covered (all three) | {100 * check['covered']:.1f} % |",
        "| smallest room on the covered samples [m/s²] | "
        + ("-" if small is None else f"{small:.4g}") + " |",
        f"| smallest room on the whole run [m/s²] | {check['smallest_room_m_s2']:.4g} |",
        f"| room ≥ s_min wherever covered | **{yes[check['room_at_least_s_min']]}** |",
        f"| k_max ≥ its floor up to the first uncovered sample | "
        f"**{yes[check['kmax_at_least_floor']]}** |",
        f"| a drive saturated | **{yes[check['saturated']]}** |",
        "", "![room and floor](room.png)", "",
        f"Method: {f.as_dict()['method']}.", "",
    ]  # fmt: skip
    if check["first_uncovered_s"] is not None:
        out.insert(-4, f"\nThe first sample outside the certificate's assumptions is at "
                       f"t = {check['first_uncovered_s']:.3f} s.")  # fmt: skip
    return "\n".join(out)


def write(
    claim: folders.Claim,
    exp: Experiment,
    d: Design,
    check: dict[str, Any],
    res: Result,
    command: str,
) -> Path:
    """design.json, design.md and utilisation.png into a claimed results folder, committed."""
    doc = {"scenario": exp.name, **d.as_dict(), "check": check}
    drives = exp.robot.drives
    assert drives is not None  # the design refused a robot without drives
    limits = np.vstack([drives.current_limit, drives.voltage_limit])
    title = f"{exp.name}: drive utilisation with the designed a_max"
    fig = plots.utilisation_figure(res, d.current, d.voltage, limits, title)
    return _commit(claim, exp, doc, ("utilisation.png", fig), summary(exp, d, check, command),
                   res, command)  # fmt: skip


def _v(x: Any, digits: int = 4) -> str:
    return "(" + ", ".join(f"{float(v):.{digits}g}" for v in x) + ")"


def table(d: Design) -> list[str]:
    """The terminal table: per joint, certified and sampled worst current and voltage."""
    assert d.region is not None
    lines = [f"{'joint':>5} {'I cert [A]':>11} {'I samp [A]':>11} {'V cert [V]':>11} "
             f"{'V samp [V]':>11}"]  # fmt: skip
    for j in range(len(d.current)):
        lines.append(f"{j + 1:>5} {d.current[j]:>11.3f} {d.sampled_current[j]:>11.3f} "
                     f"{d.voltage[j]:>11.2f} {d.sampled_voltage[j]:>11.2f}")  # fmt: skip
    return lines


def summary(exp: Experiment, d: Design, check: dict[str, Any], command: str) -> str:
    """design.md: what was designed, how tight, and what the simulation says."""
    reg, cert = d.region, d.certificate
    out = [
        f"# Drive-based design of a_max: {exp.name}", "",
        f"Command: `{command}`", "",
        f"- designed a_max = {_v(d.a_max)} m/s², k_max = {_v(d.k_max)} m/s² (eq. 11 with "
        f"ẍ_0 = {_v(d.xdd0)} m/s²), v_0 = {_v(d.v0)} m/s",
        ("- objective: the largest equal margin a_max − ẍ_0 on every axis (the smallest k_max "
         "as large as it can be)" if d.spec.objective == "balanced" else
         f"- objective: the largest a_max in the ratio {_v(d.ratio, 3)}")
        + f" such that every drive stays within {d.spec.utilisation:g} of its current and "
        "voltage limits",
        f"- certified scale {d.scale:.4g} against {d.sampled_scale:.4g} from the samples "
        f"(tightness {d.scale / d.sampled_scale:.3f}); {len(cert.boxes)} boxes after "
        f"{cert.rounds} bisection rounds, "
        f"{'converged' if cert.converged else 'box budget reached'}, {d.seconds:.1f} s",
        f"- binding: joint {d.binding_joint + 1}, in the box q ∈ "
        f"{np.round(d.binding_box, 4).tolist()} rad",
        f"- condition number of J over the samples: {d.condition[0]:.3g} to {d.condition[1]:.3g}",
        f"- region: margin {reg.margin:g} m around the path, the start segment and the runs, "
        f"{len(reg.boxes)} joint boxes, joint speeds up to {_v(reg.qd_max.max(axis=0), 3)} rad/s "
        "(" + ("from design.max_speed" if d.spec.max_speed is not None
               else "from the law's own runs") + ")",
        "", "| joint | certified worst current [A] | sampled [A] | certified worst voltage [V] "
        "| sampled [V] | simulated peak current [A] | simulated peak voltage [V] |",
        "|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for j in range(len(d.current)):
        out.append(f"| {j + 1} | {d.current[j]:.3f} | {d.sampled_current[j]:.3f} | "
                   f"{d.voltage[j]:.2f} | {d.sampled_voltage[j]:.2f} | "
                   f"{check['peak_current_A'][j]:.3f} | "
                   f"{check['peak_voltage_V'][j]:.2f} |")  # fmt: skip
    inside = check["states_inside_region"]
    out += [
        "", "## The claim, by simulation", "",
        "With the designed a_max: a drive saturated: "
        f"**{'yes' if check['saturated'] else 'no'}**; "
        f"every simulated peak current within the certified worst case: "
        f"**{'yes' if check['current_within_certified'] else 'no'}**, voltage: "
        f"**{'yes' if check['voltage_within_certified'] else 'no'}**; states inside the region: "
        f"{100 * inside:.1f} %"
        + ("" if inside == 1.0 else f" (first outside at t = {check['first_outside_s']:.3f} s: "
           "the certificate does not cover the run from there)") + ".",
        "", "![drive utilisation](utilisation.png)", "",
        f"Method: {d.as_dict()['method']}. The velocity part of the region is estimated from "
        "runs of the law with the designed a_max (as the paper suggests for a_max itself); the "
        "positions and everything computed over them are enclosed rigorously.", "",
    ]  # fmt: skip
    return "\n".join(out)
