"""The kernels a system's loop adds to the arm's: its actuation map and its input limits.

A system's inputs u reach its coordinates through G(q) (M qdd + h = G u): the law's
generalised force tau becomes u = G(q)^-1 tau at the sample, the limits clip u, and the plant
feels G(q) u at each Runge-Kutta stage, u held between samples (:mod:`varigain.sim.loop`'s
``deliver`` and ``stage_force`` hooks).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.plant.drives import CURRENT, NONE

#: Rows of a system's limits array (:meth:`varigain.systems.ActuatorLimits.as_array`).
LOWER, UPPER = 0, 1


@njit(cache=True, inline="always")
def solve_in_place(A, b):
    """B := A^-1 b by Gaussian elimination with partial pivoting; A is overwritten.

    A singular A gives NaN in b: the state it reaches is then not finite, and the loop's guard
    stops the run at the next sample.
    """
    n = b.shape[0]
    for k in range(n):
        pivot, big = k, abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                pivot, big = i, abs(A[i, k])
        if big == 0.0:
            for i in range(n):
                b[i] = np.nan
            return
        if pivot != k:
            for j in range(n):
                A[k, j], A[pivot, j] = A[pivot, j], A[k, j]
            b[k], b[pivot] = b[pivot], b[k]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        v = b[k]
        for j in range(k + 1, n):
            v -= A[k, j] * b[j]
        b[k] = v / A[k, k]


@njit(cache=True, inline="always")
def apply_map(G, u, out):
    """Out := G u."""
    n = u.shape[0]
    for i in range(n):
        v = 0.0
        for j in range(n):
            v += G[i, j] * u[j]
        out[i] = v


@njit(cache=True, inline="always")
def clip_inputs(limits, limits_on, u, drive):
    """The inputs delivered for the command ``u``: clipped to [lower, upper] when limits_on.

    ``drive`` (:class:`varigain.bundles.DriveOutput`): tau and current get the delivered
    inputs, voltage 0 (a system's input is not a drive's), saturation CURRENT where clipped.
    """
    tau, volts, amps, saturated = drive
    for j in range(u.shape[0]):
        v = u[j]
        if limits_on and not np.isnan(v):  # a NaN stays NaN, for the guard to see
            v = min(max(v, limits[LOWER, j]), limits[UPPER, j])
        tau[j] = v
        amps[j] = v
        volts[j] = 0.0
        saturated[j] = CURRENT if v != u[j] else NONE
