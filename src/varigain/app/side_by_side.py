"""The report's table of the laws side by side: how well each tracks, and what keeps it safe.

One row per law the run measured: the scenario's controllers, each "auto" design's run (a_max
certified from the drives), and each constant PD with its k_p raised to the variable law's
(the same task-space law with its torque clipped at the drives' limits, as robosuite and
IsaacLab do), and the peers (:func:`varigain.app.checks.peers_check`: TSID's torque-bounded QP,
where tsid is installed). Columns: the steady RMS error of the main run and at one Coulomb
scale of the sweep, the saturated fraction, and the guarantee in words: what bounds the
commanded torque, and whether that bound keeps it inside the drives.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from varigain.app.wording import axes, vec
from varigain.control.gains import CONSTANT
from varigain.scenario import Experiment

#: The sweep's Coulomb scale the table sets beside the main run (the issue's test point).
FRICTION_COLUMN = 0.1


class _Row(NamedTuple):
    law: str
    rms: list[float]  # the main run's steady RMS error per axis [m]
    at_friction: str  # the same at FRICTION_COLUMN, in words ("—" where not swept)
    saturated: float  # the main run's saturated fraction
    guard: str  # what keeps the command inside the drives


def _at(sweep: dict[str, Any], name: str | None = None) -> str:
    """The steady RMS error [mm] of the sweep's run at FRICTION_COLUMN, in words.

    Of controller ``name``, or of the sweep's only controller when None.
    """
    scales = list(sweep.get("coulomb_scales", []))
    rows = sweep.get("controllers", {})
    row = rows.get(name) if name is not None else next(iter(rows.values()), None)
    if row is None or FRICTION_COLUMN not in scales:
        return "—"
    k = scales.index(FRICTION_COLUMN)
    return "failed" if row["failed"][k] else vec(row["steady_rms_error_m"][k], 1e3)


def _kp(values: list[float]) -> str:
    """A row's k_p per axis [1/s^2], as the table names it: (180, 180, 180)."""
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


def _guard(exp: Experiment, c: Any) -> str:
    if c.gains.kind == CONSTANT:
        return "none: no bound on the command; the drives clip it"
    if c.room is not None:
        return ("by construction at every sample: k_max from the room the drives leave "
                "(in the controller's model)")  # fmt: skip
    given = next((d["given"][c.name] for d in exp.designs.values()
                  if c.name in d.get("given", {})), None)  # fmt: skip
    peak = None if given is None else max(given["current_utilisation"]["certified"])
    return "eq. (11) bounds the command; " + (
        "not checked against the drives" if peak is None else
        f"its certified worst current is {peak:.2g} × the limit"
        + (" (no guarantee)" if peak > 1 else ""))  # fmt: skip


def section(exp: Experiment, summary: dict[str, Any], sweep: dict[str, Any],
            raised: dict[str, Any], peers: dict[str, Any] | None = None) -> list[str]:  # fmt: skip
    """The markdown lines of the section (none when only one law ran)."""
    ms = summary["controllers"]
    rows = [_Row(c.name, ms[c.name]["steady_rms_error_m"], _at(sweep, c.name),
                 ms[c.name]["saturated_fraction"], _guard(exp, c))
            for c in exp.controllers if c.name in ms]  # fmt: skip
    rows += [_Row(f"{name} with the designed a_max", d["run"]["steady_rms_error_m"],
                  _at(d.get("sweep") or {}), d["run"]["saturated_fraction"],
                  "certified over the design's region (docs/modelling.md §9)")
             for name, d in exp.designs.items() if d.get("run")]  # fmt: skip
    rows += [_Row(f"{name}, k_p = {_kp(r['kp'])}, clipped at the drives",
                  r["steady_rms_error_m"], "—", r["saturated_fraction"],
                  "none: the drives clip the torque (robosuite's and IsaacLab's way)")
             for name, r in raised.items() if "failed" not in r]  # fmt: skip
    tsid = (peers or {}).get("tsid", {})
    if "steady_rms_error_m" in tsid:
        rows.append(_Row(f"TSID task-space QP, k_p = {_kp(tsid['kp'])}",
                         tsid["steady_rms_error_m"], "—", tsid["saturated_fraction"],
                         f"the QP's torque bounds: each drive's window at the measured speed × "
                         f"{tsid['utilisation']:g} (in the controller's model)"))  # fmt: skip
    if len(rows) < 2:
        return []
    out = ["## The laws side by side", "",
           f"Steady RMS error {axes(exp)} [mm] of the main run and of the sweep's run at "
           f"coulomb_scale {FRICTION_COLUMN:g}, the main run's saturated samples, and what keeps "
           "each law's command inside the drives.", "",
           f"| law | steady RMS [mm] | at coulomb_scale {FRICTION_COLUMN:g} [mm] | saturated "
           "| what keeps it inside the drives |", "|---|---|---|---|---|"]  # fmt: skip
    out += [f"| {r.law} | {vec(r.rms, 1e3)} | {r.at_friction} | {100 * r.saturated:.2f} % "
            f"| {r.guard} |" for r in rows]  # fmt: skip

    def worst(r: _Row) -> float:
        return 1e3 * max(r.rms)

    if "failed" in tsid or "skipped" in tsid:
        why = tsid.get("failed") or tsid["skipped"]
        out += ["", f"TSID's QP (the torque-bounded peer): {why}."]
    best = min(rows, key=worst)
    clean = [r for r in rows if r.saturated == 0]
    out += ["", f"- Smallest worst-axis steady RMS error in the main run: {best.law} "
            f"({worst(best):.3g} mm, saturated {100 * best.saturated:.2f} %)."]  # fmt: skip
    if clean and min(clean, key=worst) is not best:
        safe = min(clean, key=worst)
        out.append(f"- Among the laws that never saturated: {safe.law} ({worst(safe):.3g} mm).")
    return out + [""]
