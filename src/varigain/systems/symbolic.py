"""A system written in SymPy: expressions or a Lagrangian, turned into the model's functions.

The user's file defines ``model()``, which returns a dict:

* ``q``, ``qd``: the coordinates and their rates, SymPy symbols (n each);
* ``p``: the parameters, symbols, in the order of the parameter vector;
* ``y``: the outputs, expressions in q and p (m);
* either ``M`` (n x n) and ``h`` (n), or ``L``, the Lagrangian T - V, from which
  M = d^2 L / dqd^2 and h = (d^2 L / dqd dq) qd - dL/dq; with ``L``, ``h_extra`` (n) adds the
  forces it does not hold (friction, damping);
* optionally ``G`` (n x n), the actuation map (default the identity).

varigain differentiates the output (J = dy/dq, Jdot qd = d(J qd)/dq qd), eliminates common
subexpressions, and prints the four functions of :data:`varigain.systems.functions.SIGNATURES`
as plain Python (``math`` only) into a file of its cache, which is then loaded as any user's
model file (:func:`varigain.systems.functions.load_file`): the same checks, the same compiled
loop. The file's name holds a digest of the printed source, so a changed model is new code.
"""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path
from typing import Any

from varigain.errors import ModelError
from varigain.jit.cache import _write_once
from varigain.systems.functions import Functions, load_file


def _model_of(path: Path) -> Any:
    """The dict the file's ``model()`` returns (the file run as a module of its own)."""
    try:
        import sympy  # noqa: F401 -- only to say it is missing
    except ImportError:
        raise ModelError("a SymPy model needs SymPy: pip install 'varigain[symbolic]'") from None
    spec = importlib.util.spec_from_file_location(f"varigain_sympy_{path.stem}", path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ModelError(f"cannot read the SymPy model file {path.name}")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        return module.model()
    except Exception as exc:  # noqa: BLE001 -- any failure of the user's code
        raise ModelError(f"the SymPy model file {path.name} failed as it was run: "
                         f"{type(exc).__name__}: {exc}") from None  # fmt: skip


def symbol_names(path: Path) -> tuple[list[str], int]:
    """The names of the model's q symbols, and its number of outputs."""
    made = _model_of(path)
    return [str(s) for s in made["q"]], len(list(made["y"]))


def load_symbolic(path: Path) -> tuple[Functions, list[str], int]:
    """The functions of the SymPy model in ``path`` (its ``model()``), printed and loaded.

    Returns them with the names of the model's q symbols and its number of outputs, so that
    the user's file runs once.

    Raises:
        ModelError: SymPy is not installed, the file cannot be run, or its model is not one.
    """
    made = _model_of(path)
    source = model_source(made, path.name)
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    # written as the loops' generated modules are: once, whole, in this user's cache folder
    target = _write_once(f"sympy_{path.stem}_{digest}", source)
    functions = load_file(target)
    named = Functions(functions.python, functions.compiled, functions.digest, path.name)
    return named, [str(s) for s in made["q"]], len(list(made["y"]))


def model_source(made: Any, origin: str) -> str:
    """The Python source of the model's four functions, from ``model()``'s dict ``made``."""
    import sympy as sp

    if not isinstance(made, dict):
        raise ModelError(f"{origin}: model() must return a dict; got {type(made).__name__}")
    for key in ("q", "qd", "p", "y"):
        if key not in made:
            raise ModelError(f"{origin}: model() has no {key!r} (it needs q, qd, p, y and "
                             "either M and h or L)")  # fmt: skip
    q, qd, p = (list(made[k]) for k in ("q", "qd", "p"))
    n = len(q)
    if len(qd) != n:
        raise ModelError(f"{origin}: q has {n} symbols and qd {len(qd)}")
    if "L" in made:
        L = sp.sympify(made["L"])
        M = sp.hessian(L, qd)
        dLdqd = sp.Matrix([sp.diff(L, v) for v in qd])
        h = dLdqd.jacobian(q) * sp.Matrix(qd) - sp.Matrix([sp.diff(L, v) for v in q])
        if "h_extra" in made:
            h = h + sp.Matrix(made["h_extra"])
    elif "M" in made and "h" in made:
        M, h = sp.Matrix(made["M"]), sp.Matrix(made["h"])
    else:
        raise ModelError(f"{origin}: model() needs either M and h or a Lagrangian L")
    y = sp.Matrix(made["y"])
    J = y.jacobian(q)
    jdqd = (J * sp.Matrix(qd)).jacobian(q) * sp.Matrix(qd)
    if M.shape != (n, n) or h.shape != (n, 1):
        raise ModelError(f"{origin}: M must be {n} x {n} and h {n} long; got {M.shape} and "
                         f"{h.shape}")  # fmt: skip
    # the state's and parameters' symbols as array reads, under names that are identifiers
    names = {s: sp.Symbol(f"_q{i}") for i, s in enumerate(q)}
    names |= {s: sp.Symbol(f"_qd{i}") for i, s in enumerate(qd)}
    names |= {s: sp.Symbol(f"_p{i}") for i, s in enumerate(p)}
    m = y.shape[0]
    parts = [
        f'"""The model of {origin}, printed by varigain.systems.symbolic. Do not edit."""',
        "",
        "import math",
        "",
        _function("inertia", "p, q, M", [(f"M[{i}, {j}]", M[i, j])
                                        for i in range(n) for j in range(n)], names),
        _function("bias", "p, q, qd, h", [(f"h[{i}]", h[i]) for i in range(n)], names),
        _function("output", "p, q, qd, y, J, jdqd",
                  [(f"y[{r}]", y[r]) for r in range(m)]
                  + [(f"J[{r}, {j}]", J[r, j]) for r in range(m) for j in range(n)]
                  + [(f"jdqd[{r}]", jdqd[r]) for r in range(m)], names),
    ]  # fmt: skip
    if "G" in made:
        G = sp.Matrix(made["G"])
        if G.shape != (n, n):
            raise ModelError(f"{origin}: G must be {n} x {n}; got {G.shape}")
        parts.append(_function("actuation", "p, q, G", [(f"G[{i}, {j}]", G[i, j])
                                                        for i in range(n) for j in range(n)],
                               names))  # fmt: skip
    return "\n".join(parts)


def _function(name: str, args: str, outs: list[tuple[str, Any]], names: dict) -> str:
    """One function: the symbols it reads unpacked, common subexpressions, then its outputs."""
    import sympy as sp
    from sympy.printing.pycode import PythonCodePrinter

    printer = PythonCodePrinter({"fully_qualified_modules": True})
    exprs = [sp.sympify(e).xreplace(names) for _, e in outs]
    temps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_t"))
    used = set().union(*(e.free_symbols for e in exprs)) if exprs else set()
    lines = [f"def {name}({args}):", f'    """{name} of the SymPy model."""']
    for s in sorted(used, key=lambda s: s.name):
        kind, index = ("qd", s.name[3:]) if s.name.startswith("_qd") else (
            ("q", s.name[2:]) if s.name.startswith("_q") else ("p", s.name[2:]))  # fmt: skip
        if kind in args.split(", "):
            lines.append(f"    {s.name} = {kind}[{index}]")
    for sym, expr in temps:
        lines.append(f"    {sym} = {printer.doprint(expr)}")
    for (target, _), expr in zip(outs, reduced, strict=True):
        lines.append(f"    {target} = {printer.doprint(sp.sympify(expr))}")
    return "\n".join(lines) + "\n\n"
