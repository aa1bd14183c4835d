"""The sampled-data closed loop of Fig. 1 as an API: plant, controller, settings, Result.

The loop itself is :mod:`varigain.loop`. :func:`simulate` runs it compiled for the robot at
hand: the loop's source with the robot's generated model kernel (:mod:`varigain.models.codegen`),
imported once per process and compiled once per machine (numba's cache). ``specialised=False``
runs the generic loop, which reads the robot's data from arrays; both give the same Result up
to rounding (4e-15 m over the paper's 20 s, tested).
"""

from __future__ import annotations

import hashlib
import inspect
import re
import threading
import time
import types
from dataclasses import dataclass, field

import numpy as np

from varigain import loop
from varigain.control import law
from varigain.control.gains import Gains
from varigain.control.impedance import Impedance
from varigain.errors import ConfigError, SimulationError
from varigain.loop import JOINT_LIMIT, NON_FINITE, OK, SINGULAR
from varigain.models import SerialChain, codegen
from varigain.plant.contact import PlaneContact
from varigain.plant.friction import Friction
from varigain.result import Result
from varigain.trajectories import Trajectory

#: Bounds that keep a run's memory (about 1 kB per sample) and time finite.
MAX_SAMPLES = 50_000_000
MAX_SUBSTEPS = 10_000


@dataclass(frozen=True)
class Controller:
    """The paper's controller: gains of eq. (6) and the impedance of eq. (5).

    Attributes:
        name: label used in results and reports.
        gains: constant or saturating PD gains.
        impedance: desired impedance A, B, K.
        force_feedforward: add the measured force J^T f_m to the torque (eq. 4).
    """

    name: str
    gains: Gains
    impedance: Impedance
    force_feedforward: bool = True


@dataclass(frozen=True)
class Plant:
    """What the robot really is: the model plus friction, drives and the environment.

    Attributes:
        robot: the rigid-body model (the controller inverts the same one).
        friction: joint friction (unknown to the controller).
        contact: the environment; ``enabled=False`` for free motion.
        drive_limits: clip currents and voltages at the drives' limits.
    """

    robot: SerialChain
    friction: Friction = field(default_factory=Friction)
    contact: PlaneContact = field(default_factory=PlaneContact)
    drive_limits: bool = True


@dataclass(frozen=True)
class Settings:
    """Sampling and guards.

    Attributes:
        horizon: simulated time [s].
        control_period: controller sample time dt [s].
        plant_substeps: Runge-Kutta 4 steps per control period [-].
        max_condition: stop when the Frobenius condition number of J exceeds this [-].
        joint_limit_guard: stop when a joint leaves its limits.
    """

    horizon: float = 20.0
    control_period: float = 1e-3
    plant_substeps: int = 1
    max_condition: float = 1e6
    joint_limit_guard: bool = True

    def __post_init__(self) -> None:
        """Validate: positive finite times, a whole number of samples, substeps >= 1."""
        for name in ("horizon", "control_period", "max_condition"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a finite number > 0; got {value!r}")
        if (
            int(self.plant_substeps) != self.plant_substeps
            or not 1 <= self.plant_substeps <= MAX_SUBSTEPS
        ):
            raise ConfigError(
                f"plant_substeps must be an integer from 1 to {MAX_SUBSTEPS}; "
                f"got {self.plant_substeps!r}"
            )
        steps = self.horizon / self.control_period
        if steps > MAX_SAMPLES:
            raise ConfigError(
                f"horizon / control_period must be at most {MAX_SAMPLES:.0e} samples; got "
                f"{self.horizon!r} s / {self.control_period!r} s = {steps:.3g}"
            )
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ConfigError(
                f"horizon must be a whole number of control periods; got horizon = "
                f"{self.horizon!r} s and control_period = {self.control_period!r} s"
            )

    @property
    def steps(self) -> int:
        """Number of control periods in the horizon."""
        return int(round(self.horizon / self.control_period))


def simulate(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    q0: object,
    settings: Settings | None = None,
    qd0: object | None = None,
    specialised: bool = True,
) -> Result:
    """Run the closed loop from rest (or ``qd0``) at ``q0`` [rad] and return the Result.

    ``specialised`` picks the loop compiled for this robot (fast) or the generic one.

    Raises:
        ConfigError: inconsistent dimensions.
        SimulationError: the state became non-finite, J near-singular or a joint left its
            limits; ``error.result`` holds the samples up to the failure (``complete`` False).
    """
    settings = settings or Settings()
    robot = plant.robot
    n, m = robot.dof, len(robot.task_axes)
    for what, dim in (
        ("trajectory", trajectory.dim),
        ("impedance", controller.impedance.dim),
        ("gains", controller.gains.params.shape[1]),
        ("contact normal", plant.contact.normal.shape[0]),
    ):
        if dim != m:
            raise ConfigError(
                f"{what} has dimension {dim}; the task space of {robot.name} has {m}"
            )
    q_init = np.array(q0, dtype=float).reshape(-1)
    qd_init = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float).reshape(-1)
    if q_init.shape != (n,) or qd_init.shape != (n,):
        raise ConfigError(
            f"q0 and qd0 must have shape ({n},); got {q_init.shape}, {qd_init.shape}"
        )
    if robot.drives is None:
        raise ConfigError(f"robot {robot.name!r} has no drive data; the plant needs them")
    N = settings.steps + 1
    disc = controller.impedance.discretise(settings.control_period)
    out = _records(
        {
            "t": (N,),
            "q": (N, n),
            "qd": (N, n),
            "cart": (N, law.CART_ROWS, m),
            "des": (N, 3, m),
            "force": (N, m),
            "tau_cmd": (N, n),
            "tau": (N, n),
            "voltage": (N, n),
            "current": (N, n),
            "saturated": (N, n),
            "lyapunov": (N,),
        }
    )
    chain = tuple(np.ascontiguousarray(a) for a in robot.kernel_args())
    run_loop = compiled_loop(robot).run_loop if specialised else loop.run_loop
    inputs = (
        chain, robot.gear, robot.viscous, robot.coulomb, plant.friction.as_array(),
        robot.drives.as_array(), plant.drive_limits, plant.contact.as_array(), trajectory.kind,
        trajectory.params, controller.gains.kind, controller.gains.shape_code,
        controller.gains.params, disc.phi, disc.gamma, disc.ainv, disc.damping, disc.stiffness,
        controller.force_feedforward, q_init, qd_init, settings.control_period,
        int(settings.plant_substeps), settings.max_condition, robot.joint_limits,
        settings.joint_limit_guard,
    )  # fmt: skip
    if not run_loop.signatures:
        # first run in this process: load the compiled loop from numba's cache (or compile
        # it) on a one-sample run, so that wall_time is the run's alone
        run_loop(*inputs, *(a[:1] for a in out.values()))
    wall = time.perf_counter()
    status, count = run_loop(*inputs, *out.values())
    wall = time.perf_counter() - wall
    result = Result.from_loop(
        out, count, controller.name, wall, complete=status == OK, message=_message(status)
    )
    if status != OK:
        k = count - 1
        where = (
            f"at t = {result.t[-1]:.4f} s, q = {np.round(result.q[-1], 6).tolist()} rad, "
            f"x = {np.round(result.x[-1], 6).tolist()} m"
        )
        raise SimulationError(
            f"{controller.name}: {_message(status)} {where} (sample {k})", result
        )
    return result


def _records(shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The loop's output arrays, zeroed: the float ones as views of one block.

    The block (about 0.6 kB per sample) starts on a 2 MB boundary and is large enough for
    numpy to ask the kernel for huge pages, so that the loop's first writes fault a few pages
    in, not thousands: measured, separate arrays cost up to 1700 page faults per 20 s run.
    """
    floats = {k: v for k, v in shapes.items() if k != "saturated"}
    sizes = {k: -(-int(np.prod(v)) // 8) * 8 for k, v in floats.items()}  # 64-byte multiples
    total = sum(sizes.values())
    raw = np.zeros(total + _HUGE_PAGE // 8)
    shift = (-raw.ctypes.data % _HUGE_PAGE) // 8
    block = raw[shift : shift + total]
    out: dict[str, np.ndarray] = {}
    start = 0
    for key, shape in shapes.items():
        if key == "saturated":
            out[key] = np.zeros(shape, dtype=np.bool_)
        else:
            out[key] = block[start : start + int(np.prod(shape))].reshape(shape)
            start += sizes[key]
    return out


_HUGE_PAGE = 2**21  # bytes, x86-64 Linux


def _message(status: int) -> str:
    return {
        OK: "",
        NON_FINITE: "the state became non-finite",
        SINGULAR: "the task Jacobian became near-singular",
        JOINT_LIMIT: "a joint left its limits",
    }[status]


_LOOPS: dict[str, types.ModuleType] = {}
_LOOPS_LOCK = threading.Lock()


def compiled_loop(robot: SerialChain) -> types.ModuleType:
    """The loop module compiled for ``robot``: :mod:`varigain.loop`, its model and dimensions.

    Memoised on the robot's data, so the tracing runs once per robot and process.
    """
    args = robot.kernel_args()
    key = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in args)).hexdigest()
    with _LOOPS_LOCK:
        if key not in _LOOPS:
            source = (
                f"# Generated by varigain for the robot {robot.name!r}: the loop of\n"
                "# varigain.loop followed by the robot's model kernel, which replaces the\n"
                "# generic one. Do not edit; delete to regenerate.\n"
                + inspect.getsource(loop)
                + "\n\n# -- the robot's model, generated by varigain.models.codegen --\n"
                + codegen.model_source(args)
                + codegen.model_source(args, "plant_terms", skip=("jdqd",))
                + "\n\n@njit(cache=True, inline='always')\n"
                + "def dimensions(q0, chain):  # noqa: ARG001 -- the generic one's arguments\n"
                + f"    return {robot.dof}, {len(robot.task_axes)}\n"
            )
            stem = "loop_" + re.sub(r"\W", "_", robot.name)
            _LOOPS[key] = codegen.load_generated(source, stem)
        return _LOOPS[key]
