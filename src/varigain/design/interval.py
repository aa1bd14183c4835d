"""Interval arithmetic with outward rounding, on arrays of intervals at once.

An :class:`Interval` holds lower and upper bounds as NumPy arrays of one shape: one interval
per box of a batch, so that one pass of a kernel's Python code (:mod:`varigain.jit`
runs :func:`varigain.dynamics.kernels.chain_terms` on any number type) encloses its outputs over
every box. Each operation rounds its bounds outwards by one ulp (IEEE operations are correctly
rounded to nearest, so the exact result lies within one ulp of the computed one); sine and
cosine, which libm computes to within one ulp, by two. The enclosures are therefore rigorous,
and only as wide as the dependency problem of interval arithmetic makes them: they shrink in
proportion to the boxes (the design bisects).
"""

# ruff: noqa: D105 -- the arithmetic operators are what their names say
from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

_TWO_PI = 2.0 * np.pi
# the ufuncs by local names, and results wrapped without np.asarray: the certificate makes
# about 400,000 products and 300,000 sums of small arrays, where Python's overhead is most of
# the cost (measured on the paper's design: 14.8 s -> 10.2 s, the same bounds bit for bit)
_MIN, _MAX = np.minimum, np.maximum

# IEEE 754 float64 bit patterns, read as signed 64-bit integers
_POS_INF_BITS = 0x7FF0000000000000
_NEG_INF_BITS = -0x0010000000000000  # 0xFFF0000000000000
_NEG_ZERO_BITS = -0x8000000000000000  # 0x8000000000000000


@njit(cache=True, nogil=True)
def _step_bits(x, toward_up):
    """np.nextafter(x, +-inf) of a 1-D float64 array, by its bit patterns.

    The next float below a positive x has the pattern one lower, below a negative one the
    pattern one higher (the magnitude grows), and below either zero the smallest negative
    subnormal; NaN and the infinity a step cannot leave stay. That is what IEEE's nextafter
    returns (tested against NumPy's on the special values and on random patterns). NumPy's
    calls libm once per element: 61 us against 5 us for 5000 of them, and the paper's
    design certificate took 8.3 s with it, 3.1 s with this (the same bounds bit for bit).
    """
    out = np.empty_like(x)
    bits, step = x.view(np.int64), out.view(np.int64)
    for k in range(x.size):
        b = bits[k]
        if x[k] != x[k]:
            step[k] = b
        elif toward_up:
            if b == _NEG_ZERO_BITS:
                step[k] = 1
            elif b < 0:
                step[k] = b - 1
            elif b == _POS_INF_BITS:
                step[k] = b
            else:
                step[k] = b + 1
        elif b == 0:
            step[k] = _NEG_ZERO_BITS + 1
        elif b > 0:
            step[k] = b - 1
        elif b == _NEG_INF_BITS:
            step[k] = b
        else:
            step[k] = b + 1
    return out


def _steppable(x: Any) -> bool:
    return (isinstance(x, np.ndarray) and x.ndim == 1 and x.dtype == np.float64
            and x.flags.c_contiguous)  # fmt: skip


def next_down(x: Any) -> Any:
    """np.nextafter(x, -inf), exactly; a 1-D float64 array by its bits (:func:`_step_bits`)."""
    return _step_bits(x, False) if _steppable(x) else np.nextafter(x, -np.inf)


def next_up(x: Any) -> Any:
    """np.nextafter(x, +inf), exactly (:func:`next_down`)."""
    return _step_bits(x, True) if _steppable(x) else np.nextafter(x, np.inf)


def _down(x: np.ndarray, ulps: int = 1) -> np.ndarray:
    for _ in range(ulps):
        x = next_down(x)
    return x


def _up(x: np.ndarray, ulps: int = 1) -> np.ndarray:
    for _ in range(ulps):
        x = next_up(x)
    return x


def _bounds(lo: np.ndarray, hi: np.ndarray) -> Interval:
    """An interval from float arrays the arithmetic made (no conversion)."""
    out = object.__new__(Interval)
    out.lo, out.hi = lo, hi
    return out


class Interval:
    """[lo, hi] element-wise (arrays of one shape, or scalars); lo <= hi."""

    __slots__ = ("hi", "lo")
    __array_ufunc__ = None  # numpy scalars defer to the methods below

    def __init__(self, lo: Any, hi: Any | None = None) -> None:
        """An interval from its bounds (a point when ``hi`` is None)."""
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    @staticmethod
    def _of(x: Any) -> Interval:
        return x if isinstance(x, Interval) else Interval(x)

    def __add__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        o = self._of(other)
        return _bounds(next_down(self.lo + o.lo), next_up(self.hi + o.hi))

    __radd__ = __add__

    def __sub__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        o = self._of(other)
        return _bounds(next_down(self.lo - o.hi), next_up(self.hi - o.lo))

    def __rsub__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        return self._of(other) - self

    def __neg__(self) -> Interval:
        return _bounds(-self.hi, -self.lo)

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        if not isinstance(other, Interval) or other.lo is other.hi:  # times a point: 2 products
            c = other.lo if isinstance(other, Interval) else np.asarray(other, dtype=float)
            a, b = self.lo * c, self.hi * c
            return _bounds(next_down(_MIN(a, b)), next_up(_MAX(a, b)))
        if self.lo is self.hi:
            return other * self
        o = other
        a, b, c, d = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        # pairwise in the order of a reduction over (a, b, c, d): the same bounds
        lo = _MIN(_MIN(_MIN(a, b), c), d)
        hi = _MAX(_MAX(_MAX(a, b), c), d)
        return _bounds(next_down(lo), next_up(hi))

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        return self * self._of(other).reciprocal()

    def __rtruediv__(self, other: Any) -> Any:
        if isinstance(other, Dual):
            return NotImplemented
        return self._of(other) * self.reciprocal()

    def reciprocal(self) -> Interval:
        """1 / x; an interval that contains 0 has no finite reciprocal (infinite bounds)."""
        spans_zero = (self.lo <= 0.0) & (self.hi >= 0.0)
        with np.errstate(divide="ignore"):
            lo, hi = _down(1.0 / self.hi), _up(1.0 / self.lo)
        return Interval(np.where(spans_zero, -np.inf, lo), np.where(spans_zero, np.inf, hi))

    def sincos(self) -> tuple[Interval, Interval]:
        """(sin x, cos x), each enclosing the function's range over the interval."""
        return self._trig(np.sin, np.pi / 2), self._trig(np.cos, 0.0)

    def _trig(self, fn: Any, peak: float) -> Interval:
        # fn has its maxima at peak + 2 pi k and its minima at peak + pi + 2 pi k
        lo, hi = np.minimum(fn(self.lo), fn(self.hi)), np.maximum(fn(self.lo), fn(self.hi))
        has_max = np.floor((self.hi - peak) / _TWO_PI) >= np.ceil((self.lo - peak) / _TWO_PI)
        trough = peak + np.pi
        has_min = np.floor((self.hi - trough) / _TWO_PI) >= np.ceil((self.lo - trough) / _TWO_PI)
        wide = self.hi - self.lo >= _TWO_PI
        hi = np.where(has_max | wide, 1.0, np.minimum(_up(hi, 2), 1.0))
        lo = np.where(has_min | wide, -1.0, np.maximum(_down(lo, 2), -1.0))
        return Interval(lo, hi)

    def magnitude(self) -> np.ndarray:
        """Max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def contains_zero(self) -> np.ndarray:
        """Whether 0 lies in the interval."""
        return (self.lo <= 0.0) & (self.hi >= 0.0)


def matrix(rows: list[list[Any]]) -> np.ndarray:
    """An object array of intervals (points become point intervals)."""
    out = np.empty((len(rows), len(rows[0])), dtype=object)
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            out[i, j] = v if isinstance(v, Interval | Dual) else Interval(v)
    return out


def inverse(A: np.ndarray, det: Interval | None = None) -> tuple[np.ndarray, Interval]:
    """A^-1 of a 1x1, 2x2 or 3x3 interval matrix by its adjugate, and det A.

    ``det``: an enclosure of det A known otherwise (e.g. a mean-value form), intersected with
    the one computed here. Where det A contains 0 the inverse has infinite bounds: the box may
    hold a singularity.
    """
    known = det
    m = A.shape[0]
    if m == 1:
        det = (
            A[0, 0]
            if known is None
            else Interval(np.maximum(A[0, 0].lo, known.lo), np.minimum(A[0, 0].hi, known.hi))
        )
        return matrix([[det.reciprocal()]]), det
    if m == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        adj = [[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]
    elif m == 3:
        cof = [[A[(i + 1) % 3, (j + 1) % 3] * A[(i + 2) % 3, (j + 2) % 3]
                - A[(i + 1) % 3, (j + 2) % 3] * A[(i + 2) % 3, (j + 1) % 3]
                for j in range(3)] for i in range(3)]  # fmt: skip
        det = A[0, 0] * cof[0][0] + A[0, 1] * cof[0][1] + A[0, 2] * cof[0][2]
        adj = [[cof[j][i] for j in range(3)] for i in range(3)]
    else:
        raise ValueError(f"inverse: 1 to 3 rows, got {m}")
    if known is not None:
        det = Interval(np.maximum(det.lo, known.lo), np.minimum(det.hi, known.hi))
    r = det.reciprocal()
    return matrix([[adj[i][j] * r for j in range(m)] for i in range(m)]), det


def product(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B for object arrays of intervals."""
    out = np.empty((A.shape[0], B.shape[1]), dtype=object)
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            acc = A[i, 0] * B[0, j]
            for k in range(1, A.shape[1]):
                acc = acc + A[i, k] * B[k, j]
            out[i, j] = acc
    return out


class Dual:
    """An interval value with interval partial derivatives: forward-mode differentiation.

    Over a box, ``value`` encloses the function and ``grad[j]`` its partial derivative in
    variable j; the mean-value form f(c) + sum_j grad_j (x_j - c_j) then encloses the function
    far more tightly than ``value`` on small boxes (its excess shrinks with the square of the
    box, the plain enclosure's only with the box). A gradient component None is an exact zero
    (a constant's, or one the seeds never reach), which saves most of the work early in a chain.
    """

    __slots__ = ("grad", "value")
    __array_ufunc__ = None

    def __init__(self, value: Interval, grad: tuple[Interval | None, ...]) -> None:
        """A value and its partial derivatives (intervals, one per variable; None: zero)."""
        self.value = value
        self.grad = grad

    def _of(self, x: Any) -> Dual:
        if isinstance(x, Dual):
            return x
        return Dual(Interval._of(x), tuple(None for _ in self.grad))

    def __add__(self, other: Any) -> Dual:
        if not isinstance(other, Dual):
            return Dual(self.value + other, self.grad)
        grad = tuple(b if a is None else a if b is None else a + b
                     for a, b in zip(self.grad, other.grad, strict=True))  # fmt: skip
        return Dual(self.value + other.value, grad)

    __radd__ = __add__

    def __sub__(self, other: Any) -> Dual:
        return self + (-self._of(other))

    def __rsub__(self, other: Any) -> Dual:
        return self._of(other) - self

    def __neg__(self) -> Dual:
        return Dual(-self.value, tuple(None if a is None else -a for a in self.grad))

    def __mul__(self, other: Any) -> Dual:
        if not isinstance(other, Dual):  # a constant: no product rule needed
            c = Interval._of(other)
            return Dual(self.value * c, tuple(None if a is None else a * c for a in self.grad))
        grad = []
        for a, b in zip(self.grad, other.grad, strict=True):
            ta = None if a is None else a * other.value
            tb = None if b is None else self.value * b
            grad.append(tb if ta is None else ta if tb is None else ta + tb)
        return Dual(self.value * other.value, tuple(grad))

    __rmul__ = __mul__

    def reciprocal(self) -> Dual:
        """1 / x, with d(1/x) = -dx / x^2."""
        r = self.value.reciprocal()
        r2 = r * r
        return Dual(r, tuple(None if a is None else -(a * r2) for a in self.grad))

    def __truediv__(self, other: Any) -> Dual:
        return self * (other.reciprocal() if isinstance(other, Dual) else
                       Interval._of(other).reciprocal())  # fmt: skip

    def sincos(self) -> tuple[Dual, Dual]:
        """(sin x, cos x) with their derivatives cos x dx and -sin x dx."""
        s, c = self.value.sincos()
        return (Dual(s, tuple(None if a is None else a * c for a in self.grad)),
                Dual(c, tuple(None if a is None else -(a * s) for a in self.grad)))  # fmt: skip


class MeanValue:
    """A function over a box in its mean-value form: f(q) in f(c) + sum_j f'_j (q_j - c_j).

    ``over`` encloses f over the box, ``grad[j]`` its derivative in q_j over the box (None: a
    zero), ``at`` f at the box's centre c, and ``radius`` the box's half-widths (k, n). The
    arithmetic carries all of them (product rule over the box, plain arithmetic at the centre),
    and every result's :attr:`hull` is the tighter of its plain enclosure and its mean-value
    form. Carrying the form through an algebra (a matrix product, an inverse) keeps the
    correlations that intersecting the parts' enclosures first would lose: the excess of a
    product of hulls shrinks only with the box, a mean-value form's with its square.
    """

    __slots__ = ("at", "grad", "hull", "radius")
    __array_ufunc__ = None

    def __init__(self, over: Interval, grad: tuple[Interval | None, ...], at: Interval,
                 radius: np.ndarray) -> None:  # fmt: skip
        """The form of f from its enclosure, derivatives and centre value over the boxes."""
        self.grad, self.at, self.radius = grad, at, radius
        spread = np.zeros(radius.shape[0])
        for j, g in enumerate(grad):
            if g is not None:
                spread = spread + g.magnitude() * radius[:, j]
        spread = _up(spread)
        self.hull = Interval(np.maximum(over.lo, _down(at.lo - spread)),
                             np.minimum(over.hi, _up(at.hi + spread)))  # fmt: skip

    @classmethod
    def of(cls, over: Any, at: Any, radius: np.ndarray) -> MeanValue:
        """The form of a kernel output: its Dual over the box and its value at the centre."""
        return cls(over.value, over.grad, Interval._of(at), radius)

    def _lift(self, x: Any) -> MeanValue:
        if isinstance(x, MeanValue):
            return x
        c = Interval._of(x)  # a constant over the box
        return MeanValue(c, tuple(None for _ in self.grad), c, self.radius)

    def __add__(self, other: Any) -> MeanValue:
        o = self._lift(other)
        grad = tuple(b if a is None else a if b is None else a + b
                     for a, b in zip(self.grad, o.grad, strict=True))  # fmt: skip
        return MeanValue(self.hull + o.hull, grad, self.at + o.at, self.radius)

    __radd__ = __add__

    def __neg__(self) -> MeanValue:
        grad = tuple(None if a is None else -a for a in self.grad)
        return MeanValue(-self.hull, grad, -self.at, self.radius)

    def __sub__(self, other: Any) -> MeanValue:
        return self + (-self._lift(other))

    def __rsub__(self, other: Any) -> MeanValue:
        return self._lift(other) - self

    def __mul__(self, other: Any) -> MeanValue:
        o = self._lift(other)
        grad = []
        for a, b in zip(self.grad, o.grad, strict=True):
            ta = None if a is None else a * o.hull
            tb = None if b is None else self.hull * b
            grad.append(tb if ta is None else ta if tb is None else ta + tb)
        return MeanValue(self.hull * o.hull, tuple(grad), self.at * o.at, self.radius)

    __rmul__ = __mul__
