"""Metrics of a Result: pure functions, per axis or per joint, SI units.

Conventions follow the comparative-control literature (Whitcomb, Rizzi and Koditschek 1993;
python-control's step_info): RMS and max error over the steady window and over the whole run,
IAE = int |e| dt, ISE = int e^2 dt, ITAE = int t |e| dt by the trapezoid rule over the run,
peaks of voltage and current, the fraction of samples with any drive saturated and, per joint,
with its current or its voltage limit active, the time after which the error stays inside a
band, the peak feedback acceleration |a - xdd_o| (bounded by eq. 11 for saturating gains), and
the contact force in the steady window.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from varigain.result import Result


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.trapezoid(y, t, axis=0)


def settling_time(t: np.ndarray, error: np.ndarray, band: float) -> list[float | None]:
    """Per axis, the first time after which |error| stays below ``band`` [m] to the end.

    That is when the error enters the band for good: the time each law first enters and stays
    within it.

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
    quarter = max(1, es.shape[0] // 4)
    early, late = np.abs(es[:quarter]).max(axis=0), np.abs(es[-quarter:]).max(axis=0)
    normal_force = np.linalg.norm(result.force[steady], axis=1)
    last = t >= t[-1] - 0.1 * (t[-1] - t[0])
    return {
        "steady_rms_error_m": np.sqrt(np.mean(es**2, axis=0)).tolist(),
        "steady_max_error_m": np.abs(es).max(axis=0).tolist(),
        "rms_error_m": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_error_m": np.abs(e).max(axis=0).tolist(),
        "iae_m_s": _trapezoid(np.abs(e), t).tolist(),
        "ise_m2_s": _trapezoid(e**2, t).tolist(),
        "itae_m_s2": _trapezoid(t[:, None] * np.abs(e), t).tolist(),
        "peak_voltage_V": np.abs(result.voltage).max(axis=0).tolist(),
        "peak_current_A": np.abs(result.current).max(axis=0).tolist(),
        "saturated_fraction": float(result.saturated.any(axis=1).mean()),
        "saturated_fraction_current": result.current_limited.mean(axis=0).tolist(),
        "saturated_fraction_voltage": result.voltage_limited.mean(axis=0).tolist(),
        "peak_feedback_accel_m_s2": np.abs(result.accel_cmd - result.xdd_ref).max(axis=0).tolist(),
        "settling_time_s": settling_time(t, e, band),
        # does the steady error decay (a ratio near 0) or hold a band (near 1)?
        "steady_late_to_early_max_ratio": (late / np.maximum(early, 1e-300)).tolist(),
        "kp_start_1_s2": result.kp[0].tolist(),
        "kp_end_min_1_s2": result.kp[last].min(axis=0).tolist(),
        "contact_force_mean_N": float(normal_force.mean()),
        "contact_force_rms_N": float(np.sqrt(np.mean(normal_force**2))),
        "simulation_wall_s": float(result.wall_time),
        "real_time_factor": float(result.real_time_factor),
    }


def lyapunov_increase(result: Result) -> float:
    """Largest rise of the Lyapunov function between consecutive samples [m^2/s^2]."""
    return float(max(0.0, np.diff(result.lyapunov).max())) if len(result.t) > 1 else 0.0
