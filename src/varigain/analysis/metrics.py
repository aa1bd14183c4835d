"""Metrics of a Result: pure functions, per axis or per joint, SI units.

Conventions follow the comparative-control literature (Whitcomb, Rizzi and Koditschek 1993;
python-control's step_info): RMS and max error over the steady window and over the whole run,
IAE = int |e| dt, ISE = int e^2 dt, ITAE = int t |e| dt by the trapezoid rule over the run,
peaks of voltage and current, the fraction of samples with any drive saturated and, per joint,
with its current or its voltage limit active, the time after which the error stays inside a
band, the peak feedback acceleration |a - xdd_o| (bounded by eq. 11 for saturating gains), and
the contact force in the steady window. Interaction, for a force target f_d [N] (zero when the
scenario sets none) and the plane's outward normal n: the RMS of |f_m - f_d| and of its normal
part (f_m - f_d) . n over the steady window, the steady RMS of the path error x - x_d per axis
(the tracking error x_o - x hides what the impedance bends), the peak |f_m|, the fraction of
samples in contact (f_m != 0), the losses of contact (a sample out of contact after one in
it), and the work done against the surface's drag, sum of f_t . xdot dt with f_t the
tangential part of f_m (rectangle rule, one term a sample).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numba import njit

from varigain.robots import Drives
from varigain.sim.result import Result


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


def summary(
    result: Result,
    steady_start: float = 5.0,
    band: float = 1e-3,
    force_target: np.ndarray | None = None,
    normal: np.ndarray | None = None,
) -> dict[str, Any]:
    """The metrics of ``metrics.json`` for one controller (module doc).

    Args:
        result: the run.
        steady_start: where the steady window begins [s].
        band: the settling band on each axis's error [m].
        force_target: the force the controller aims at [N] (None: it does not press).
        normal: the plane's normal, for the normal force's metrics (None: no plane).
    """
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
        **_interaction(result, steady, force_target, normal),
        "simulation_wall_s": float(result.wall_time),
        "real_time_factor": float(result.real_time_factor),
    }


def _interaction(
    result: Result, steady: np.ndarray, force_target: np.ndarray | None, normal: np.ndarray | None
) -> dict[str, Any]:
    f = result.force
    fd = np.zeros(f.shape[1]) if force_target is None else np.asarray(force_target, float)
    n = np.zeros(f.shape[1]) if normal is None else np.asarray(normal, float)
    dt = float(result.t[1] - result.t[0]) if len(result.t) > 1 else 0.0
    touching = np.any(f != 0.0, axis=1)
    tangential = f - (f @ n)[:, None] * n
    return {
        "force_error_rms_N": float(np.sqrt(np.mean(np.sum((f[steady] - fd) ** 2, axis=1)))),
        "normal_force_error_rms_N": float(np.sqrt(np.mean(((f[steady] - fd) @ n) ** 2))),
        "steady_rms_path_error_m": np.sqrt(
            np.mean((result.x[steady] - result.x_des[steady]) ** 2, axis=0)
        ).tolist(),  # fmt: skip
        "peak_force_N": float(np.linalg.norm(f, axis=1).max()),
        "contact_fraction": float(touching.mean()),
        "contact_losses": int(np.count_nonzero(touching[:-1] & ~touching[1:])),
        "sliding_work_J": float(dt * np.sum(tangential * result.xdot)),
    }


def lyapunov_increase(result: Result) -> float:
    """Largest rise of the Lyapunov function between consecutive samples [m^2/s^2].

    For the drives law (a k_max that varies, ``result.kmax`` > 0) the rise beyond what the
    rise of k_max itself allows: V_{k+1} - rho_k^2 V_k, rho_k = max(1, max_i k_{k+1,i}/k_{k,i})
    (each potential P_i grows at most as k_max^2, ``docs/modelling.md`` §9.2).
    """
    return float(max(0.0, lyapunov_rises(result).max())) if len(result.t) > 1 else 0.0


def lyapunov_rises(result: Result) -> np.ndarray:
    """V_{k+1} - rho_k^2 V_k per sample [m^2/s^2] (rho = 1 but for the drives law's rises)."""
    V = result.lyapunov
    kmax = result.kmax
    if not np.any(kmax > 0):
        return np.diff(V)
    rho = np.maximum(1.0, (kmax[1:] / kmax[:-1]).max(axis=1))
    return V[1:] - rho**2 * V[:-1]


def drives_law(result: Result, drives: Drives, gear: np.ndarray, utilisation: float,
               floor: float) -> dict[str, Any]:  # fmt: skip
    """What the drives law (``a_max = "drives"``) promises, measured on one of its runs.

    The commanded current i = tau_cmd / (G K_m) and the voltage R i + K_m G qd it would take,
    as fractions of the limits (at most the utilisation wherever the room allowed k_max above
    its floor); the feedback |a - xdd_o + d^| over the bound k_max + 2 sqrt(k_max) of eq. (11) at
    the sample's k_max (at most 1); the range of k_max; its total logarithmic rise per axis
    (bounded by the law's budget); and the samples whose room asked for a k_max below
    the floor (where the drives may saturate) or was negative (the reference alone does not
    fit), with the least room per axis (by how much it did not); the time the reference
    governor took off the reference's clock, and the samples it ran slow.
    """
    gk = gear * drives.torque_constant
    current = result.tau_cmd / gk
    voltage = drives.resistance * current + gk * result.qd
    kmax = result.kmax
    fb = np.abs(result.accel_cmd - result.xdd_ref + result.disturbance)
    need = np.sqrt(1.0 + np.maximum(result.room, 0.0)) - 1.0
    rises = np.log(kmax[1:] / kmax[:-1])
    lag = result.time_lost[:, 0]  # the same on every axis
    return {
        "commanded_current_utilisation": (np.abs(current).max(axis=0)
                                          / drives.current_limit).tolist(),
        "commanded_voltage_utilisation": (np.abs(voltage).max(axis=0)
                                          / drives.voltage_limit).tolist(),
        "utilisation": utilisation,
        "feedback_over_eq11_max": float((fb / (kmax + 2.0 * np.sqrt(kmax))).max()),
        "kmax_min_m_s2": kmax.min(axis=0).tolist(),
        "kmax_max_m_s2": kmax.max(axis=0).tolist(),
        "kmax_log_rise": np.maximum(rises, 0.0).sum(axis=0).tolist(),
        "room_below_floor_samples": int(np.any(need**2 < floor, axis=1).sum()),
        "room_negative_samples": int(np.any(result.room < 0, axis=1).sum()),
        # by how much: the least room per axis, negative where the reference alone did not fit
        "room_min_m_s2": result.room.min(axis=0).tolist(),
        # the reference governor: the time its clock lost, and the samples it ran slow
        "time_lost_s": float(lag[-1]),
        "governed_samples": int((np.diff(lag) > 0).sum()),
    }  # fmt: skip


def _first_at_or_after(threshold: float, dt: float, samples: int) -> int:
    """The first sample index k with k dt >= threshold (the loop's times are k * dt)."""
    k = max(0, min(samples, int(np.ceil(threshold / dt))))
    while k > 0 and (k - 1) * dt >= threshold:
        k -= 1
    while k < samples and k * dt < threshold:
        k += 1
    return k


#: Rows of the streamed accumulator (:func:`_reduce_window`), each a per-axis (or per-joint)
#: vector; the last two hold the previous window's last sample for the joining trapezoid.
(_S2, _SMAX, _A2, _AMAX, _IAE, _ISE, _ITAE, _VOLT, _AMP, _CUR, _VOL, _EARLY, _LATE, _KPMIN,
 _FB, _PREV_AE, _PREV_E2, _PATH) = range(18)  # fmt: skip
#: Scalars of the accumulator: force sum, force^2 sum, previous sample's time, |f - f_d|^2
#: sum, peak |f|, drag work, samples in contact, losses of contact, previous sample in contact,
#: ((f - f_d) . n)^2 sum.
_FSUM, _F2, _PREV_T, _FERR2, _FPEAK, _WORK, _TOUCH, _LOSSES, _PREV_IN, _NERR2 = range(10)


@njit(cache=True)
def _reduce_window(cols, saturation, k0, marks, floats, acc, scalars, counts):
    """Fold one window of records into the accumulators, in one pass over its samples.

    ``cols`` = (t, error, force, voltage, current, kp, accel_cmd, xdd_ref, xdot, x, x_des);
    ``marks`` =
    (first steady sample, first sample of the last tenth, samples per quarter of the steady
    window, samples in the run); ``floats`` = (band, dt, f_d, n); ``counts`` = (saturated
    samples, then per axis the last sample outside the band, -1 for none). Compiled because
    numpy's column reductions of these thin arrays cost a third of a paper run (measured: 12
    of 35 ms, bench/sweep.py).
    """
    t, e, force, volt, amp, kp, acmd, xref, xdot, xpos, xdes = cols
    ks, kl, quarter, samples = marks[0], marks[1], marks[2], marks[3]
    band, dt = floats[0], floats[1]
    m, n = e.shape[1], volt.shape[1]
    mf = force.shape[1]
    for r in range(t.shape[0]):
        k = k0 + r
        steady = k >= ks
        h = 0.0
        fn, fe, fnn, touching = 0.0, 0.0, 0.0, False
        for j in range(mf):
            fn += force[r, j] * force[r, j]
            fe += (force[r, j] - floats[2 + j]) ** 2
            fnn += force[r, j] * floats[2 + mf + j]
            touching = touching or force[r, j] != 0.0
        scalars[_FPEAK] = max(scalars[_FPEAK], np.sqrt(fn))
        for j in range(mf):  # the drag's power: the tangential part of f_m along xdot
            scalars[_WORK] += dt * (force[r, j] - fnn * floats[2 + mf + j]) * xdot[r, j]
        if touching:
            scalars[_TOUCH] += 1.0
        elif k > 0 and scalars[_PREV_IN] != 0.0:
            scalars[_LOSSES] += 1.0
        scalars[_PREV_IN] = 1.0 if touching else 0.0
        if steady:
            scalars[_FSUM] += np.sqrt(fn)
            scalars[_F2] += fn
            scalars[_FERR2] += fe
            fdn = 0.0
            for j in range(mf):
                fdn += floats[2 + j] * floats[2 + mf + j]
            scalars[_NERR2] += (fnn - fdn) ** 2
            for i in range(m):
                acc[_PATH, i] += (xpos[r, i] - xdes[r, i]) ** 2
        if k > 0:
            h = 0.5 * (t[r] - (scalars[_PREV_T] if r == 0 else t[r - 1]))
        for i in range(m):
            x = e[r, i]
            a = abs(x)
            if steady:
                acc[_S2, i] += x * x
                acc[_SMAX, i] = max(acc[_SMAX, i], a)
                if k < ks + quarter:
                    acc[_EARLY, i] = max(acc[_EARLY, i], a)
            if k >= samples - quarter:
                acc[_LATE, i] = max(acc[_LATE, i], a)
            acc[_A2, i] += x * x
            acc[_AMAX, i] = max(acc[_AMAX, i], a)
            if k > 0:
                pa = acc[_PREV_AE, i] if r == 0 else abs(e[r - 1, i])
                p2 = acc[_PREV_E2, i] if r == 0 else e[r - 1, i] * e[r - 1, i]
                tp = scalars[_PREV_T] if r == 0 else t[r - 1]
                acc[_IAE, i] += h * (pa + a)
                acc[_ISE, i] += h * (p2 + x * x)
                acc[_ITAE, i] += h * (tp * pa + t[r] * a)
            if a >= band:
                counts[1 + i] = k
            if k >= kl:
                acc[_KPMIN, i] = min(acc[_KPMIN, i], kp[r, i])
            acc[_FB, i] = max(acc[_FB, i], abs(acmd[r, i] - xref[r, i]))
        any_sat = False
        for j in range(n):
            acc[_VOLT, j] = max(acc[_VOLT, j], abs(volt[r, j]))
            acc[_AMP, j] = max(acc[_AMP, j], abs(amp[r, j]))
            s = saturation[r, j]
            if s != 0:
                any_sat = True
            if s & 1:
                acc[_CUR, j] += 1.0
            if s & 2:
                acc[_VOL, j] += 1.0
        if any_sat:
            counts[0] += 1
    last = t.shape[0] - 1
    if last >= 0:
        scalars[_PREV_T] = t[last]
        for i in range(m):
            acc[_PREV_AE, i] = abs(e[last, i])
            acc[_PREV_E2, i] = e[last, i] * e[last, i]


def streamed_summary(
    windows: Iterable[Result],
    dt: float,
    samples: int,
    steady_start: float = 5.0,
    band: float = 1e-3,
    force_target: np.ndarray | None = None,
    normal: np.ndarray | None = None,
) -> dict[str, Any]:
    """:func:`summary` of a run given as consecutive windows, without holding its samples.

    ``windows`` are :func:`varigain.sim.simulate.windows` of a run of ``samples`` samples at the
    control period ``dt`` [s]; each is reduced before the next is asked for. The result equals
    :func:`summary` of the whole run up to the rounding of sums taken in another order
    (tested: 1e-12 relative).

    Args:
        windows: the run's windows, in order.
        dt: the control period [s].
        samples: the run's number of samples.
        steady_start: as for :func:`summary` [s].
        band: as for :func:`summary` [m].
        force_target: as for :func:`summary` [N].
        normal: as for :func:`summary`.
    """
    ks = _first_at_or_after(steady_start, dt, samples)
    if ks >= samples:  # no steady sample: summary() then uses the whole run
        ks = 0
    n_steady = samples - ks
    quarter = max(1, n_steady // 4)
    t_end = (samples - 1) * dt
    kl = _first_at_or_after(t_end - 0.1 * t_end, dt, samples)
    marks = np.array([ks, kl, quarter, samples], dtype=np.int64)
    k0, wall, m, n = 0, 0.0, 0, 0
    rows, scalars, counts, kp0 = np.zeros((18, 0)), np.zeros(10), np.zeros(0, np.int64), []
    floats = np.zeros(2)
    for res in windows:
        if k0 == 0:
            m, n = res.error.shape[1], res.voltage.shape[1]
            rows = np.zeros((18, max(m, n)))
            mf = res.force.shape[1]
            fd = np.zeros(mf) if force_target is None else np.asarray(force_target, float)
            nn = np.zeros(mf) if normal is None else np.asarray(normal, float)
            floats = np.concatenate([[float(band), dt], fd, nn])
            rows[_KPMIN] = np.inf
            counts = np.full(1 + m, -1, dtype=np.int64)
            counts[0] = 0
            kp0 = res.kp[0].tolist()
        # C-contiguous, as a whole run's are: a window's strided views would compile the
        # reduction once more for their layout
        cols = tuple(np.ascontiguousarray(a) for a in (
            res.t, res.error, res.force, res.voltage, res.current, res.kp, res.accel_cmd,
            res.xdd_ref, res.xdot, res.x, res.x_des))  # fmt: skip
        sat = np.ascontiguousarray(res.saturation)
        _reduce_window(cols, sat, k0, marks, floats, rows, scalars, counts)
        wall += res.wall_time
        k0 += len(res.t)
    if k0 != samples:
        raise ValueError(f"the windows held {k0} samples; the run has {samples}")
    settle: list[float | None] = []
    for i in range(m):
        j = int(counts[1 + i])
        settle.append(0.0 if j < 0 else None if j == samples - 1 else (j + 1) * dt)
    duration = t_end
    acc: dict[str, Any] = {key: rows[row, :width] for key, row, width in (
        ("s2", _S2, m), ("smax", _SMAX, m), ("a2", _A2, m), ("amax", _AMAX, m),
        ("iae", _IAE, m), ("ise", _ISE, m), ("itae", _ITAE, m), ("volt", _VOLT, n),
        ("amp", _AMP, n), ("cur", _CUR, n), ("vol", _VOL, n), ("early", _EARLY, m),
        ("late", _LATE, m), ("kpmin", _KPMIN, m), ("fb", _FB, m))}  # fmt: skip
    acc.update(sat=int(counts[0]), fsum=scalars[_FSUM], f2=scalars[_F2])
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
        "kp_start_1_s2": kp0,
        "kp_end_min_1_s2": acc["kpmin"].tolist(),
        "contact_force_mean_N": acc["fsum"] / n_steady,
        "contact_force_rms_N": float(np.sqrt(acc["f2"] / n_steady)),
        "force_error_rms_N": float(np.sqrt(scalars[_FERR2] / n_steady)),
        "normal_force_error_rms_N": float(np.sqrt(scalars[_NERR2] / n_steady)),
        "steady_rms_path_error_m": np.sqrt(rows[_PATH, :m] / n_steady).tolist(),
        "peak_force_N": float(scalars[_FPEAK]),
        "contact_fraction": float(scalars[_TOUCH] / samples),
        "contact_losses": int(scalars[_LOSSES]),
        "sliding_work_J": float(scalars[_WORK]),
        "simulation_wall_s": wall,
        "real_time_factor": duration / wall if wall > 0 else float("inf"),
    }
