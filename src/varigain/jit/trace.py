"""The tracer: the kernels' own Python code run on symbols, recorded as a tape of operations.

:func:`chain_terms_twin` is :func:`varigain.dynamics.kernels.chain_terms` as plain Python
(numba's ``py_func``), which runs on any number type with arithmetic, comparisons and
``.sincos()``; the symbol class ``_Sym`` is the tracer's, recording each operation on a tape
(constant sub-expressions folded in IEEE double, exact identities applied, repeats computed
once), and :func:`live_body` writes the operations the outputs need as Python lines.
"""

from __future__ import annotations

import types
from collections.abc import Callable

from numba.core.dispatcher import Dispatcher

from varigain.dynamics import kernels


class _Tape:
    """The recorded operations: name, expression and operands of each, in order.

    A guard (a comparison the kernel branches on) is recorded with the name "": the traced
    code takes the branch where it holds, and the generated code returns early where it does
    not (:func:`live_body`).
    """

    def __init__(self) -> None:
        self.ops: list[tuple[str, str, tuple[str, ...]]] = []
        self.seen: dict[str, _Sym] = {}

    def emit(self, expr: str, operands: tuple[object, ...]) -> _Sym:
        if expr in self.seen:
            return self.seen[expr]
        sym = _Sym(self, f"t{len(self.ops)}")
        self.ops.append((sym.name, expr, tuple(o.name for o in operands if isinstance(o, _Sym))))
        self.seen[expr] = sym
        return sym

    def guard(self, expr: str, operands: tuple[object, ...]) -> bool:
        self.ops.append(("", expr, tuple(o.name for o in operands if isinstance(o, _Sym))))
        return True


def live_body(tape: _Tape, stores: list[tuple[str, object]], fail: str | None = None) -> list[str]:
    """The recorded operations an output or a guard needs, in order, then the stores.

    A guard becomes ``if not (condition): return fail``, where it was recorded: right only for
    a kernel whose every comparison on the state guards a return of ``fail`` (the solves).
    A kernel without one (``fail`` None) must not compare.
    """
    live = {v.name for _, v in stores if isinstance(v, _Sym)}
    body = []
    for sym, expr, operands in reversed(tape.ops):
        if sym == "":
            if fail is None:
                raise AssertionError(f"the traced kernel branches on its state: {expr}")
            live.update(operands)
            body.append(f"if not ({expr}): return {fail}")
        elif sym in live:
            live.update(operands)
            body.append(f"{sym} = {expr}")
    body.reverse()
    return body + [f"{target} = {_text(value)}" for target, value in stores]


def _text(x: object) -> str:
    if isinstance(x, _Sym):
        return x.name
    return f"({float(x)!r})"  # type: ignore[arg-type]  # repr round-trips a double exactly


def _const(x: object) -> bool:
    return not isinstance(x, _Sym)


class _Sym:
    """A value that depends on the state; arithmetic on it records an operation."""

    __slots__ = ("name", "tape")

    def __init__(self, tape: _Tape, name: str) -> None:
        self.tape = tape
        self.name = name

    def _op(self, a: object, op: str, b: object) -> _Sym:
        return self.tape.emit(f"{_text(a)} {op} {_text(b)}", (a, b))

    def _neg(self, a: _Sym) -> _Sym:
        return self.tape.emit(f"-{a.name}", (a,))

    def __add__(self, b: object) -> object:
        return self if _const(b) and b == 0.0 else self._op(self, "+", b)

    def __radd__(self, a: object) -> object:
        return self if a == 0.0 else self._op(a, "+", self)

    def __sub__(self, b: object) -> object:
        return self if _const(b) and b == 0.0 else self._op(self, "-", b)

    def __rsub__(self, a: object) -> object:
        return self._neg(self) if a == 0.0 else self._op(a, "-", self)

    def __mul__(self, b: object) -> object:
        if _const(b):
            if b == 0.0:
                return 0.0
            if b == 1.0:
                return self
            if b == -1.0:
                return self._neg(self)
        return self._op(self, "*", b)

    def __rmul__(self, a: object) -> object:
        return self.__mul__(a) if a in (0.0, 1.0, -1.0) else self._op(a, "*", self)

    def __truediv__(self, b: object) -> object:
        return self if _const(b) and b == 1.0 else self._op(self, "/", b)

    def __rtruediv__(self, a: object) -> object:
        return 0.0 if a == 0.0 else self._op(a, "/", self)

    def __neg__(self) -> _Sym:
        return self._neg(self)

    def __gt__(self, b: object) -> bool:
        return self.tape.guard(f"{self.name} > {_text(b)}", (self, b))

    def sqrt(self) -> _Sym:  # np.sqrt of an object calls it
        return self.tape.emit(f"np.sqrt({self.name})", (self,))

    def sincos(self) -> tuple[_Sym, _Sym]:
        pair = self.tape.emit(f"kernels.sincos({self.name})", (self,))
        return pair.tape.emit(f"{pair.name}[0]", (pair,)), pair.tape.emit(
            f"{pair.name}[1]", (pair,)
        )


def _traced_sincos(x: object) -> tuple[object, object]:
    """:func:`varigain._numerics.sincos` as the tracers see it: one primitive, two values."""
    return x.sincos()  # type: ignore[attr-defined]  # joint angles are always symbolic here


def chain_terms_twin() -> Callable[..., None]:
    """:func:`kernels.chain_terms` as plain Python, for any number type with ``.sincos()``.

    The tracers here run it on symbols; :mod:`varigain.design.interval` on intervals.
    """
    return python_twin(kernels)["chain_terms"]  # type: ignore[return-value]


def python_twin(module: types.ModuleType) -> dict[str, object]:
    """The module's globals with every compiled function replaced by its Python original.

    ``sincos`` stays a primitive: the symbolic values record it (or, as polynomials, turn it
    into their variables) instead of running its argument reduction.
    """
    env = dict(vars(module))
    for key, obj in list(env.items()):
        if isinstance(obj, Dispatcher):
            f = obj.py_func
            env[key] = types.FunctionType(f.__code__, env, key, f.__defaults__, f.__closure__)
    env["sincos"] = _traced_sincos
    return env
