"""Run an experiment end to end: simulations, sweep, checks, figures, report, files.

Outputs go to a temporary folder beside the destination and are moved into place only when
everything has been written, so a failed or interrupted run never leaves a half-written
results folder, and an existing folder is replaced only with ``force``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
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
    for scale in exp.sweep_scales:
        plant = replace(exp.plant, friction=replace(exp.plant.friction, coulomb_scale=scale))
        for c in exp.controllers:
            try:
                res = simulate(plant, c, exp.trajectory, exp.q0, exp.settings)
                s = _steady(res, exp)
                rows[c.name]["steady_rms_error_m"].append(s["steady_rms_error_m"])
                rows[c.name]["saturated_fraction"].append(s["saturated_fraction"])
                rows[c.name]["failed"].append("")
            except SimulationError as exc:
                m = len(exp.robot.task_axes)
                rows[c.name]["steady_rms_error_m"].append([float("nan")] * m)
                rows[c.name]["saturated_fraction"].append(float("nan"))
                rows[c.name]["failed"].append(str(exc))
        progress(f"  sweep coulomb_scale = {scale:g} done")
    return {"coulomb_scales": list(exp.sweep_scales), "controllers": rows}


def exact_model_check(exp: Experiment, progress: Progress) -> dict[str, Any]:
    """Proposition 1 with the model exact (no friction, no drive limits).

    Runs each controller at the scenario's control period and at 1/10 and 1/100 of it: the
    residual error of the zero-order hold shrinks with dt, and the Lyapunov function of
    eq. (15) rises between samples by amounts that shrink with dt too.
    """
    plant = replace(
        exp.plant,
        friction=replace(exp.plant.friction, coulomb_scale=0.0, viscous_scale=0.0),
        drive_limits=False,
    )
    out: dict[str, Any] = {}
    base = exp.settings.control_period
    periods = [base, base / 10.0, base / 100.0]
    for c in exp.controllers:
        rows = []
        for dt in periods:
            settings = replace(exp.settings, control_period=dt)
            res = simulate(plant, c, exp.trajectory, exp.q0, settings)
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
        progress(f"  exact-model check of {c.name} done")
    return out


def pressing_check(exp: Experiment, progress: Progress, offset: float = 0.003) -> dict[str, Any]:
    """The plane ``offset`` [m] above the path: the tool presses into it from t = 0."""
    if not exp.plant.contact.enabled:
        return {}
    contact = replace(exp.plant.contact, height=exp.plant.contact.height + offset)
    plant = replace(exp.plant, contact=contact)
    out: dict[str, Any] = {"offset_m": offset}
    for c in exp.controllers:
        try:
            res = simulate(plant, c, exp.trajectory, exp.q0, exp.settings)
            s = _steady(res, exp)
            sat = res.saturated.any(axis=1)
            first = float(res.t[sat][0]) if sat.any() else None
            out[c.name] = {
                "saturated_fraction": s["saturated_fraction"],
                "first_saturation_s": first,
                "peak_force_N": float(np.linalg.norm(res.force, axis=1).max()),
                "steady_force_mean_N": s["contact_force_mean_N"],
                "peak_xdd_adj_m_s2": float(np.abs(res.xdd_ref - res.xdd_des).max()),
            }
        except SimulationError as exc:
            out[c.name] = {"failed": str(exc)}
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
        text = report.render(exp, summary, sweep, exact, pressing, figures, command)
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


def _figures(
    exp: Experiment, results: dict[str, Result], sweep: dict[str, Any], folder: Path
) -> dict[str, str]:
    from varigain import plots

    drives = exp.plant.robot.drives
    assert drives is not None
    figs: dict[str, str] = {}

    def keep(key: str, fig: Any, filename: str) -> None:
        plots.save(fig, folder / filename)
        figs[key] = filename

    for name, res in results.items():
        c = next(c for c in exp.controllers if c.name == name)
        label = c.gains.label
        keep(f"errors/{name}", plots.errors_figure(res, f"Position errors, {label}",
             exp.steady_start), f"errors_{name}.png")  # fmt: skip
        keep(f"voltages/{name}", plots.joint_figure(res, "voltage", drives.voltage_limit,
             "V [V]", f"Armature voltages, {label}"), f"voltages_{name}.png")  # fmt: skip
        keep(f"currents/{name}", plots.joint_figure(res, "current", drives.current_limit,
             "i [A]", f"Armature currents, {label}"), f"currents_{name}.png")  # fmt: skip
        if c.gains.kind == SATURATING:
            keep(f"kp/{name}", plots.gains_figure(res, list(c.gains.params[0]),
                 f"Proportional gains K_p, {label}"), f"kp_{name}.png")  # fmt: skip
    listed = list(results.values())
    keep("path", plots.path_figure(listed, "End-effector path in the x-y plane"), "path_xy.png")
    keep("force", plots.force_figure(listed, "Contact force"), "contact_force.png")
    if sweep:
        keep("sweep", plots.sweep_figure(sweep["coulomb_scales"], sweep["controllers"],
             "Coulomb friction sweep"), "coulomb_sweep.png")  # fmt: skip
    return figs
