"""The report's table of the laws side by side: how well each tracks, and what keeps it safe.

One row per law the run measured: the scenario's controllers, each "auto" design's run (a_max
certified from the drives), and each constant PD with its k_p raised to the variable law's
(the same task-space law with its torque clipped at the drives' limits, as robosuite and
IsaacLab do). Columns: the steady RMS error of the main run and at one Coulomb scale of the
sweep, the saturated fraction, and the guarantee in words: what bounds the commanded torque,
and whether that bound keeps it inside the drives.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from varigain.control.gains import CONSTANT
from varigain.scenario import Experiment

#: The sweep's Coulomb scale the table sets beside the main run (the issue's test point).
FRICTION_COLUMN = 0.1


def _mm(v: list[float]) -> str:
    return ", ".join(f"{1e3 * x:.3g}" for x in v)


def _at(scales: list[float], row: dict[str, Any] | None) -> str:
    if row is None or FRICTION_COLUMN not in scales:
        return "—"
    k = scales.index(FRICTION_COLUMN)
    return "failed" if row["failed"][k] else _mm(row["steady_rms_error_m"][k])


def section(exp: Experiment, summary: dict[str, Any], sweep: dict[str, Any],
            raised: dict[str, Any]) -> list[str]:  # fmt: skip
    """The markdown lines of the section (none when only one law ran)."""
    ms = summary["controllers"]
    scales = list(sweep.get("coulomb_scales", []))
    swept = sweep.get("controllers", {})
    rows: list[tuple[str, str, str, str, str]] = []
    for c in exp.controllers:
        m = ms.get(c.name)
        if m is None:
            continue
        if c.gains.kind == CONSTANT:
            guard = "none: no bound on the command; the drives clip it"
        elif c.room is not None:
            guard = ("by construction at every sample: k_max from the room the drives leave "
                     "(in the controller's model)")  # fmt: skip
        else:
            given = next((d["given"][c.name] for d in exp.designs.values()
                          if c.name in d.get("given", {})), None)  # fmt: skip
            peak = None if given is None else max(given["current_utilisation"]["certified"])
            guard = "eq. (11) bounds the command; " + (
                "not checked against the drives" if peak is None else
                f"its certified worst current is {peak:.2g} × the limit"
                + (" (no guarantee)" if peak > 1 else ""))  # fmt: skip
        rows.append((c.name, _mm(m["steady_rms_error_m"]), _at(scales, swept.get(c.name)),
                     f"{100 * m['saturated_fraction']:.2f} %", guard))  # fmt: skip
    for name, d in exp.designs.items():
        run = d.get("run")
        if not run:
            continue
        designed = (d.get("sweep") or {}).get("controllers", {})
        row = next(iter(designed.values()), None)
        rows.append((f"{name} with the designed a_max", _mm(run["steady_rms_error_m"]),
                     _at(list((d.get("sweep") or {}).get("coulomb_scales", [])), row),
                     f"{100 * run['saturated_fraction']:.2f} %",
                     "certified over the design's region (docs/modelling.md §9)"))  # fmt: skip
    for name, r in raised.items():
        if "failed" in r:
            continue
        kp = ", ".join(f"{v:g}" for v in r["kp"])
        rows.append(
            (
                f"{name}, k_p = ({kp}), clipped at the drives",
                _mm(r["steady_rms_error_m"]),
                "—",
                f"{100 * r['saturated_fraction']:.2f} %",
                "none: the drives clip the torque (robosuite's and IsaacLab's way)",
            )
        )
    if len(rows) < 2:
        return []
    axes = "(" + ", ".join("xyzabc"[i] for i in range(len(exp.robot.task_axes))) + ")"
    out = ["## The laws side by side", "",
           f"Steady RMS error {axes} [mm] of the main run and of the sweep's run at "
           f"coulomb_scale {FRICTION_COLUMN:g}, the main run's saturated samples, and what keeps "
           "each law's command inside the drives.", "",
           f"| law | steady RMS [mm] | at coulomb_scale {FRICTION_COLUMN:g} [mm] | saturated "
           "| what keeps it inside the drives |", "|---|---|---|---|---|"]  # fmt: skip
    out += [f"| {' | '.join(r)} |" for r in rows]

    def worst(r: tuple[str, ...]) -> float:
        return float(np.max([float(x) for x in r[1].split(", ")]))

    best = min(rows, key=worst)
    clean = [r for r in rows if r[3] == "0.00 %"]
    out += ["", f"- Smallest worst-axis steady RMS error in the main run: {best[0]} "
            f"({worst(best):.3g} mm, saturated {best[3]})."]  # fmt: skip
    if clean and min(clean, key=worst) is not best:
        safe = min(clean, key=worst)
        out.append(f"- Among the laws that never saturated: {safe[0]} ({worst(safe):.3g} mm).")
    return out + [""]
