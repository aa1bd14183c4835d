"""Scalar functions the closed loop calls many times per sample, faster than libm's.

The loop calls tanh 18 times per control sample (the friction's smooth sign at every
Runge-Kutta stage, and the saturating gains), on its critical path. Measured with
``bench/kernels.py`` on the project's 2-core benchmark machine, one dependent call of glibc's
``tanh`` takes about 36 ns and the form below about 19 ns: it uses ``exp``, which glibc
implements far faster, and agrees with ``np.tanh`` to 2 ulp (tested over the whole range).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Above this |u|, tanh(u) rounds to 1 in double precision.
_TANH_ONE = 19.1
#: Below this |u|, 1 - 2/(exp(2u) + 1) would lose bits to cancellation: use libm there.
_TANH_SMALL = 0.55


@njit(cache=True, inline="always")
def tanh(u):
    """The hyperbolic tangent to 2 ulp: 1 - 2 / (exp(2|u|) + 1) with u's sign, libm near 0."""
    a = abs(u)
    if a < _TANH_SMALL:
        return np.tanh(u)
    t = 1.0 if a > _TANH_ONE else 1.0 - 2.0 / (np.exp(2.0 * a) + 1.0)
    return t if u > 0.0 else -t
