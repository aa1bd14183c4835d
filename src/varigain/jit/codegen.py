"""Straight-line model kernels for one robot, generated from :func:`kernels.chain_terms`.

The generic kernel walks the chain in loops and reads the DH, mass and inertia data from
arrays. For a given robot most of that arithmetic is on constants, and much of it on exact
zeros and ones (alpha = +-pi/2, a_i = 0, principal-axis inertias). :func:`model_source` runs
the generic kernel's own Python code once on symbolic values, in two ways, and keeps the
shorter result:

    * as polynomials in cos and sin of the joint angles and in the joint velocities
      (:mod:`varigain.jit.polynomial`): expanded, with s_i^2 = 1 - c_i^2, the terms that
      vanish for the robot's data cancel, and the rest is written as nested Horner forms.
      For the PUMA 560 that is 272 operations and three sine-cosine pairs for the plant's
      terms, where the kernel's own operations on the state number 681. The values differ
      from the generic kernel's by rounding (at most 3 ulp of each output's range, tested).
    * as the kernel's own operations on the state, recorded in order (the fallback for a
      kernel or a chain whose expansion is too large): constant sub-expressions are evaluated
      once at generation time (in IEEE double, as the kernel would); only exact identities are
      applied (``x + 0``, ``x * 1``, ``x * 0`` -- the state is finite wherever the loop
      evaluates it; the loop's guard stops a run at the first non-finite state --, ``x * -1``,
      ``0 - x``, ``x / 1``); identical expressions are computed once, and operations no output
      needs are dropped.

There is one algorithm to read and test (:func:`kernels.chain_terms`); this module only
specialises it.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import re
import stat
import sys
import tempfile
import threading
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numba.core.dispatcher import Dispatcher

from varigain.bundles import ChainData, ModelTerms, TaskData
from varigain.dynamics import kernels
from varigain.jit import polynomial
from varigain.tasks.error import POSITION

#: Arguments of every generated model function, as the loop calls it.
SIGNATURE = "chain, task, q, qd, ws, out"


class _Tape:
    """The recorded operations: name, expression and operands of each, in order.

    A guard (a comparison the kernel branches on) is recorded with the name "": the traced
    code takes the branch where it holds, and the generated code returns early where it does
    not (:func:`_live_body`).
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


def _live_body(
    tape: _Tape, stores: list[tuple[str, object]], fail: str | None = None
) -> list[str]:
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
    return _python_twin(kernels)["chain_terms"]  # type: ignore[return-value]


def _python_twin(module: types.ModuleType) -> dict[str, object]:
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


def model_source(
    chain: ChainData, task: TaskData, name: str = "model_terms", skip: tuple[str, ...] = ()
) -> str:
    """Source of ``name(chain, task, q, qd, ws, out)`` for one chain's data and task.

    ``chain`` and ``task`` are the bundles the loop would pass (:meth:`SerialChain.kernel_data`,
    :meth:`PositionTask.data`); the generated function fills the same outputs as
    :func:`kernels.chain_terms` and ignores ``chain``, ``task`` and ``ws``. Outputs named in
    ``skip`` (of M, c, g, p, J, jdqd) are left untouched, and what only they need is dropped.
    The body is the shorter of the expanded polynomials (:mod:`.polynomial`) and the traced
    operations. A pose task's frame is not folded in: the code reads ``task.frame`` at run
    time, so one module serves every frame (a scenario's choice), and a new frame compiles
    nothing.
    """
    if task.kind == POSITION:  # only a pose reads the tool's orientation
        skip = (*skip, "R")
    chain_terms = _python_twin(kernels)["chain_terms"]
    bodies = [_traced_body(chain_terms, chain, task, skip)]
    try:
        if task.kind == POSITION:  # a pose's frame is read at run time: traced only
            bodies.append(_polynomial_body(chain_terms, chain, task, skip))
    except (polynomial.NotPolynomial, TypeError):
        pass  # the chain's kernel leaves the polynomial form: keep the traced operations
    body = min(bodies, key=len)
    lines = [
        "@njit(cache=True, inline='always')",
        f"def {name}({SIGNATURE}):  # noqa: ARG001 -- chain, task, ws: the generic kernel's",
        f"    {', '.join(ModelTerms._fields)} = out",
        *(f"    {line}" for line in body),
    ]
    return "\n".join(lines) + "\n"


def solver_source(n: int, name: str = "inertia_solve") -> str:
    """Source of ``name(A, b, L, x)``: :func:`kernels.spd_solve` for n unknowns, traced.

    The same operations on A's and b's entries in the same order, written out: no loop, no
    index arithmetic, no scratch (``L`` is ignored), and a pivot that is not positive
    returns False where the kernel would (measured for n = 7: 42 ns per solve against 145 ns
    for the kernel's loops).
    """
    tape = _Tape()
    A = np.array([[_Sym(tape, f"A[{i}, {j}]") for j in range(n)] for i in range(n)], dtype=object)
    b = np.array([_Sym(tape, f"b[{i}]") for i in range(n)], dtype=object)
    x = np.zeros(n, dtype=object)
    _python_twin(kernels)["spd_solve"](A, b, np.zeros((n, n), dtype=object), x)  # type: ignore[operator]
    lines = [
        "@njit(cache=True, inline='always')",
        f"def {name}(A, b, L, x):  # noqa: ARG001 -- L: the generic solve's scratch",
        *(f"    {line}" for line in _live_body(tape, [(f"x[{i}]", x[i]) for i in range(n)],
                                                "False")),
        "    return True",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


def inverse_source(n: int, m: int, name: str = "task_inverse") -> str:
    """Source of ``name(terms, work)``: :func:`kernels.task_inverse_in` for n > m, traced.

    It fills ``work.Jinv`` with J# from ``terms.J`` and ``terms.M`` as
    :func:`varigain.control.law.task_inverse` does, by the same operations in the same order,
    written out (measured on the Panda: 3.41 against 3.28 us per loop sample); a pivot that is
    not positive marks the inverse as not existing (:func:`law.singular_inverse`).
    """
    tape = _Tape()
    J = np.array([[_Sym(tape, f"J[{r}, {i}]") for i in range(n)] for r in range(m)], dtype=object)
    M = np.array([[_Sym(tape, f"M[{i}, {j}]") for j in range(n)] for i in range(n)], dtype=object)
    out = np.zeros((n, m), dtype=object)
    scratch = np.zeros((kernels.TASK_INVERSE_SLOTS, n, n), dtype=object)
    _python_twin(kernels)["task_inverse_in"](J, M, out, scratch, n, m)  # type: ignore[operator]
    stores = [(f"out[{i}, {r}]", out[i, r]) for i in range(n) for r in range(m)]
    lines = [
        "@njit(cache=True, inline='always')",
        f"def {name}(terms, work):",
        "    J, M, out = terms.J, terms.M, work.Jinv",
        *(f"    {line}" for line in _live_body(tape, stores, "law.singular_inverse(out)")),
    ]
    return "\n".join(lines) + "\n"


def _run(
    chain_terms: object, chain: ChainData, task: TaskData, q: np.ndarray, qd: np.ndarray
) -> dict[str, np.ndarray]:
    """The outputs of ``chain_terms`` at symbolic (q, qd), by name."""
    n, m = chain.joints.shape[0], task.rows.shape[0]
    out = ModelTerms(
        np.zeros((n, n), dtype=object), np.zeros(n, dtype=object), np.zeros(n, dtype=object),
        np.zeros(m, dtype=object), np.zeros((m, n), dtype=object), np.zeros(m, dtype=object),
        np.zeros((3, 3), dtype=object),
    )  # fmt: skip
    ws = np.zeros(kernels.STRIDE * n, dtype=object)
    chain_terms(chain, task, q, qd, ws, out)  # type: ignore[operator]
    return out._asdict()


def _stores(outs: dict[str, np.ndarray], skip: tuple[str, ...]) -> list[tuple[str, object]]:
    return [
        (f"{key}[{', '.join(map(str, idx))}]", arr[idx])
        for key, arr in outs.items()
        if key not in skip
        for idx in np.ndindex(arr.shape)
    ]


def _traced_body(
    chain_terms: object, chain: ChainData, task: TaskData, skip: tuple[str, ...]
) -> list[str]:
    """The kernel's own operations on the state, constants folded (module doc)."""
    n = chain.joints.shape[0]
    tape = _Tape()
    q = np.array([_Sym(tape, f"q[{i}]") for i in range(n)], dtype=object)
    qd = np.array([_Sym(tape, f"qd[{i}]") for i in range(n)], dtype=object)
    if task.kind != POSITION:  # the task frame is data, read at run time: not in the code
        frame = np.array([[_Sym(tape, f"task.frame[{i}, {j}]") for j in range(3)]
                          for i in range(3)], dtype=object)  # fmt: skip
        task = TaskData(task.kind, task.rows, frame)
    return _live_body(tape, _stores(_run(chain_terms, chain, task, q, qd), skip))


def _polynomial_body(
    chain_terms: object, chain: ChainData, task: TaskData, skip: tuple[str, ...]
) -> list[str]:
    """The outputs as Horner forms of their polynomials in cos, sin of q and qd."""
    space, q, qd = polynomial.variables(chain.joints.shape[0])
    outs = _run(chain_terms, chain, task, q, qd)
    stores = _stores(outs, skip)
    if polynomial.count_terms(v for _, v in stores) > polynomial.MAX_TERMS:
        raise polynomial.NotPolynomial("the expansion is too large to be worth it")
    emitter = polynomial.Emitter(space)
    stores = [(target, emitter.value(v)) for target, v in stores]
    return (
        emitter.trig_lines() + emitter.lines + [f"{target} = {value}" for target, value in stores]
    )


def cache_dir() -> Path:
    """Where generated modules live.

    $VARIGAIN_CACHE_DIR, else ``varigain`` under $NUMBA_CACHE_DIR, else under the user's
    cache folder ($XDG_CACHE_HOME or ~/.cache); :func:`load_generated` falls back to the
    temporary folder when that is not writable.
    """
    explicit = os.environ.get("VARIGAIN_CACHE_DIR")
    if explicit:
        return Path(explicit)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "varigain"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "varigain"


#: Re-entrant: a generated module may load another as it is imported (the loop its unpacker).
_LOCK = threading.RLock()
_MODULES: dict[str, types.ModuleType] = {}


def load_generated(source: str, prefix: str) -> types.ModuleType:
    """Import ``source`` as a module backed by a file in :func:`cache_dir`.

    A file (not ``exec``) because numba caches compiled code per source file: the name holds
    a hash of the source, so different robots or versions never share a cache entry, and an
    existing file is not rewritten (its time stamp is part of numba's cache key).
    """
    digest = hashlib.sha256(source.encode() + source_fingerprint(source)).hexdigest()[:20]
    stem = f"{prefix}_{digest}"
    with _LOCK:
        if stem in _MODULES:
            return _MODULES[stem]
        path = _write_once(stem, source)
        _prune(path.parent, prefix, keep=stem)
        spec = importlib.util.spec_from_file_location(f"varigain_generated.{stem}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _MODULES[stem] = module
        return module


#: Generated modules kept per prefix (robot or shape) in the cache folder; older ones (other
#: versions of varigain, other data) are deleted with their compiled code, newest kept.
KEEP_GENERATED = 4


def _prune(folder: Path, prefix: str, keep: str) -> None:
    """Delete all but the KEEP_GENERATED newest generated modules of ``prefix`` in ``folder``.

    Only files this module writes are touched: ``PREFIX_<20 hex>.py`` and numba's cache files
    of those modules in ``__pycache__`` (named after the module).
    """
    pattern = re.compile(rf"^{re.escape(prefix)}_[0-9a-f]{{20}}\.py$")
    try:
        ours = [p for p in folder.iterdir() if pattern.match(p.name)]
        ours.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in ours[KEEP_GENERATED:]:
        if old.stem == keep:
            continue
        try:
            old.unlink()
            for cached in (folder / "__pycache__").glob(f"{old.stem}.*.nb[ic]"):
                cached.unlink()
        except OSError:
            continue


def _imported(source: str, package: str) -> set[str]:
    """The varigain modules ``source`` imports, by name.

    ``from varigain.x import y`` gives ``varigain.x`` and ``varigain.x.y`` (a file only when
    ``y`` is a module). Imports under ``if TYPE_CHECKING:`` never run, so they do not count
    (the package's face names its whole API there for type checkers).
    """
    tree = ast.parse(source)
    unrun = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING")
        for stmt in node.body
        for inner in ast.walk(stmt)
    }
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in unrun:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found.update(n for n in names if n == package or n.startswith(package + "."))
    return found


def import_closure(source: str) -> list[Path]:
    """The varigain source files that code ``source`` runs can reach by imports, sorted.

    A package's ``__init__.py`` counts, as importing from the package runs it.
    """
    root = Path(__file__).resolve().parents[1]
    package = root.name
    seen: set[Path] = set()
    todo = [source]
    while todo:
        for name in _imported(todo.pop(), package):
            parts = name.split(".")[1:]
            for k in range(len(parts) + 1):  # the packages on the way are run too
                base = root.joinpath(*parts[:k])
                for path in (base / "__init__.py", base.with_suffix(".py")):
                    if k and path == base / "__init__.py" and not base.is_dir():
                        continue
                    if path.is_file() and path not in seen:
                        seen.add(path)
                        todo.append(path.read_text())
    return sorted(seen)


def source_fingerprint(source: str) -> bytes:
    """Hash of the varigain source files the generated module can reach (its import closure).

    The generated module calls into them, and numba's cache only checks the time stamp of the
    calling file, so a change of any of them must give a new generated file; a change of any
    other (the report, the CLI) must not recompile the loops.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in import_closure(source):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.digest()


def _private_fallback() -> Path | None:
    """The fallback folder in the temporary directory, if it is safe to use.

    Code is imported from it, so it must be this user's alone: created with owner-only
    permissions, and not used when it is a link, belongs to someone else or others may write
    into it (on a shared machine anyone can create a folder of that name first).
    """
    user = getattr(os, "getuid", lambda: 0)()
    folder = Path(tempfile.gettempdir()) / f"varigain-{user}"
    try:
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError:
        return None
    try:
        st = os.lstat(folder)
    except OSError:
        return None
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != user or st.st_mode & 0o022:
        return None
    return folder


def _write_once(stem: str, source: str) -> Path:
    for folder in (cache_dir(), None):
        if folder is None and (folder := _private_fallback()) is None:
            break
        path = folder / f"{stem}.py"
        try:
            if path.is_file() and path.read_text() == source:
                return path
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            os.replace(tmp, path)  # atomic: a concurrent reader sees all of it or nothing
            return path
        except OSError:
            continue
    raise OSError(
        f"no writable folder for generated kernels (tried {cache_dir()} and a private folder "
        "in the temporary directory); set VARIGAIN_CACHE_DIR to a folder of yours"
    )
