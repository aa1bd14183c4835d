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

from fractions import Fraction

import numpy as np
from numba import njit

from varigain import _numba_setup

_numba_setup.install()  # before any kernel compiles

#: LLVM's floating-point freedoms for the loop, the single step and the kernels they call out
#: of line: fused multiply-adds and division as multiplication by the reciprocal (measured: 9 %
#: faster). Not the flags that assume finite values (the guards look for non-finite states)
#: nor reassociation (the compensated sums below would fold away). Every entry point uses the
#: same flags, and a kernel called out of line states them too (numba compiles it once per
#: argument types, so the loop's and the single step's copies must not depend on which caller
#: compiled it): so the single step reproduces the loop bit for bit.
FASTMATH = {"contract", "arcp"}
#: How the same kernels divide by zero: as IEEE does (an infinity or NaN, on which the guards
#: stop the run with their message), not by raising ZeroDivisionError, which made every
#: division a branch to an exception path and every out-of-line call a status check. Measured
#: on the paper's three runs, two interleaved pairs: the same states bit for bit, the runs
#: 13-15 % faster (the compile within the host's noise). Stated with FASTMATH wherever it is.
ERROR_MODEL = "numpy"

#: The decorator of the small scalar kernels below and of others the loop calls at many sites
#: (:mod:`varigain.tasks.rotation`, :func:`varigain.control.gains.shape_ratio`): each is
#: compiled once, with the loop's flags, and LLVM inlines it into every caller, instead of
#: numba copying its IR into each call site (``inline="always"``) and typing and lowering
#: every copy. Measured on this project's 2-core machine, a new loop form compiles in 0.8x
#: (the paper's PUMA 18-20 s -> 15.6 s, the Panda 30.0 s -> 24.8 s), at the same speed. The
#: loop's runs change in their last bits (3e-15 rad in q over the paper's 20 s): numba no
#: longer sees these kernels' operations beside their callers'. Callers outside the loop (the
#: generic kernels that Python calls) get the same flags here, and so the same code.
linked = njit(cache=True, forceinline=True, fastmath=FASTMATH, error_model=ERROR_MODEL)

#: Above this |u|, tanh(u) rounds to 1 in double precision.
_TANH_ONE = 19.1
#: Below this |u| the Cephes rational form holds; above it 1 - 2/(exp(2u) + 1) loses no bits.
_TANH_SMALL = 0.625
# Cephes tanh.c: tanh(u) = u + u s P(s) / Q(s), s = u^2, Q monic of degree 3.
_P0, _P1, _P2 = -9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3
_Q0, _Q1, _Q2 = 1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3


@linked
def _small(s):
    """tanh(u)/u - 1 for s = u^2 < 0.625^2 (Cephes)."""
    return s * (((_P0 * s + _P1) * s + _P2) / (((s + _Q0) * s + _Q1) * s + _Q2))


@linked
def tanh(u):
    """The hyperbolic tangent to 2 ulp."""
    a = abs(u)
    if a < _TANH_SMALL:
        return u + u * _small(u * u)
    t = 1.0 if a > _TANH_ONE else 1.0 - 2.0 / (np.exp(2.0 * a) + 1.0)
    return t if u > 0.0 else -t


@linked
def tanh_ratio(u):
    """tanh(u) / u to 3 ulp, continuous at u = 0 where it is 1."""
    if abs(u) < _TANH_SMALL:
        return 1.0 + _small(u * u)
    return tanh(u) / u


# fdlibm (Sun Microsystems, 1993; as in FreeBSD's msun and musl): pi/2 in three parts whose
# leading two have 33 significant bits, so that k * part is exact for |k| < 2^20
# (e_rem_pio2.c), and the minimax kernels of sin and cos on [-pi/4, pi/4] (k_sin.c, k_cos.c).
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
_S1, _S2, _S3 = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
)
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = (
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
#: Beyond this |x| [rad] the reduction above is not exact enough: libm takes over.
_SINCOS_RANGE = 1.0e5


@linked
def sincos(x):
    """(sin x, cos x) from one argument reduction, without a libm call for |x| < 1e5.

    The model evaluates both for every joint angle four times per sample. With
    ``bench/kernels.py`` on the benchmark machine a pair costs 9.4 ns as independent calls
    where glibc's sin and cos cost 10.8 ns, and about the same (18 against 17 ns) as a
    dependent chain; being inline code rather than two calls, it made the whole loop 4 %
    faster (interleaved A/B). Agrees with libm to 1 ulp (tested).
    """
    if not abs(x) < _SINCOS_RANGE:  # also NaN and infinities
        return np.sin(x), np.cos(x)
    k = np.floor(x * _INV_PIO2 + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_2T
    z = r * r
    w = z * z
    w2 = w * w
    s = r + z * r * ((_S1 + z * _S2) + w * (_S3 + z * _S4) + w2 * (_S5 + z * _S6))
    cr = z * ((_C1 + z * _C2) + w * (_C3 + z * _C4) + w2 * (_C5 + z * _C6))
    hz = 0.5 * z
    v = 1.0 - hz
    c = v + (((1.0 - v) - hz) + z * cr)
    # the quadrant picks and signs the two by selects and products, not branches: measured,
    # branches here made the whole loop 5 % slower than libm, this form 4 % faster
    quadrant = int(k) & 3
    odd = quadrant & 1
    a = c if odd else s
    b = s if odd else c
    return a * float(1 - (quadrant & 2)), b * float(1 - ((quadrant + 1) & 2))


# log cosh u = int_0^u tanh: the Maclaurin coefficients of tanh (Abramowitz & Stegun 4.5.64)
# integrated term by term; seven terms reach double precision for |u| < 0.1.
_TANH_SERIES = [Fraction(1), Fraction(-1, 3), Fraction(2, 15), Fraction(-17, 315),
                Fraction(62, 2835), Fraction(-1382, 155925), Fraction(21844, 6081075)]  # fmt: skip
_L1, _L2, _L3, _L4, _L5, _L6, _L7 = (float(c / (2 * k + 2)) for k, c in enumerate(_TANH_SERIES))
_LOG_COSH_SERIES = 0.1
_LOG2 = 0.6931471805599453


@linked
def log_cosh(u):
    """log(cosh u) without overflow, to 4 ulp; libm only for 0.1 <= |u| <= 19.1.

    The Lyapunov function of the saturating gains needs it for every axis and sample: the
    series for small errors (most samples) spares its two libm calls there.
    """
    a = abs(u)
    if a < _LOG_COSH_SERIES:
        z = a * a
        return z * (_L1 + z * (_L2 + z * (_L3 + z * (_L4 + z * (_L5 + z * (_L6 + z * _L7))))))
    if a > _TANH_ONE:  # log1p(exp(-2a)) is below half an ulp of a - log 2
        return a - _LOG2
    e = np.expm1(a)  # cosh a - 1 = (e^a - 1)^2 / (2 e^a): no cancellation
    return np.log1p(e * e / (2.0 * (1.0 + e)))


def rounded(x: object, digits: int = 6) -> list[float]:
    """The values of ``x`` rounded to ``digits`` decimals, for messages.

    Python's ``round`` of each float: exact for any magnitude, where ``np.round`` multiplies
    by 10**digits first and overflows on coordinates near the largest float.
    """
    return [round(float(v), digits) for v in np.ravel(np.asarray(x, dtype=float))]
