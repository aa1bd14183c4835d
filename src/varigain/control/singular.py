"""The law's inverse near a singularity: damped least squares with a smooth schedule.

Near a singular configuration J^-1 (a - Jdot qd) asks for joint accelerations that grow as
1 / sigma_min, and the torques follow. The law then replaces the inverse by the damped one of
Nakamura and Hanafusa (1986) and Wampler (1986),

    J* = J^T (J J^T + lambda^2 I)^-1                      (n = m)
    J* = M^-1 J^T (J M^-1 J^T + lambda^2 mu I)^-1         (n > m)

with mu = tr(J M^-1 J^T) / |J|_F^2 [1/kg], the mean inverse inertia along the task's rows:
for an isotropic M it is exactly the damped least squares of J in M's metric. The damping
follows Chiaverini's (1997) schedule on s = 1 / |J^-1|_F (|J#|_F for n > m), the number the
loop's condition guard is made of, which lies within a factor sqrt(m) below sigma_min:

    lambda^2 = 0                                           s >= ONSET
    lambda^2 = MAX_DAMPING^2 (1 - (s / ONSET)^2)           s <  ONSET

so the inverse is exact away from singularities (the embedded scenarios never come near:
their least s is 0.11 m/rad on the paper's path, 0.085 m/rad on the Panda's), continuous at
the onset, and bounded at a singularity: |J*| <= 1 / (2 lambda). The cost: near the
singularity the task acceleration is no longer met exactly along the singular direction; the
law trades that error for bounded torques. The loop's guard (``Settings.max_condition``)
still stops a run whose cond_F(J) passes its bound, and names the condition number it reached.

ONSET and MAX_DAMPING are in the task's units (m/rad for a position task).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.dynamics import kernels

#: s [m/rad] below which the law damps its inverse: 1 % of the PUMA 560's reach of 0.86 m.
ONSET = 0.01
#: lambda at a singularity [m/rad]: bounds |J*| by 1 / (2 lambda) = 25 rad/m.
MAX_DAMPING = 0.02


@njit(cache=True, inline="always")
def damping_squared(J, cond):
    """lambda^2 of the schedule from J and its condition cond_F = |J|_F |J^-1|_F."""
    norm2 = 0.0
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            norm2 += J[i, j] * J[i, j]
    # s = |J|_F / cond = 1 / |J^-1|_F, 0 when J is singular (cond infinite); compared
    # squared, so that the loop's usual case costs no square root or division
    if norm2 >= (ONSET * cond) ** 2:
        return 0.0
    r = np.sqrt(norm2) / (cond * ONSET)
    return MAX_DAMPING * MAX_DAMPING * (1.0 - r * r)


@njit(cache=True)
def damped_inverse(J, M, weighted, lam2, out):
    """J* of the module doc into ``out`` (n, m): in M's metric when ``weighted`` (n > m)."""
    m, n = J.shape
    X = np.zeros((n, m))  # J^T, or M^-1 J^T
    if weighted:
        L, col, x = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        for r in range(m):
            for i in range(n):
                col[i] = J[r, i]
            kernels.spd_solve(M, col, L, x)
            for i in range(n):
                X[i, r] = x[i]
    else:
        for r in range(m):
            for i in range(n):
                X[i, r] = J[r, i]
    A = np.zeros((m, m))
    kernels.matmul(J, X, A)
    trace, norm2 = 0.0, 0.0
    for r in range(m):
        trace += A[r, r]
        for i in range(n):
            norm2 += J[r, i] * J[r, i]
    if norm2 == 0.0:  # no task motion at all: nothing to invert
        out[:] = 0.0
        return
    mu = trace / norm2 if weighted else 1.0
    for r in range(m):
        A[r, r] += lam2 * mu
    Ainv = np.zeros((m, m))
    kernels.invert(A, np.zeros((m, 2 * m)), Ainv)  # A is positive definite: lam2 > 0
    kernels.matmul(X, Ainv, out)
