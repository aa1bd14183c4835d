"""Numerical inverse kinematics of the task coordinates, for arms without a closed form.

Damped least squares (Levenberg-Marquardt) on the task's error (for a pose the rotation
vector of the remaining rotation, :mod:`varigain.tasks.error`), with the joint limits
as a clamp on every step: ``dq = J^T (J J^T + lambda^2 I)^-1 e``, lambda shrinking while the
error falls and growing when a step fails. On a redundant arm the steps are the least-norm
ones, so the answer stays close to where the search started: the ``seed`` (the previous point
of a path, so that a path keeps to one branch), else the arm's home posture. When that fails
the search starts again from a few seeded random postures within the limits; if none puts
the tool on the point, the point is unreachable within the limits.

The closed forms (the PUMA's) stay where they exist:
:meth:`varigain.tasks.position.PositionTask.inverse_kinematics` uses this module only for a
chain without one, or for a task the closed form does not solve (a pose).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from varigain.robots.chain import SerialChain
    from varigain.tasks.position import PositionTask

#: A solution puts the task coordinates within this distance of the target [m, rad].
TOLERANCE = 1e-10
#: Iterations of one search, and searches from random postures after the seed's.
ITERATIONS = 200
RESTARTS = 8


def _search(
    robot: SerialChain, task: PositionTask, x: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, float]:
    """One damped least-squares search from ``q``: the posture reached and its error [m]."""
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    q = np.clip(q, lo, hi)
    t = task.terms(robot, q)
    e = task.compute_error(x, t.p)
    err = float(np.linalg.norm(e))
    lam = 1e-2
    m = x.shape[0]
    for _ in range(ITERATIONS):
        if err < TOLERANCE:
            break
        J = t.J
        dq = J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(m), e)
        trial = np.clip(q + dq, lo, hi)
        tt = task.terms(robot, trial)
        e_new = task.compute_error(x, tt.p)
        err_new = float(np.linalg.norm(e_new))
        if err_new < err:
            q, t, e, err = trial, tt, e_new, err_new
            lam = max(lam / 3.0, 1e-9)
        else:
            lam = min(lam * 4.0, 1e3)
            if lam >= 1e3:
                break
    return q, err


def numerical_ik(
    robot: SerialChain, task: PositionTask, x: np.ndarray, seed: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Joint angles within ``robot``'s limits that put ``task``'s coordinates at ``x`` [m].

    Returns the best posture found and its error [m]; the error is below :data:`TOLERANCE`
    when the point was reached (the caller says what to do otherwise).
    """
    start = robot.home if seed is None else np.asarray(seed, dtype=float)
    best, best_err = _search(robot, task, x, start)
    if best_err < TOLERANCE:
        return best, best_err
    rng = np.random.default_rng(0)  # reproducible: the same scenario, the same start
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    for _ in range(RESTARTS):
        q, err = _search(robot, task, x, rng.uniform(lo, hi))
        if err < best_err:
            best, best_err = q, err
        if err < TOLERANCE:
            break
    return best, best_err
