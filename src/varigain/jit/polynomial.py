"""The model terms of a revolute chain as polynomials, and straight-line code from them.

For a chain of revolute joints every term :func:`kernels.chain_terms` returns is a polynomial in
the cosines c_i and sines s_i of the joint angles (q_i plus the DH offset) and the joint
velocities qd_i, with coefficients from the robot's data. :func:`trace` runs the generic
kernel's Python code on such polynomials, in the canonical form where no s_i appears squared
(s_i^2 = 1 - c_i^2). In that form terms that are zero for the robot's geometry and mass data
cancel: in double precision up to the rounding of their coefficients, so a coefficient is
dropped when it is below ``RESIDUE`` times the magnitude of what was summed into it, the
bound on its rounding error. For the PUMA 560, M, c, g, p and J keep 185 terms.

:func:`emit` writes the polynomials as nested Horner forms, factoring out at each level the
variable that most terms share, and computes every repeated sub-polynomial once: 272
operations and three sine-cosine pairs for those terms of the PUMA 560, where the generic
kernel's own operations on the state number 681.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

#: A coefficient below this fraction of the summed magnitude behind it is rounding residue.
#: The rounding error of the kernel's own sums is about n_ops * 2^-53 of that magnitude, with
#: n_ops of the order of 100 per coefficient; 1e-12 leaves a factor of 100 above it.
RESIDUE = 1e-12
#: Above this many terms in one polynomial, or in all outputs together, the expansion is not
#: worth it (long chains): the traced operations are kept.
MAX_TERMS = 4000

Monomial = tuple[int, ...]


class NotPolynomial(Exception):
    """The kernel did something with the joint angles other than cos/sin of q_i + const."""


class _Angle:
    """q_i plus a constant: only its cosine and sine are polynomial variables."""

    __slots__ = ("joint", "offset", "space")

    def __init__(self, space: _Space, joint: int, offset: float = 0.0) -> None:
        self.space, self.joint, self.offset = space, joint, offset

    def __add__(self, b: object) -> _Angle:
        if isinstance(b, (_Angle, _Poly)):
            raise NotPolynomial("a joint angle enters a sum with a state value")
        return _Angle(self.space, self.joint, self.offset + float(b))  # type: ignore[arg-type]

    __radd__ = __add__

    def _trig(self, which: int) -> _Poly:
        return self.space.trig(self.joint, self.offset, which)

    def sincos(self) -> tuple[_Poly, _Poly]:
        return self._trig(1), self._trig(0)


class _Space:
    """The variables of one chain: c_0..c_{n-1}, s_0..s_{n-1}, qd_0..qd_{n-1}."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.offsets: dict[int, float] = {}

    def unit(self, index: int) -> _Poly:
        mon = [0] * (3 * self.n)
        mon[index] = 1
        return _Poly(self, {tuple(mon): (1.0, 1.0)})

    def trig(self, joint: int, offset: float, which: int) -> _Poly:
        if self.offsets.setdefault(joint, offset) != offset:
            raise NotPolynomial(f"joint {joint} appears with two angle offsets")
        return self.unit(joint + which * self.n)

    def names(self) -> list[str]:
        n = self.n
        return (
            [f"cq{i}" for i in range(n)]
            + [f"sq{i}" for i in range(n)]
            + [f"qd[{i}]" for i in range(n)]
        )


class _Poly:
    """Sparse polynomial: monomial exponents -> (coefficient, magnitude summed into it)."""

    __slots__ = ("space", "terms")

    def __init__(self, space: _Space, terms: dict[Monomial, tuple[float, float]]) -> None:
        self.space, self.terms = space, terms

    def _lift(self, b: object) -> _Poly:
        if isinstance(b, _Poly):
            return b
        if isinstance(b, _Angle):
            raise NotPolynomial("a joint angle enters the arithmetic directly")
        value = float(b)  # type: ignore[arg-type]
        zero = (0,) * (3 * self.space.n)
        return _Poly(self.space, {zero: (value, abs(value))} if value != 0.0 else {})

    def __add__(self, b: object) -> _Poly:
        out = dict(self.terms)
        for mon, (c, g) in self._lift(b).terms.items():
            c0, g0 = out.get(mon, (0.0, 0.0))
            out[mon] = (c0 + c, g0 + g)
        return _Poly(self.space, out)

    __radd__ = __add__

    def __neg__(self) -> _Poly:
        return _Poly(self.space, {mon: (-c, g) for mon, (c, g) in self.terms.items()})

    def __sub__(self, b: object) -> _Poly:
        return self + (-self._lift(b))

    def __rsub__(self, a: object) -> _Poly:
        return self._lift(a) + (-self)

    def __mul__(self, b: object) -> _Poly:
        n = self.space.n
        out: dict[Monomial, tuple[float, float]] = {}
        for m1, (c1, g1) in self.terms.items():
            for m2, (c2, g2) in self._lift(b).terms.items():
                for mon, sign in _reduce(tuple(x + y for x, y in zip(m1, m2, strict=True)), n):
                    c0, g0 = out.get(mon, (0.0, 0.0))
                    out[mon] = (c0 + sign * c1 * c2, g0 + g1 * g2)
        if len(out) > MAX_TERMS:
            raise NotPolynomial(f"an intermediate polynomial has more than {MAX_TERMS} terms")
        return _Poly(self.space, out)

    __rmul__ = __mul__

    def __truediv__(self, b: object) -> _Poly:
        if isinstance(b, (_Poly, _Angle)):
            raise NotPolynomial("division by a state value")
        return self * (1.0 / float(b))  # type: ignore[arg-type]

    def cleaned(self) -> dict[Monomial, float]:
        """The terms without rounding residue (see ``RESIDUE``)."""
        return {mon: c for mon, (c, g) in self.terms.items() if c != 0.0 and abs(c) > RESIDUE * g}


def _reduce(mon: Monomial, n: int) -> list[tuple[Monomial, float]]:
    """``mon`` with every s_i^2 replaced by 1 - c_i^2: [(monomial, sign)]."""
    out = [(mon, 1.0)]
    for i in range(n):
        if mon[n + i] < 2:
            continue
        nxt = []
        for m, sign in out:
            base = list(m)
            base[n + i] -= 2
            nxt.append((tuple(base), sign))
            base[i] += 2
            nxt.append((tuple(base), -sign))
        out = nxt
    return out


def variables(n: int) -> tuple[_Space, np.ndarray, np.ndarray]:
    """The space of an n-joint chain and its joint angles and velocities to trace with."""
    space = _Space(n)
    q = np.array([_Angle(space, i) for i in range(n)], dtype=object)
    qd = np.array([space.unit(2 * n + i) for i in range(n)], dtype=object)
    return space, q, qd


class Emitter:
    """Straight-line code for a set of polynomials, each repeated sub-polynomial once."""

    def __init__(self, space: _Space) -> None:
        """An emitter for polynomials over the variables of ``space``."""
        self.space = space
        self.names = space.names()
        self.lines: list[str] = []
        self.memo: dict[tuple, str] = {}
        self.used_trig: set[int] = set()

    def _new(self, expr: str) -> str:
        name = f"u{len(self.lines)}"
        self.lines.append(f"{name} = {expr}")
        return name

    def _var(self, index: int) -> str:
        if index < 2 * self.space.n:
            self.used_trig.add(index)
        return self.names[index]

    def _monomial(self, mon: Monomial) -> str:
        key = ("mon", mon)
        if key not in self.memo:
            last = max(i for i, e in enumerate(mon) if e)
            rest = list(mon)
            rest[last] -= 1
            if any(rest):
                self.memo[key] = self._new(f"{self._monomial(tuple(rest))} * {self._var(last)}")
            else:
                self.memo[key] = self._var(last)
        return self.memo[key]

    def value(self, v: object) -> str:
        """An expression for a traced output: a polynomial, or a number it did not touch."""
        if isinstance(v, _Poly):
            return self.emit(v.cleaned())
        return f"({float(v)!r})"  # type: ignore[arg-type]

    def emit(self, terms: dict[Monomial, float]) -> str:
        """An expression (a name or a literal) for the polynomial ``terms``."""
        if not terms:
            return "0.0"
        key = tuple(sorted(terms.items()))
        if key in self.memo:
            return self.memo[key]
        nvar = len(self.names)
        counts = [sum(1 for mon in terms if mon[v]) for v in range(nvar)]
        best = max(range(nvar), key=lambda v: (counts[v], -v))
        if counts[best] >= 2:
            inner = {}
            rest = {}
            for mon, c in terms.items():
                if mon[best]:
                    lowered = list(mon)
                    lowered[best] -= 1
                    inner[tuple(lowered)] = c
                else:
                    rest[mon] = c
            out = self._new(f"{self._var(best)} * {self.emit(inner)}")
            if rest:
                out = self._new(f"{out} + {self.emit(rest)}")
        else:
            parts = [self._term(mon, c) for mon, c in sorted(terms.items())]
            out = parts[0]
            for part in parts[1:]:
                out = self._new(f"{out} + {part}")
        self.memo[key] = out
        return out

    def _term(self, mon: Monomial, c: float) -> str:
        if not any(mon):
            return f"({c!r})"
        key = ("term", mon, c)
        if key not in self.memo:
            name = self._monomial(mon)
            if c == 1.0:
                self.memo[key] = name
            elif c == -1.0:
                self.memo[key] = self._new(f"-{name}")
            else:
                self.memo[key] = self._new(f"({c!r}) * {name}")
        return self.memo[key]

    def trig_lines(self) -> list[str]:
        """The sines and cosines the code uses, first: sq_i, cq_i = sincos(q_i + offset_i)."""
        n = self.space.n
        lines = []
        for i in range(n):
            angle = f"q[{i}]" + (
                f" + ({self.space.offsets[i]!r})" if self.space.offsets.get(i, 0.0) else ""
            )
            if i in self.used_trig or i + n in self.used_trig:
                lines.append(f"sq{i}, cq{i} = kernels.sincos({angle})")
        return lines


def count_terms(values: Iterable[object]) -> int:
    """Terms of the cleaned polynomials among ``values`` (numbers count as one)."""
    return sum(len(v.cleaned()) if isinstance(v, _Poly) else 1 for v in values)
