"""Scalar functions the closed loop calls many times per sample, faster than libm's.

The loop calls tanh 18 times per control sample (the friction's smooth sign at every
Runge-Kutta stage, and the saturating gains), on its critical path. Measured with
``bench/kernels.py`` on the project's 2-core benchmark machine, one dependent call of glibc's
``tanh`` takes about 36 ns. Below, small arguments use the rational minimax form of the Cephes
library (S. L. Moshier, ``tanh.c``; the same coefficients as Go's ``math.Tanh``), which is
relative-accurate to about 2e-17 for |u| < 0.625 and needs no call; larger ones use ``exp``,
which glibc implements far faster than ``tanh``. Both agree with ``np.tanh`` to 2 ulp (tested
over the whole range).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Above this |u|, tanh(u) rounds to 1 in double precision.
_TANH_ONE = 19.1
#: Below this |u| the Cephes rational form holds; above it 1 - 2/(exp(2u) + 1) loses no bits.
_TANH_SMALL = 0.625
# Cephes tanh.c: tanh(u) = u + u s P(s) / Q(s), s = u^2, Q monic of degree 3.
_P0, _P1, _P2 = -9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3
_Q0, _Q1, _Q2 = 1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3


@njit(cache=True, inline="always")
def _small(s):
    """tanh(u)/u - 1 for s = u^2 < 0.625^2 (Cephes)."""
    return s * (((_P0 * s + _P1) * s + _P2) / (((s + _Q0) * s + _Q1) * s + _Q2))


@njit(cache=True, inline="always")
def tanh(u):
    """The hyperbolic tangent to 2 ulp."""
    a = abs(u)
    if a < _TANH_SMALL:
        return u + u * _small(u * u)
    t = 1.0 if a > _TANH_ONE else 1.0 - 2.0 / (np.exp(2.0 * a) + 1.0)
    return t if u > 0.0 else -t


@njit(cache=True, inline="always")
def tanh_ratio(u):
    """tanh(u) / u to 3 ulp, continuous at u = 0 where it is 1."""
    if abs(u) < _TANH_SMALL:
        return 1.0 + _small(u * u)
    return tanh(u) / u
