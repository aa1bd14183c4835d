"""Rotations as the kernels use them: exp and log of rotation vectors, and 3x3 products.

Row-major 3x3 tuples, so that the compiled loop keeps them in registers.
"""

from __future__ import annotations

import numpy as np

from varigain._numerics import linked, sincos

#: Below this angle [rad] exp and log use their Taylor series, whose first omitted terms
#: (t^10 / 4e7, 35 s^8 / 1152) are below 1e-17 there: the tracking errors and the held
#: orientations of a run stay below it, and libm's sin, cos and atan2 cost the loop 3 %.
_SERIES = 1e-2


@linked
def rotation_exp(r0, r1, r2):
    """exp([r]): the rotation of angle |r| [rad] about r's direction (Rodrigues), row-major."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    if t2 < _SERIES * _SERIES:  # a = sin t / t, b = (1 - cos t) / t^2: Taylor, no libm call
        a = 1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 + t2 * (-1.0 / 5040.0 + t2 / 362880.0)))
        b = 0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 + t2 * (-1.0 / 40320.0 + t2 / 3628800.0)))
    else:
        t = np.sqrt(t2)
        s, c = sincos(t)
        a, b = s / t, (1.0 - c) / t2
    return (
        1.0 - b * (r1 * r1 + r2 * r2), b * r0 * r1 - a * r2, b * r0 * r2 + a * r1,
        b * r0 * r1 + a * r2, 1.0 - b * (r0 * r0 + r2 * r2), b * r1 * r2 - a * r0,
        b * r0 * r2 - a * r1, b * r1 * r2 + a * r0, 1.0 - b * (r0 * r0 + r1 * r1),
    )  # fmt: skip


@linked
def rotation_log(R):
    """log(R): the rotation vector (angle in [0, pi] [rad] times the axis) of a row-major R."""
    w0, w1, w2 = 0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])
    s = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # sin(angle)
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)  # cos(angle)
    if c > -0.99:  # away from pi the skew part gives the axis well
        if s < _SERIES:  # angle / sin(angle) = asin(s) / s for the small angles a loop keeps
            s2 = s * s
            k = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0)))
        else:
            k = np.arctan2(s, c) / s
        return (k * w0, k * w1, k * w2)
    angle = np.arctan2(s, c)
    # near pi, from the symmetric part: (R + R^T)/2 - c I = (1 - c) a a^T
    d = (R[0] - c, R[4] - c, R[8] - c)
    i = 0 if d[0] >= d[1] and d[0] >= d[2] else (1 if d[1] >= d[2] else 2)
    ai = np.sqrt(max(d[i], 0.0) / (1.0 - c))
    if i == 0:
        a = (ai, 0.5 * (R[1] + R[3]) / ((1.0 - c) * ai), 0.5 * (R[2] + R[6]) / ((1.0 - c) * ai))
    elif i == 1:
        a = (0.5 * (R[1] + R[3]) / ((1.0 - c) * ai), ai, 0.5 * (R[5] + R[7]) / ((1.0 - c) * ai))
    else:
        a = (0.5 * (R[2] + R[6]) / ((1.0 - c) * ai), 0.5 * (R[5] + R[7]) / ((1.0 - c) * ai), ai)
    if a[0] * w0 + a[1] * w1 + a[2] * w2 < 0.0:  # the skew part's sign picks the direction
        a = (-a[0], -a[1], -a[2])
    return (angle * a[0], angle * a[1], angle * a[2])


@linked
def mul(A, B):
    """A B of row-major 3x3 tuples."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )  # fmt: skip
