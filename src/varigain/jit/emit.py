"""The emitter: straight-line model kernels for one robot, from :func:`kernels.chain_terms`.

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

import numpy as np

from varigain.bundles import ChainData, ModelTerms, TaskData
from varigain.dynamics import kernels
from varigain.jit import polynomial
from varigain.jit.trace import _Sym, _Tape, live_body, python_twin
from varigain.tasks.error import POSITION

#: Arguments of every generated model function, as the loop calls it.
SIGNATURE = "chain, task, q, qd, ws, out"
#: How a generated function is inlined into the loop: numba copies its IR into every call site
#: (two in the loop's samples, one in the controller's step), or LLVM inlines it (numba's
#: ``forceinline``), typed and lowered once. Measured on this project's 2-core machine,
#: interleaved: the Panda's loop compiled in 70 s with LLVM's instead of 123 s, at 0.8 GB of
#: peak memory instead of 2.4 GB, and ran at 246-251x against 154-223x real time; the PUMA's
#: compiled in 64 s against 68 s at the same speed, but its controller's step then rounded
#: the model's terms apart from the loop's (an ulp of x on most samples, where numba's copies
#: give the same bits). The law and the small kernels keep numba's inlining: with LLVM's for
#: them too, the PUMA's loop compiled in 41-60 s but ran 10-35 % slower.
INLINED = "@njit(cache=True, inline='always')"
LINKED = "@njit(cache=True, forceinline=True)"
#: Model terms longer than this many lines are inlined by LLVM, with the loop's other generated
#: functions (the PUMA's are 400 lines, the six- and seven-joint arms' 1600 and more).
LONG_BODY = 1000


def model_source(
    chain: ChainData,
    task: TaskData,
    name: str = "model_terms",
    skip: tuple[str, ...] = (),
    decorator: str | None = None,
) -> str:
    """Source of ``name(chain, task, q, qd, ws, out)`` for one chain's data and task.

    ``chain`` and ``task`` are the bundles the loop would pass (:meth:`SerialChain.kernel_data`,
    :meth:`PositionTask.data`); the generated function fills the same outputs as
    :func:`kernels.chain_terms` and ignores ``chain``, ``task`` and ``ws``. Outputs named in
    ``skip`` (of M, c, g, p, J, jdqd) are left untouched, and what only they need is dropped.
    The body is the shorter of the expanded polynomials (:mod:`.polynomial`) and the traced
    operations. A pose task's frame is not folded in: the code reads ``task.frame`` at run
    time, so one module serves every frame (a scenario's choice), and a new frame compiles
    nothing. ``decorator``: :data:`INLINED` or :data:`LINKED`; None: by the body's length
    (:data:`LONG_BODY`).
    """
    if task.kind == POSITION:  # only a pose reads the tool's orientation
        skip = (*skip, "R")
    chain_terms = python_twin(kernels)["chain_terms"]
    bodies = [_traced_body(chain_terms, chain, task, skip)]
    try:
        if task.kind == POSITION:  # a pose's frame is read at run time: traced only
            bodies.append(_polynomial_body(chain_terms, chain, task, skip))
    except (polynomial.NotPolynomial, TypeError):
        pass  # the chain's kernel leaves the polynomial form: keep the traced operations
    body = min(bodies, key=len)
    if decorator is None:
        decorator = LINKED if len(body) > LONG_BODY else INLINED
    lines = [
        decorator,
        f"def {name}({SIGNATURE}):  # noqa: ARG001 -- chain, task, ws: the generic kernel's",
        f"    {', '.join(ModelTerms._fields)} = out",
        *(f"    {line}" for line in body),
    ]
    return "\n".join(lines) + "\n"


def solver_source(n: int, name: str = "inertia_solve", decorator: str = INLINED) -> str:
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
    python_twin(kernels)["spd_solve"](A, b, np.zeros((n, n), dtype=object), x)  # type: ignore[operator]
    lines = [
        decorator,
        f"def {name}(A, b, L, x):  # noqa: ARG001 -- L: the generic solve's scratch",
        *(f"    {line}" for line in live_body(tape, [(f"x[{i}]", x[i]) for i in range(n)],
                                                "False")),
        "    return True",
    ]  # fmt: skip
    return "\n".join(lines) + "\n"


def inverse_source(n: int, m: int, name: str = "task_inverse", decorator: str = INLINED) -> str:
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
    python_twin(kernels)["task_inverse_in"](J, M, out, scratch, n, m)  # type: ignore[operator]
    stores = [(f"out[{i}, {r}]", out[i, r]) for i in range(n) for r in range(m)]
    lines = [
        decorator,
        f"def {name}(terms, work):",
        "    J, M, out = terms.J, terms.M, work.Jinv",
        *(f"    {line}" for line in live_body(tape, stores, "law.singular_inverse(out)")),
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
        np.zeros((3, 3), dtype=object), np.zeros((0, 0), dtype=object),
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
    return live_body(tape, _stores(_run(chain_terms, chain, task, q, qd), skip))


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
