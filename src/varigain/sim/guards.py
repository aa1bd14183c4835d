"""The run's guards and its stop messages, written once for every loop.

The compiled loop (:mod:`.loop`) and the loop around any other plant (:mod:`.external`) stop
on the same conditions, checked in the same order on the sample just recorded (so that the
offending state is the last one kept), and say why in the same words.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain._numerics import rounded
from varigain.bundles import Status

OK, NON_FINITE, SINGULAR, JOINT_LIMIT, DIVERGED = (int(s) for s in Status)


@njit(cache=True)
def guard(q, qd, cond, max_speed, limit_guard, qlim, max_cond):  # pragma: no cover - numba
    """Why a run stops at this sample, as a :class:`varigain.bundles.Status` code (0: it goes on).

    In this order: a non-finite state; a joint speed above ``max_speed`` [rad/s] (an
    explosion, which must not be reported as the joint limit it crosses on the way); a joint
    outside its limits ``qlim`` (n, 2) when ``limit_guard``; cond_F(J) = ``cond`` above
    ``max_cond`` (a NaN cond counts as singular).
    """
    n = q.shape[0]
    for i in range(n):
        if not (np.isfinite(q[i]) and np.isfinite(qd[i])):
            return NON_FINITE
    for i in range(n):
        if abs(qd[i]) > max_speed:
            return DIVERGED
    if limit_guard:
        for i in range(n):
            if q[i] < qlim[i, 0] or q[i] > qlim[i, 1]:
                return JOINT_LIMIT
    if not cond <= max_cond:
        return SINGULAR
    return OK


def reason(status: int, qd: np.ndarray, cond: float, max_speed: float,
           max_cond: float) -> str:  # fmt: skip
    """Why the run stopped, in words, from its status and the last recorded state.

    Args:
        status: the :class:`varigain.bundles.Status` code the run stopped with (OK: "").
        qd: the joint speeds of the last sample [rad/s].
        cond: cond_F(J) at the last sample (NaN where it is not known: a peer's).
        max_speed: the run's bound on joint speeds [rad/s].
        max_cond: the run's bound on cond_F(J).
    """
    why = Status(status)
    if why == Status.DIVERGED:
        j = int(np.argmax(np.abs(qd)))
        return (f"{why.message} (joint {j + 1} speed {qd[j]:.3g} rad/s exceeds "
                f"max_joint_speed = {max_speed:g} rad/s)")  # fmt: skip
    if why == Status.SINGULAR and not np.isnan(cond):
        return (f"{why.message} (condition number cond_F(J) = {cond:.3g} exceeds "
                f"max_condition = {max_cond:.3g})")  # fmt: skip
    return why.message


def where(t: float, q: np.ndarray, x: np.ndarray, unit: str, sample: int) -> str:
    """The place of a stop in a message: time [s], joints [rad], task coordinates, sample.

    Args:
        t: the last sample's time [s].
        q: its joint positions [rad].
        x: its task coordinates.
        unit: their unit ("m", or "m, then rad" for a pose task).
        sample: its index in the run.
    """
    return f"at t = {t:.4f} s, q = {rounded(q)} rad, x = {rounded(x)} {unit} (sample {sample})"
