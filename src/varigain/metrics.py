"""Metrics of a Result: pure functions, per axis or per joint, SI units.

Conventions follow the comparative-control literature (``shared/design/field.md`` (d)):
steady-window RMS and max error, IAE = int |e| dt, ISE = int e^2 dt, ITAE = int t |e| dt by the
trapezoid rule over the run, peaks of voltage and current, the fraction of samples with any
drive saturated, the settling time into a band, and the contact force in the steady window.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from varigain.result import Result


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.trapezoid(y, t, axis=0)


def settling_time(t: np.ndarray, error: np.ndarray, band: float) -> list[float | None]:
    """Per axis, the first time after which |error| stays below ``band`` [m] to the end.

    ``None`` when the error is outside the band at the last sample (never settles).
    """
    out: list[float | None] = []
    for i in range(error.shape[1]):
        outside = np.flatnonzero(np.abs(error[:, i]) >= band)
        if outside.size == 0:
            out.append(float(t[0]))
        elif outside[-1] == len(t) - 1:
            out.append(None)
        else:
            out.append(float(t[outside[-1] + 1]))
    return out


def summary(result: Result, steady_start: float = 5.0, band: float = 1e-3) -> dict[str, Any]:
    """The metrics of ``metrics.json`` for one controller."""
    t, e = result.t, result.error
    steady = t >= steady_start
    if not steady.any():
        steady = np.ones_like(t, dtype=bool)
    es = e[steady]
    normal_force = np.linalg.norm(result.force[steady], axis=1)
    return {
        "steady_rms_error_m": np.sqrt(np.mean(es**2, axis=0)).tolist(),
        "steady_max_error_m": np.abs(es).max(axis=0).tolist(),
        "iae_m_s": _trapezoid(np.abs(e), t).tolist(),
        "ise_m2_s": _trapezoid(e**2, t).tolist(),
        "itae_m_s2": _trapezoid(t[:, None] * np.abs(e), t).tolist(),
        "peak_voltage_V": np.abs(result.voltage).max(axis=0).tolist(),
        "peak_current_A": np.abs(result.current).max(axis=0).tolist(),
        "saturated_fraction": float(result.saturated.any(axis=1).mean()),
        "settling_time_s": settling_time(t, e, band),
        "contact_force_mean_N": float(normal_force.mean()),
        "contact_force_rms_N": float(np.sqrt(np.mean(normal_force**2))),
        "simulation_wall_s": float(result.wall_time),
        "real_time_factor": float(result.real_time_factor),
    }


def lyapunov_increase(result: Result) -> float:
    """Largest rise of the Lyapunov function between consecutive samples [m^2/s^2]."""
    return float(max(0.0, np.diff(result.lyapunov).max())) if len(result.t) > 1 else 0.0
