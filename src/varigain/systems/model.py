"""Any fully actuated second-order system, M(q) qdd + h(q, qd) = G(q) u, with an output y = phi(q).

The paper closes by saying its controller applies to any second-order non-linear system that
allows feedback linearisation. A :class:`System` is such a model, written by its user as the
functions of :data:`varigain.systems.functions.SIGNATURES`: the law of eq. (6) inverts it in
the output's coordinates (tau = M J^-1 (a - Jdot qd) + h), the actuation map turns tau into
the inputs (u = G^-1 tau), and the plant integrates it with u held between samples, in the
same compiled loop as the arms (:mod:`varigain.sim.loop`). Its parameters are data: a new
parameter vector runs the same compiled loop.

Units are the user's, and the model says which (:attr:`System.units`); SI is expected.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numba.core.errors import NumbaError

from varigain.bundles import POSITION, ModelTerms, SystemData, TaskData
from varigain.errors import ConfigError, ModelError
from varigain.plant.contact import PlaneContact
from varigain.plant.plant import Plant
from varigain.systems.functions import SIGNATURES, Functions, load_file

#: The sampled states at which a model is checked when it is made (:func:`check_model`).
CHECK_STATES = 8


@dataclass(frozen=True)
class ActuatorLimits:
    """Bounds on each input u_j, lower <= u_j <= upper, in the input's unit.

    Attributes:
        lower: (n,) the lower bounds (-inf: none).
        upper: (n,) the upper bounds (inf: none).
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        """Validate: two vectors of one length, not NaN, lower < upper."""
        lo, hi = (np.array(getattr(self, k), dtype=float).reshape(-1) for k in ("lower", "upper"))
        if lo.shape != hi.shape or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ConfigError(f"actuator limits must be two vectors of one length, not NaN; "
                              f"got lower {lo.tolist()} and upper {hi.tolist()}")  # fmt: skip
        if np.any(lo >= hi):
            raise ConfigError(f"actuator limits need lower < upper per input; got lower "
                              f"{lo.tolist()} and upper {hi.tolist()}")  # fmt: skip
        for name, arr in (("lower", lo), ("upper", hi)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def symmetric(cls, bound: object) -> ActuatorLimits:
        """|u_j| <= bound_j."""
        b = np.array(bound, dtype=float).reshape(-1)
        return cls(-b, b)

    def as_array(self) -> np.ndarray:
        """Rows (lower, upper), shape (2, n), as the loop reads them."""
        return np.vstack([self.lower, self.upper])

    def room_rows(self) -> np.ndarray:
        """The rows the drives law reads (:func:`varigain.control.room.drive_rows`).

        A torque-limited drive per input (Km = R = gear = 1, no voltage limit) with the
        current limits [lower - z, upper - z] about an offset z, the box's point nearest zero:
        the law's utilisation u keeps each input within z + u (lower - z) .. z + u (upper - z),
        a fraction u of each bound's distance from zero input (for u = i^2 in [0, 4], [0, 4u]).
        A ConfigError where an input has no bound: the law's room needs both.
        """
        open_ = ~(np.isfinite(self.lower) & np.isfinite(self.upper))
        if open_.any():
            j = int(np.argmax(open_))
            raise ConfigError(f"the drives law needs a lower and an upper limit on every input; "
                              f"input {j} has [{self.lower[j]:g}, {self.upper[j]:g}]")  # fmt: skip
        n = self.lower.shape[0]
        z = np.clip(0.0, self.lower, self.upper)
        ones = np.ones(n)
        return np.vstack([ones, ones, self.upper - z, np.full(n, np.inf), ones,
                          self.lower - z, z])  # fmt: skip


@dataclass(frozen=True)
class OutputTask:
    """A system's output y = phi(q), all of its rows: what the law tracks on a system."""

    labels: tuple[str, ...]
    kind: ClassVar[int] = POSITION
    name: ClassVar[str] = "output"

    @property
    def dimension(self) -> int:
        """m, the number of outputs."""
        return len(self.labels)

    @property
    def position_rows(self) -> int:
        """Every row is a coordinate the error is a difference of (no rotation rows)."""
        return len(self.labels)

    @property
    def rows(self) -> tuple[int, ...]:
        """The rows' indices, 0 .. m - 1."""
        return tuple(range(len(self.labels)))

    def data(self) -> TaskData:
        """The task as the kernels read it (the system's output function ignores the rows)."""
        return TaskData(self.kind, np.arange(self.dimension, dtype=np.int64), np.eye(3))

    def check(self, system: Any) -> OutputTask:
        """This task, if ``system`` has these outputs; else a ConfigError."""
        if not isinstance(system, System) or system.outputs != self.labels:
            raise ConfigError(f"an output task on {self.labels} needs a system with those "
                              f"outputs; got {getattr(system, 'name', system)!r}")  # fmt: skip
        return self


@dataclass(frozen=True, eq=False)
class System:
    """A fully actuated second-order system and its output, as the loop controls it.

    Attributes:
        name: for results and messages.
        functions: its model functions (:func:`varigain.systems.functions.functions_of`).
        params: the parameter vector p its functions read; changing it never recompiles.
        coordinates: the names of q, one per coordinate (n).
        outputs: the names of y (m <= n).
        limits: bounds on the inputs u, or None: unbounded.
        joint_limits: (n, 2) the region of q the model is valid in; a run that leaves it stops
            (the loop's joint-limit guard). None: unbounded.
        home: (n,) a nominal state q; None: the middle of finite limits, else zero.
        units: the units of "coordinate", "output" and "input", for reports.
        description: one line for listings.
    """

    name: str
    functions: Functions
    params: np.ndarray
    coordinates: tuple[str, ...]
    outputs: tuple[str, ...]
    limits: ActuatorLimits | None = None
    joint_limits: np.ndarray = None  # type: ignore[assignment]
    home: np.ndarray = None  # type: ignore[assignment]
    units: dict[str, str] = field(default_factory=dict)
    description: str = ""
    posture: ClassVar[None] = None  # no null-space posture (m < n runs the law's default)
    ik: ClassVar[None] = None
    workspace_axes: ClassVar[tuple[int, ...]] = ()

    def __post_init__(self) -> None:
        """Validate the data's shapes, then the model at sampled states (:func:`check_model`)."""
        n, m = len(self.coordinates), len(self.outputs)
        if n < 1 or not 1 <= m <= n:
            raise ConfigError(f"a system needs n >= 1 coordinates and 1 <= m <= n outputs; got "
                              f"{n} coordinates and {m} outputs")  # fmt: skip
        params = np.array(self.params, dtype=float).reshape(-1)
        if not np.all(np.isfinite(params)):
            raise ConfigError(f"{self.name}: params must be finite; got {params.tolist()}")
        params.setflags(write=False)
        object.__setattr__(self, "params", params)
        limits = self.joint_limits
        q_lim = np.tile([-np.inf, np.inf], (n, 1)) if limits is None else np.array(limits, float)
        if q_lim.shape != (n, 2) or np.any(np.isnan(q_lim)) or np.any(q_lim[:, 0] >= q_lim[:, 1]):
            raise ConfigError(
                f"{self.name}: joint_limits must be ({n}, 2) rows (lower, upper) with lower < "
                f"upper; got {np.asarray(limits).tolist()}"
            )
        q_lim.setflags(write=False)
        object.__setattr__(self, "joint_limits", q_lim)
        if self.home is None:
            finite = np.all(np.isfinite(q_lim), axis=1)
            home = 0.5 * (np.where(finite, q_lim[:, 0], 0.0) + np.where(finite, q_lim[:, 1], 0.0))
        else:
            home = np.array(self.home, dtype=float).reshape(-1)
            if home.shape != (n,) or not np.all(np.isfinite(home)):
                raise ConfigError(f"{self.name}: home must be {n} finite numbers; got "
                                  f"{home.tolist()}")  # fmt: skip
        home.setflags(write=False)
        object.__setattr__(self, "home", home)
        if self.limits is not None and self.limits.lower.shape != (n,):
            raise ConfigError(f"{self.name}: the actuator limits must bound {n} inputs; got "
                              f"{self.limits.lower.shape[0]}")  # fmt: skip
        check_model(self)

    @classmethod
    def from_file(cls, path: str | Path, params: object, coordinates: Sequence[str],
                  outputs: Sequence[str] | None = None, **fields: Any) -> System:  # fmt: skip
        """The system whose functions a Python file of the user's defines.

        Args:
            path: the file; it defines ``inertia``, ``bias``, ``output`` and optionally
                ``actuation`` (:data:`varigain.systems.functions.SIGNATURES`). Loading it runs it.
            params: the parameter vector p its functions read.
            coordinates: the names of q.
            outputs: the names of y; None: the coordinates (y = q).
            **fields: the other fields of :class:`System` (``limits``, ``joint_limits``, ...),
                and ``name`` (default: the file's stem).
        """
        path = Path(path)
        fields.setdefault("name", path.stem)
        return cls(functions=load_file(path), params=np.asarray(params, dtype=float),
                   coordinates=tuple(coordinates),
                   outputs=tuple(coordinates if outputs is None else outputs),
                   **fields)  # fmt: skip

    @classmethod
    def from_sympy(cls, path: str | Path, params: object, coordinates: Sequence[str] | None = None,
                   outputs: Sequence[str] | None = None, **fields: Any) -> System:  # fmt: skip
        """The system whose SymPy model a file of the user's defines (:mod:`.symbolic`).

        Args:
            path: the file; its ``model()`` returns the dict of :mod:`varigain.systems.symbolic`.
                Loading it runs it.
            params: the values of its parameters ``p``, in their order.
            coordinates: the names of q; None: the names of its symbols.
            outputs: the names of y; None: y1, y2, ...
            **fields: the other fields of :class:`System`, and ``name`` (default: the stem).
        """
        from varigain.systems.symbolic import load_symbolic

        path = Path(path)
        functions, q_names, m = load_symbolic(path)
        fields.setdefault("name", path.stem)
        coords = tuple(q_names if coordinates is None else coordinates)
        outs = tuple(outputs) if outputs is not None else tuple(f"y{r + 1}" for r in range(m))
        return cls(functions=functions, params=np.asarray(params, dtype=float),
                   coordinates=coords, outputs=outs, **fields)  # fmt: skip

    def plant(self, contact: PlaneContact | None = None, limits: bool = True) -> Plant:
        """This system as the plant of :func:`varigain.simulate`.

        Args:
            contact: an environment the output touches (:class:`varigain.plant.PlaneContact`,
                its normal along the outputs); None: free motion.
            limits: clip the inputs at :attr:`limits`.
        """
        m = len(self.outputs)
        env = PlaneContact(normal=np.eye(m)[-1]) if contact is None else contact
        return Plant(robot=self, contact=env, drive_limits=limits)  # type: ignore[arg-type]

    # -- what the loop's plumbing reads of a plant's robot ----------------------------------
    @property
    def dof(self) -> int:
        """n, the number of coordinates."""
        return len(self.coordinates)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The coordinates' names."""
        return self.coordinates

    @property
    def drives(self) -> ActuatorLimits:
        """The input limits as the plant clips them (unbounded when none are given)."""
        if self.limits is not None:
            return self.limits
        return ActuatorLimits(np.full(self.dof, -np.inf), np.full(self.dof, np.inf))

    @property
    def gear(self) -> np.ndarray:
        """Ones: a system has no gears (the loop's friction and drive code reads them)."""
        return np.ones(self.dof)

    @property
    def viscous(self) -> np.ndarray:
        """Zeros: a system's friction is in its bias h, if it has any."""
        return np.zeros(self.dof)

    @property
    def coulomb(self) -> np.ndarray:
        """Zeros, (n, 2): see :attr:`viscous`."""
        return np.zeros((self.dof, 2))

    def default_task(self) -> OutputTask:
        """All of the output's rows."""
        return OutputTask(self.outputs)

    def kernel_data(self) -> SystemData:
        """The parameters as the loop reads them: a writable copy (one compiled form)."""
        return SystemData(np.array(self.params))

    def same_data(self, other: object) -> bool:
        """True when ``other`` is this model with the same parameters, bit for bit.

        Args:
            other: another system (anything else is not the same).
        """
        return (isinstance(other, System) and other.functions.digest == self.functions.digest
                and np.array_equal(other.params, self.params))  # fmt: skip

    def with_params(self, params: Any) -> System:
        """This system with the parameter vector ``params`` (checked again; not recompiled).

        Args:
            params: the new p.
        """
        return replace(self, params=params)

    # -- the Python face ------------------------------------------------------------------
    def kernel_terms(self, rows: TaskData, q: object, qd: object | None = None) -> ModelTerms:
        """M, h (as c; g is zero), y, J, Jdot qd and G (if any) at one state, compiled functions.

        Args:
            rows: the task's rows (a system's output function fills all of its outputs).
            q: the coordinates, shape (n,).
            qd: their rates, shape (n,); None: at rest.
        """
        n, m = self.dof, len(self.outputs)
        qv = _vector(self.name, "q", q, n)
        qdv = np.zeros(n) if qd is None else _vector(self.name, "qd", qd, n)
        na = n if self.functions.actuated else 0
        out = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                         np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((na, na)))  # fmt: skip
        fns, p = self.functions.compiled, np.array(self.params)
        fns["inertia"](p, qv, out.M)
        fns["bias"](p, qv, qdv, out.c)
        fns["output"](p, qv, qdv, out.p, out.J, out.jdqd)
        if na:
            fns["actuation"](p, qv, out.G)
        return out

    def output_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The output y = phi(q) and J(q), from the compiled output function alone.

        Args:
            q: the coordinates, shape (n,).
        """
        n, m = self.dof, len(self.outputs)
        y, J, jdqd = np.zeros(m), np.zeros((m, n)), np.zeros(m)
        self.functions.compiled["output"](np.array(self.params), np.asarray(q, float),
                                          np.zeros(n), y, J, jdqd)  # fmt: skip
        return y, J

    def reach(self, target: np.ndarray, start: np.ndarray, max_condition: float) -> np.ndarray:
        """A q in the model's region whose output is ``target``, by Newton's steps from ``start``.

        Args:
            target: the output y wanted, shape (m,).
            start: where the steps start, shape (n,).
            max_condition: the largest condition number of J accepted on the way.

        Raises:
            ConfigError: no such q is found within the region, or J's condition number passes
                ``max_condition`` on the way (near a singular configuration of the output).
        """
        q = np.array(start, dtype=float)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        scale = max(1.0, float(np.abs(target).max()))
        for _ in range(50):
            y, J = self.output_at(q)
            miss = target - y
            if np.all(np.isfinite(miss)) and np.abs(miss).max() <= 1e-10 * scale:
                return q
            cond = np.linalg.cond(J) if np.all(np.isfinite(J)) else np.inf
            if not cond <= max_condition:
                raise ConfigError(f"the output {np.round(target, 9).tolist()} is reached only "
                                  f"through q = {np.round(q, 6).tolist()}, where J's condition "
                                  f"number {cond:.3g} exceeds {max_condition:.3g} (near a "
                                  "singular configuration)")  # fmt: skip
            q = q + np.linalg.lstsq(J, miss, rcond=None)[0]
            if np.any(q < lo) or np.any(q > hi):
                break
        raise ConfigError(
            f"the output {np.round(target, 9).tolist()} is not reached within the "
            f"region where the model holds ({self.joint_limits.tolist()})"
        )

    def actuation(self, q: object) -> np.ndarray:
        """G(q), (n, n); the identity for a system without an actuation map.

        Args:
            q: the coordinates, shape (n,).
        """
        n = self.dof
        G = np.eye(n)
        if self.functions.actuated:
            self.functions.compiled["actuation"](np.array(self.params), _vector(
                self.name, "q", q, n), G)  # fmt: skip
        return G

    def accelerations(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Qdd = M^-1 (G u - h) from the functions as written (not compiled): for SciPy's run.

        Args:
            q: the coordinates, shape (n,).
            qd: their rates, shape (n,).
            u: the inputs, shape (n,).
        """
        n, p = self.dof, np.array(self.params)
        M, h, G = np.zeros((n, n)), np.zeros(n), np.eye(n)
        py = self.functions.python
        py["inertia"](p, q, M)
        py["bias"](p, q, qd, h)
        if self.functions.actuated:
            py["actuation"](p, q, G)
        return np.linalg.solve(M, G @ u - h)


def _vector(name: str, what: str, value: object, n: int) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (n,):
        raise ConfigError(f"{name}: {what} must have shape ({n},); got {v.shape}")
    return v


def check_model(system: System) -> None:
    """Check a system's functions at :data:`CHECK_STATES` sampled states; ModelError if not fit.

    At each state: every function runs as written and fills every entry of its outputs (an
    entry left unwritten, or written out of the array's bounds, names the function), with
    finite values; M is symmetric positive definite, G invertible, J of full row rank, and J
    and Jdot qd agree with central differences of y and of J qd. Then each compiled function
    gives the same values as written (code numba cannot compile is named here).
    """
    n = system.dof
    rng = np.random.default_rng(0)
    lim, p = system.joint_limits, np.array(system.params)
    finite = np.isfinite(lim).all(axis=1)
    lo, hi = np.where(finite, lim[:, 0], 0.0), np.where(finite, lim[:, 1], 0.0)
    for k in range(CHECK_STATES):
        inside = lo + (hi - lo) * rng.uniform(0.1, 0.9, n)
        around = system.home + 0.3 * rng.normal(size=n)
        q = system.home.copy() if k == 0 else np.where(finite, inside, around)
        qd = np.zeros(n) if k == 0 else 0.3 * rng.normal(size=n)
        outs = _run_written(system, p, q, qd)
        _check_values(system, q, qd, outs)
        _check_compiled(system, p, q, qd, outs)


def _run_written(system: System, p: np.ndarray, q: np.ndarray, qd: np.ndarray) -> dict:
    n, m = system.dof, len(system.outputs)
    shapes: dict[str, tuple[tuple[int, ...], ...]] = {
        "inertia": ((n, n),), "bias": ((n,),), "actuation": ((n, n),),
        "output": ((m,), (m, n), (m,)),
    }  # fmt: skip
    outs: dict[str, tuple[np.ndarray, ...]] = {}
    for name, fn in system.functions.python.items():
        arrays = tuple(np.full(s, np.nan) for s in shapes[name])
        args = _arguments(name, p, q, qd)
        try:
            fn(*args, *arrays)
        except NumbaError as exc:  # a helper of the file, compiled as it was called
            raise ModelError(
                f"{system.name}: numba cannot compile what {SIGNATURES[name]} "
                f"calls in {system.functions.origin}: {_numba_reason(exc)}"
            ) from None
        except Exception as exc:  # noqa: BLE001 -- any failure of the user's function
            raise ModelError(
                f"{system.name}: {SIGNATURES[name]} failed at q = {q.tolist()}: "
                f"{type(exc).__name__}: {exc} (its outputs are "
                f"{' and '.join(str(s) for s in shapes[name])})"
            ) from None
        for arr, label in zip(arrays, _labels(name), strict=True):
            bad = np.argwhere(~np.isfinite(arr))
            if bad.size:
                where = tuple(int(i) for i in bad[0])
                raise ModelError(f"{system.name}: {SIGNATURES[name]} left {label}{list(where)} "
                                 f"unwritten or not finite at q = {q.tolist()}, qd = "
                                 f"{qd.tolist()} (got {arr[where]})")  # fmt: skip
        outs[name] = arrays
    return outs


def _arguments(name: str, p: np.ndarray, q: np.ndarray, qd: np.ndarray) -> tuple:
    """The inputs of the function ``name`` (:data:`SIGNATURES`), copies of the state's."""
    return (p, q.copy(), qd.copy()) if name in ("bias", "output") else (p, q.copy())


def _labels(name: str) -> tuple[str, ...]:
    return {"inertia": ("M",), "bias": ("h",), "actuation": ("G",),
            "output": ("y", "J", "jdqd")}[name]  # fmt: skip


def _check_values(system: System, q: np.ndarray, qd: np.ndarray, outs: dict) -> None:
    name = system.name
    (M,) = outs["inertia"]
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-12 * np.abs(M).max()):
        raise ModelError(f"{name}: inertia(p, q, M) gave an M that is not symmetric at "
                         f"q = {q.tolist()}: {M.tolist()}")  # fmt: skip
    if np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0.0:
        raise ModelError(f"{name}: inertia(p, q, M) gave an M that is not positive definite "
                         f"at q = {q.tolist()} (eigenvalues "
                         f"{np.linalg.eigvalsh(0.5 * (M + M.T)).tolist()})")  # fmt: skip
    if "actuation" in outs:
        (G,) = outs["actuation"]
        if np.linalg.cond(G) > 1e12:
            raise ModelError(f"{name}: actuation(p, q, G) gave a singular G at q = {q.tolist()} "
                             "(the system must be fully actuated there)")  # fmt: skip
    y, J, jdqd = outs["output"]
    if np.linalg.matrix_rank(J) < J.shape[0]:
        raise ModelError(f"{name}: output(p, q, qd, y, J, jdqd) gave a J without full row rank "
                         f"at q = {q.tolist()}; the sampled states must keep away from the "
                         "output's singular configurations (set joint_limits)")  # fmt: skip
    fd_J, fd_jdqd = _differences(system, q, qd)
    for label, got, want in (("J", J, fd_J), ("jdqd", jdqd, fd_jdqd)):
        scale = max(1.0, float(np.abs(want).max()))
        if not np.allclose(got, want, rtol=1e-5, atol=1e-6 * scale):
            raise ModelError(f"{name}: output(p, q, qd, y, J, jdqd) gave a {label} that is not "
                             f"the derivative of {'y' if label == 'J' else 'J qd'} at q = "
                             f"{q.tolist()}, qd = {qd.tolist()}: {got.tolist()} against "
                             f"{want.tolist()} by central differences")  # fmt: skip


def _differences(system: System, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dy/dq and d(J qd)/dt = (dJ/dq qd) qd by central differences of the written function."""
    n, m = system.dof, len(system.outputs)
    p, fn = np.array(system.params), system.functions.python["output"]

    def at(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y, J, jd = np.zeros(m), np.zeros((m, n)), np.zeros(m)
        fn(p, x, qd.copy(), y, J, jd)
        return y, J

    step = 1e-6 * np.maximum(1.0, np.abs(q))
    fd_J = np.zeros((m, n))
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = step[j]
        fd_J[:, j] = (at(q + dq)[0] - at(q - dq)[0]) / (2 * step[j])
    h = 1e-6 / max(1.0, float(np.abs(qd).max()))
    fd_jdqd = (at(q + h * qd)[1] - at(q - h * qd)[1]) @ qd / (2 * h)
    return fd_J, fd_jdqd


def _check_compiled(system: System, p: np.ndarray, q: np.ndarray, qd: np.ndarray,
                    outs: dict) -> None:  # fmt: skip
    for name, fn in system.functions.compiled.items():
        arrays = tuple(np.zeros_like(a) for a in outs[name])
        args = _arguments(name, p, q, qd)
        try:
            fn(*args, *arrays)
        except Exception as exc:  # noqa: BLE001 -- numba's typing or lowering errors
            raise ModelError(
                f"{system.name}: numba cannot compile {SIGNATURES[name]} from "
                f"{system.functions.origin}: {_numba_reason(exc)}"
            ) from None
        for got, want, label in zip(arrays, outs[name], _labels(name), strict=True):
            if not np.allclose(got, want, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(want).max())):
                raise ModelError(f"{system.name}: {SIGNATURES[name]} compiled by numba gives "
                                 f"another {label} than as written at q = {q.tolist()}: "
                                 f"{got.tolist()} against {want.tolist()}")  # fmt: skip


def _numba_reason(exc: Exception) -> str:
    """The line of numba's message that says what it could not type, without its banners."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))  # numba's colours
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    skip = ("Failed in nopython mode", "During:", "File ", "^", "- Resolution failure",
            "- argument", "No implementation", "Enable logging", "=")  # fmt: skip
    useful = [ln for ln in lines if not ln.startswith(skip)]
    reason = useful[0] if useful else (lines[0] if lines else type(exc).__name__)
    if "Untyped global name" in reason:
        reason += (" (numba compiles numbers, NumPy arrays and the functions of the model's "
                   "file, not other Python objects)")  # fmt: skip
    return reason
