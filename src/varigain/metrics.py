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

from collections.abc import Iterable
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


def _first_at_or_after(threshold: float, dt: float, samples: int) -> int:
    """The first sample index k with k dt >= threshold (the loop's times are k * dt)."""
    k = max(0, min(samples, int(np.ceil(threshold / dt))))
    while k > 0 and (k - 1) * dt >= threshold:
        k -= 1
    while k < samples and k * dt < threshold:
        k += 1
    return k


def streamed_summary(
    windows: Iterable[Result],
    dt: float,
    samples: int,
    steady_start: float = 5.0,
    band: float = 1e-3,
) -> dict[str, Any]:
    """:func:`summary` of a run given as consecutive windows, without holding its samples.

    ``windows`` are :func:`varigain.simulate.windows` of a run of ``samples`` samples at the
    control period ``dt`` [s]; each is reduced before the next is asked for. The result equals
    :func:`summary` of the whole run up to the rounding of sums taken in another order
    (tested: 1e-12 relative).
    """
    ks = _first_at_or_after(steady_start, dt, samples)
    if ks >= samples:  # no steady sample: summary() then uses the whole run
        ks = 0
    n_steady = samples - ks
    quarter = max(1, n_steady // 4)
    t_end = (samples - 1) * dt
    kl = _first_at_or_after(t_end - 0.1 * t_end, dt, samples)
    acc: dict[str, Any] = {}
    prev: tuple[float, list[np.ndarray]] | None = None  # the last sample: t, |e|, e^2, t |e|
    k0 = 0
    wall = 0.0
    for res in windows:
        rows = len(res.t)
        idx = np.arange(k0, k0 + rows)
        e, ae = res.error, np.abs(res.error)
        if not acc:
            m, n = e.shape[1], res.q.shape[1]
            zero_m, zero_n = np.zeros(m), np.zeros(n)
            acc = {"s2": zero_m.copy(), "smax": zero_m.copy(), "a2": zero_m.copy(),
                   "amax": zero_m.copy(), "iae": zero_m.copy(), "ise": zero_m.copy(),
                   "itae": zero_m.copy(), "volt": zero_n.copy(), "amp": zero_n.copy(),
                   "sat": 0, "cur": zero_n.copy(), "vol": zero_n.copy(),
                   "outside": np.full(m, -1), "early": zero_m.copy(), "late": zero_m.copy(),
                   "kp0": res.kp[0].copy(), "kpmin": np.full(m, np.inf), "fb": zero_m.copy(),
                   "fsum": 0.0, "f2": 0.0}  # fmt: skip
        steady = idx >= ks
        acc["s2"] += (e[steady] ** 2).sum(axis=0)
        if steady.any():
            acc["smax"] = np.maximum(acc["smax"], ae[steady].max(axis=0))
            fn = np.linalg.norm(res.force[steady], axis=1)
            acc["fsum"] += float(fn.sum())
            acc["f2"] += float((fn**2).sum())
        acc["a2"] += (e**2).sum(axis=0)
        acc["amax"] = np.maximum(acc["amax"], ae.max(axis=0))
        # the trapezoid rule over this window, and over the interval joining the last one
        t, ys = res.t, (ae, e**2, res.t[:, None] * ae)
        for key, y in zip(("iae", "ise", "itae"), ys, strict=True):
            acc[key] += np.trapezoid(y, t, axis=0)
        if prev is not None:
            tp, yp = prev
            for key, y0, y1 in zip(("iae", "ise", "itae"), yp, (ae[0], e[0] ** 2, t[0] * ae[0]),
                                   strict=True):  # fmt: skip
                acc[key] += 0.5 * (t[0] - tp) * (y0 + y1)
        prev = (float(t[-1]), [ae[-1], e[-1] ** 2, t[-1] * ae[-1]])
        acc["volt"] = np.maximum(acc["volt"], np.abs(res.voltage).max(axis=0))
        acc["amp"] = np.maximum(acc["amp"], np.abs(res.current).max(axis=0))
        acc["sat"] += int(res.saturated.any(axis=1).sum())
        acc["cur"] += res.current_limited.sum(axis=0)
        acc["vol"] += res.voltage_limited.sum(axis=0)
        out = ae >= band
        for i in range(e.shape[1]):
            hits = np.flatnonzero(out[:, i])
            if hits.size:
                acc["outside"][i] = k0 + int(hits[-1])
        for key, lo, hi in (("early", ks, ks + quarter), ("late", samples - quarter, samples)):
            sel = (idx >= lo) & (idx < hi)
            if sel.any():
                acc[key] = np.maximum(acc[key], ae[sel].max(axis=0))
        last = idx >= kl
        if last.any():
            acc["kpmin"] = np.minimum(acc["kpmin"], res.kp[last].min(axis=0))
        acc["fb"] = np.maximum(acc["fb"], np.abs(res.accel_cmd - res.xdd_ref).max(axis=0))
        wall += res.wall_time
        k0 += rows
    if k0 != samples:
        raise ValueError(f"the windows held {k0} samples; the run has {samples}")
    settle: list[float | None] = []
    for i in range(len(acc["outside"])):
        j = int(acc["outside"][i])
        settle.append(0.0 if j < 0 else None if j == samples - 1 else (j + 1) * dt)
    duration = t_end
    return {
        "steady_rms_error_m": np.sqrt(acc["s2"] / n_steady).tolist(),
        "steady_max_error_m": acc["smax"].tolist(),
        "rms_error_m": np.sqrt(acc["a2"] / samples).tolist(),
        "max_error_m": acc["amax"].tolist(),
        "iae_m_s": acc["iae"].tolist(),
        "ise_m2_s": acc["ise"].tolist(),
        "itae_m_s2": acc["itae"].tolist(),
        "peak_voltage_V": acc["volt"].tolist(),
        "peak_current_A": acc["amp"].tolist(),
        "saturated_fraction": acc["sat"] / samples,
        "saturated_fraction_current": (acc["cur"] / samples).tolist(),
        "saturated_fraction_voltage": (acc["vol"] / samples).tolist(),
        "peak_feedback_accel_m_s2": acc["fb"].tolist(),
        "settling_time_s": settle,
        "steady_late_to_early_max_ratio": (
            acc["late"] / np.maximum(acc["early"], 1e-300)
        ).tolist(),
        "kp_start_1_s2": acc["kp0"].tolist(),
        "kp_end_min_1_s2": acc["kpmin"].tolist(),
        "contact_force_mean_N": acc["fsum"] / n_steady,
        "contact_force_rms_N": float(np.sqrt(acc["f2"] / n_steady)),
        "simulation_wall_s": wall,
        "real_time_factor": duration / wall if wall > 0 else float("inf"),
    }
