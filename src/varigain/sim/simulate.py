"""The sampled-data closed loop of Fig. 1 as an API: plant, controller, settings, Result.

The loop itself is :mod:`varigain.sim.loop`; :func:`simulate` builds its bundles
(:mod:`varigain.bundles`) and runs one of its compiled forms: for a registered robot as
shipped, the loop with the robot's generated model kernels (:mod:`varigain.jit`),
the fastest; for any other data, the loop compiled for the robot's joint and task counts,
which reads the data from arrays and so never recompiles when they change. All give the same
Result up to rounding (4e-15 m over the paper's 20 s, tested).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from varigain.bundles import (
    ControlData,
    IntegratorData,
    LoopState,
    ModelTerms,
    PlantData,
    Records,
    ReferenceData,
    Status,
)
from varigain.control import law
from varigain.control.controller import Controller
from varigain.dynamics import kernels
from varigain.errors import ConfigError, SimulationError
from varigain.plant.plant import Plant, plant_data
from varigain.sim.forms import loop_module
from varigain.sim.guards import reason, where
from varigain.sim.result import ARRAYS, Result
from varigain.sim.settings import Settings
from varigain.tasks import POSITION
from varigain.trajectories import Trajectory

_HUGE_PAGE = 2**21  # bytes, x86-64 Linux: the records' alignment (see _records)


def record_shapes(samples: int, n: int, m: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the loop's output records for ``samples`` samples, n joints, m task rows.

    The one description of a run's records: the fields are :class:`Records`' (a field missing
    here is an error), :func:`simulate` allocates them from it and the memory estimates
    (:func:`record_bytes`) count them from it.
    """
    s = samples
    shapes = {
        "t": (s,), "q": (s, n), "qd": (s, n), "cart": (s, law.CART_ROWS, m), "des": (s, 3, m),
        "force": (s, m), "tau_cmd": (s, n), "tau": (s, n), "voltage": (s, n),
        "current": (s, n), "saturation": (s, n), "lyapunov": (s,),
    }  # fmt: skip
    if tuple(shapes) != Records._fields:
        raise AssertionError(f"record_shapes {tuple(shapes)} disagree with Records")
    return shapes


def record_bytes(samples: int, n: int, m: int) -> int:
    """Bytes of the records of one run (:func:`record_shapes`), about 0.6 kB per sample."""
    total = 0
    for key, shape in record_shapes(samples, n, m).items():
        count = int(np.prod(shape))
        total += count if key == "saturation" else 8 * _padded(count)
    return total + _HUGE_PAGE


def _padded(count: int) -> int:
    """Floats a record of ``count`` takes in :func:`_records`' block: 64-byte multiples."""
    return -(-count // 8) * 8


def check_records_fit(settings: Settings, n: int, m: int) -> None:
    """Refuse a run whose records alone exceed the memory budget (ConfigError)."""
    samples = settings.steps + 1
    need = record_bytes(samples, n, m)
    if need > settings.memory_budget:
        raise ConfigError(
            f"a run of {samples} samples needs {need / 1e9:.3g} GB for its records, more than "
            f"the memory budget of {settings.memory_budget / 1e9:.3g} GB (max_memory_gb); "
            "shorten the horizon, lengthen the control period or raise the budget"
        )


@dataclass
class _Prepared:
    """A run's compiled loop and bundles, before any record is allocated."""

    module: Any  # the compiled loop's module (varigain.sim.forms)
    bundles: tuple[PlantData, ControlData, ReferenceData, IntegratorData]
    state: LoopState
    samples: int
    n: int
    m: int
    controller: str
    settings: Settings


def one_type(bundle: Any) -> Any:
    """``bundle`` (nested named tuples of arrays) with every array writable and C-contiguous.

    numba types a read-only or strided array apart, so data that arrive read-only (a robot's
    validated fields, a task's frame) or as views would compile a loop form once more for
    each mix: up to minutes for one form. Arrays already so are passed as they are (no
    copy), so a state the loop updates stays the caller's array.
    """
    if isinstance(bundle, np.ndarray):
        return np.require(bundle, requirements=("C", "W"))
    if isinstance(bundle, tuple) and hasattr(bundle, "_fields"):
        return type(bundle)(*(one_type(b) for b in bundle))
    if isinstance(bundle, tuple):
        return tuple(one_type(b) for b in bundle)
    return bundle


def _prepare(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    q0: object,
    settings: Settings,
    qd0: object | None,
    kernel: str,
) -> _Prepared:
    for what, value, kind in (("plant", plant, Plant), ("controller", controller, Controller),
                              ("trajectory", trajectory, Trajectory),
                              ("settings", settings, Settings)):  # fmt: skip
        if not isinstance(value, kind):
            raise ConfigError(f"simulate(): {what} must be a {kind.__module__}.{kind.__name__}; "
                              f"got {type(value).__name__}")  # fmt: skip
    robot = plant.robot
    model = controller.model or robot
    n = robot.dof
    if model.dof != n or model.workspace_axes != robot.workspace_axes:
        raise ConfigError(
            f"the controller's model {model.name!r} has {model.dof} joints and workspace axes "
            f"{model.workspace_axes}; the plant's robot {robot.name!r} has {n} and "
            f"{robot.workspace_axes}"
        )
    task = controller.task_of(model)
    m = task.dimension
    for what, dim in (
        ("trajectory", trajectory.dim),
        ("impedance", controller.impedance.dim),
        ("gains", controller.gains.kp.shape[0]),
        ("contact normal", plant.contact.normal.shape[0]),
    ):
        if dim != m:
            raise ConfigError(
                f"{what} has dimension {dim}; the {task.name} task {task.labels} of "
                f"{robot.name} has {m}"
            )
    try:
        q_init = np.array(q0, dtype=float).reshape(-1)
        qd_init = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"q0 and qd0 must be real numbers of shape ({n},); got {q0!r}, "
                          f"{qd0!r}") from None  # fmt: skip
    if q_init.shape != (n,) or qd_init.shape != (n,):
        raise ConfigError(
            f"q0 and qd0 must have shape ({n},); got {q_init.shape}, {qd_init.shape}"
        )
    if robot.drives is None:
        raise ConfigError(f"robot {robot.name!r} has no drive data; the plant needs them")
    bundles, state = loop_arguments(plant, controller, trajectory, settings, q_init, qd_init)
    return _Prepared(loop_module(kernel, model, robot, task), bundles, state, settings.steps + 1,
                     n, m, controller.name, settings)  # fmt: skip


def loop_arguments(plant: Plant, controller: Controller, trajectory: Trajectory,
                   settings: Settings, q_init: np.ndarray,
                   qd_init: np.ndarray) -> tuple[tuple[Any, ...], LoopState]:  # fmt: skip
    """The compiled loop's data bundles and initial state for a checked run (:func:`_prepare`).

    Their numba types select the loop's compiled form: what
    :func:`varigain.app.background.compile_ahead` must meet to compile the run's own.
    """
    robot = plant.robot
    model = controller.model or robot
    task = controller.task_of(model)
    m = task.dimension
    disc = controller.impedance.discretise(settings.control_period)
    plant_chain = robot.kernel_data()
    model_chain = plant_chain if model is robot else model.kernel_data()
    shared = model is robot or model.same_data(robot)
    if shared:
        model_chain = plant_chain
    task_data = task.data()
    bundles = one_type((
        plant_data(plant, plant_chain, task_data, settings.control_period),
        ControlData(model_chain, task_data, shared,
                    controller.law_data(model, settings.control_period, q_init),
                    disc.phi, disc.gamma),
        ReferenceData(trajectory.kind, trajectory.params),
        IntegratorData(settings.control_period, int(settings.plant_substeps),
                       settings.max_condition, settings.max_joint_speed, robot.joint_limits,
                       settings.joint_limit_guard),
    ))  # fmt: skip
    return bundles, one_type(LoopState(q_init, qd_init, np.zeros(2 * m),
                                       *plant.sensor.initial_state(m, settings.control_period),
                                       controller.initial_law_state()))  # fmt: skip


def _run_window(prep: _Prepared, k0: int, out: dict[str, np.ndarray]) -> Result:
    """Run the samples k0 .. k0 + rows - 1 into ``out``; the Result views ``out``.

    Raises SimulationError (with the window's samples up to the failure) when a guard fires.
    """
    run_loop = prep.module.run_loop
    if not prep.module.compiled_forms():
        # first run in this process: load the compiled loop from numba's cache (or compile
        # it) on a one-sample run of a copy of the state, so that wall_time is the run's alone
        spare = LoopState(*(a.copy() for a in prep.state))
        run_loop(*prep.bundles, spare, (0, 0), Records(*(a[:1] for a in out.values())))
    wall = time.perf_counter()
    status, count = run_loop(*prep.bundles, prep.state, (k0, prep.samples - 1),
                             Records(*out.values()))  # fmt: skip
    wall = time.perf_counter() - wall
    message = _message(status, out, count, prep)
    result = Result.from_loop(
        out, count, prep.controller, wall, complete=status == Status.OK, message=message
    )
    if status != Status.OK:
        unit = "m" if prep.bundles[1].task.kind == POSITION else "m, then rad"
        at = where(result.t[-1], result.q[-1], result.x[-1], unit, k0 + count - 1)
        raise SimulationError(f"{prep.controller}: {message} {at}", result)
    return result


def simulate(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    q0: object,
    settings: Settings | None = None,
    qd0: object | None = None,
    kernel: str = "auto",
    every: int = 1,
) -> Result:
    """Run the closed loop from rest (or ``qd0``) at ``q0`` [rad] and return the Result.

    Args:
        plant: the robot that moves, its friction, drives, contact and sensor.
        controller: the law, with the model it inverts (default the plant's robot).
        trajectory: the desired path x_d(t) and its derivatives.
        q0: the initial joint positions [rad].
        settings: control period, horizon and the guards' limits (default ``Settings()``).
        qd0: the initial joint velocities [rad/s] (default zero).
        kernel: which compiled loop (:data:`varigain.sim.forms.KERNELS`): "robot", generated for
            the robot's data (the fastest, compiled once per robot); "structure", compiled for the
            joint and task counts with the data as arrays (compiled once per shape, so changed
            masses, lengths or payloads never recompile); "generic", the same without the counts as
            constants; "auto" (default), "robot" for a registered robot's data as shipped and
            "structure" otherwise.
        every: > 1 keeps every ``every``-th sample only (decimated records): the run goes in
            windows through one block of records, so memory is that of the kept samples plus
            a window.

    Raises:
        ConfigError: inconsistent dimensions, or records beyond the memory budget.
        SimulationError: the state diverged, J became near-singular or a joint left its
            limits; ``error.result`` holds the samples up to the failure (``complete`` False).
    """
    settings = Settings() if settings is None else settings
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ConfigError(f"every must be a whole number >= 1; got {every!r}")
    prep = _prepare(plant, controller, trajectory, q0, settings, qd0, kernel)
    if every == 1:
        check_records_fit(settings, prep.n, prep.m)
        return _run_window(prep, 0, _records(record_shapes(prep.samples, prep.n, prep.m)))
    kept: list[dict[str, np.ndarray]] = []
    wall = 0.0
    for k0, res in _windows(prep):
        first = -k0 % every  # the window's first row whose global index is a multiple
        kept.append({k: np.array(getattr(res, k)[first::every]) for k in ARRAYS})
        wall += res.wall_time
    arrays: dict[str, Any] = {k: np.concatenate([c[k] for c in kept]) for k in ARRAYS}
    return Result(**arrays, controller=controller.name, wall_time=wall)


#: Samples per window when a run goes in windows (decimated or streamed): about 6 MB of
#: records for the paper's robot, so a window stays in memory and a run of any length
#: needs no more.
WINDOW = 10_000


def windows(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    q0: object,
    settings: Settings | None = None,
    qd0: object | None = None,
    kernel: str = "auto",
    window: int = WINDOW,
) -> Iterator[Result]:
    """The run as consecutive windows of ``window`` samples, each a Result (metrics only).

    Each Result views one block of records that the next window overwrites: reduce it before
    asking for the next (as :func:`varigain.analysis.metrics.streamed_summary` does). Memory is one
    window's, whatever the horizon. Raises as :func:`simulate`, with the failing window's
    samples on the error.

    Args:
        plant: as for :func:`simulate`.
        controller: as for :func:`simulate`.
        trajectory: as for :func:`simulate`.
        q0: as for :func:`simulate` [rad].
        settings: as for :func:`simulate`.
        qd0: as for :func:`simulate` [rad/s].
        kernel: as for :func:`simulate`.
        window: samples per window (the last may be shorter).
    """
    settings = Settings() if settings is None else settings
    prep = _prepare(plant, controller, trajectory, q0, settings, qd0, kernel)
    for _, res in _windows(prep, window):
        yield res


def _windows(prep: _Prepared, window: int = WINDOW) -> Iterator[tuple[int, Result]]:
    if not (isinstance(window, int) and window >= 1):
        raise ConfigError(f"window must be a whole number of samples >= 1; got {window!r}")
    rows = min(window, prep.samples)
    block = _records(record_shapes(rows, prep.n, prep.m))
    for k0 in range(0, prep.samples, rows):
        size = min(rows, prep.samples - k0)
        yield k0, _run_window(prep, k0, {k: v[:size] for k, v in block.items()})


def _records(shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The loop's output arrays, not zeroed: the float ones as views of one block.

    The block (about 0.6 kB per sample) starts on a 2 MB boundary and is large enough for
    numpy to ask the kernel for huge pages, so that the loop's first writes fault a few pages
    in, not thousands: measured, separate arrays cost up to 1700 page faults per 20 s run.
    The loop writes every entry of each sample it runs, and a Result keeps only those, so
    nothing needs zeros; zeroing cost a memset of the whole block per run once glibc serves
    blocks of that size from its heap (measured: 2.4 ms of a 20 s Panda run's 79 ms).
    """
    floats = {k: v for k, v in shapes.items() if k != "saturation"}
    sizes = {k: _padded(int(np.prod(v))) for k, v in floats.items()}
    total = sum(sizes.values())
    raw = np.empty(total + _HUGE_PAGE // 8)
    shift = (-raw.ctypes.data % _HUGE_PAGE) // 8
    block = raw[shift : shift + total]
    out: dict[str, np.ndarray] = {}
    start = 0
    for key, shape in shapes.items():
        if key == "saturation":
            out[key] = np.empty(shape, dtype=np.uint8)
        else:
            out[key] = block[start : start + int(np.prod(shape))].reshape(shape)
            start += sizes[key]
    return out


def blank(samples: int, n: int, m: int) -> Result:
    """A Result of ``samples`` samples of zeros, with the arrays of a run of n joints, m rows.

    Allocated as :func:`simulate` allocates a run's records (:func:`record_shapes`): for
    compiling, before any run, what reads runs (:func:`varigain.app.background.rehearse`),
    since numba compiles per type and these are a run's types.
    """
    return Result.from_loop(blank_records(samples, n, m), samples, "blank", 0.0, True, "")


def blank_records(samples: int, n: int, m: int) -> dict[str, np.ndarray]:
    """The loop's records for ``samples`` samples, as :func:`simulate` allocates them, zeroed."""
    out = _records(record_shapes(samples, n, m))
    for a in out.values():
        a[...] = 0
    return out


def _message(status: int, out: dict[str, np.ndarray], count: int, prep: _Prepared) -> str:
    """Why the loop stopped, in words (:func:`varigain.sim.guards.reason`; "" if it did not)."""
    q, qd = out["q"][count - 1], out["qd"][count - 1]
    cond = _condition(prep.bundles[1], q) if status == Status.SINGULAR else np.nan
    return reason(status, qd, cond, prep.settings.max_joint_speed, prep.settings.max_condition)


def _condition(control: ControlData, q: np.ndarray) -> float:
    """The law's cond_F of J at q: |J|_F |J^-1|_F, or |J|_F |J#|_F for a redundant arm."""
    n, m = q.shape[0], control.task.rows.shape[0]
    terms = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                       np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((0, 0)))  # fmt: skip
    kernels.chain_terms(control.model, control.task, q, np.zeros(n), kernels.workspace(n), terms)
    if n == m:
        return float(kernels.invert(terms.J, np.zeros((n, 2 * n)), np.zeros((n, n))))
    return float(kernels.task_inverse(terms.J, terms.M, np.zeros((n, m))))
