"""Any plant behind the same controller: a Python object that moves the robot, one sample a time.

The built-in plant (:func:`varigain.sim.simulate.simulate`) is compiled into the loop and is the
fast path. Another engine (MuJoCo, a hardware-in-the-loop rig, a plant of your own) stands
behind the same controller through a small protocol, :class:`ExternalPlant`:

* ``reset(q0, qd0) -> f_m``: put the robot at the initial state and return the contact force
  [N] the sensor reads there, shape (m,);
* ``step(tau, dt) -> (q, qd, f_m)``: apply the joint torque ``tau`` [N m] (already through
  varigain's drive model) for ``dt`` [s] and return the new joint state [rad, rad/s] and the
  contact force the sensor reads there.

:func:`simulate_external` runs :class:`varigain.sim.step.ControllerStep` (the very control law the
loop runs), varigain's drives and the given plant, sample by sample in Python, and returns the
same :class:`varigain.sim.result.Result` as :func:`~varigain.sim.simulate.simulate`, so metrics,
figures and reports work unchanged.

:class:`SteppedPlant` is the built-in plant in that form: eq. (1), M(q) qdd + C(q, qd) qd +
g(q) + theta(qd) + J^T f_m = tau, with the same compiled model terms, friction
(:func:`varigain.plant.friction.friction_torque`) and plane
(:func:`varigain.plant.contact.plane_force`) the loop inlines, and classical RK4 over the
scenario's substeps with tau held. A peer controller that cannot be compiled into the loop
(:class:`Peer`, :mod:`varigain.peers`) thus runs against the very plant varigain's own laws run
against; the tests hold it to the compiled loop's runs within 1e-12 m.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import numpy as np
from numba import njit

from varigain.bundles import DriveOutput, ModelTerms, Status
from varigain.control import law
from varigain.control.controller import Controller
from varigain.dynamics import kernels
from varigain.errors import ConfigError, SimulationError, SingularityError
from varigain.plant.drives import drive_output
from varigain.plant.friction import friction_torque
from varigain.plant.plant import Plant, plant_data
from varigain.plant.sensor import Sensor, sense
from varigain.robots import SerialChain
from varigain.sim.guards import guard, reason, where
from varigain.sim.loop import _accel_from_terms, _contact
from varigain.sim.result import Result
from varigain.sim.settings import Settings
from varigain.sim.simulate import check_records_fit, one_type, record_shapes
from varigain.sim.step import ControllerStep
from varigain.tasks import POSITION, PositionTask, task_on
from varigain.trajectories import Trajectory


class ExternalPlant(Protocol):
    """What :func:`simulate_external` needs of a plant (module doc)."""

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """Start at (q0, qd0); return the contact force there [N], shape (m,)."""
        ...  # pragma: no cover

    def step(self, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply ``tau`` [N m] for ``dt`` [s]; return (q [rad], qd [rad/s], f_m [N])."""
        ...  # pragma: no cover


class Peer(Protocol):
    """A controller that is not varigain's own (:mod:`varigain.peers`), for the same loop.

    ``stepper(robot, trajectory, dt, q0)`` returns an object with ``step(t, q, qd, f_m)``, and
    ``tau`` [N m] and ``cart`` (:data:`varigain.control.law.CART_ROWS`, m) set by each step, as
    :class:`varigain.sim.step.ControllerStep` has them. ``task`` is what it tracks (None: the
    tool point's position along the robot's workspace axes), as a Controller's.
    """

    @property
    def task(self) -> PositionTask | None:
        """What it tracks; None: the tool point along the robot's workspace axes."""
        ...  # pragma: no cover

    @property
    def name(self) -> str:
        """The name its records carry."""
        ...  # pragma: no cover

    def stepper(self, robot: SerialChain, trajectory: Trajectory, dt: float,
                q0: np.ndarray) -> Any:  # fmt: skip
        """The step object of one run."""
        ...  # pragma: no cover


def simulate_external(
    plant: ExternalPlant,
    robot: SerialChain,
    controller: Controller | Peer,
    trajectory: Trajectory,
    q0: object,
    settings: Settings | None = None,
    qd0: object | None = None,
    drive_limits: bool = True,
    sensor: Sensor | None = None,
) -> Result:
    """Run the controller against ``plant`` and return the Result of the run.

    Args:
        plant: the plant (:class:`ExternalPlant`).
        robot: the robot the plant moves: its drives turn the commanded torque into the one
            applied, its joint limits are guarded; the controller inverts ``controller.model``
            (default this robot). A :class:`Peer` controls this robot's model; its records
            carry no Lyapunov function (zeros).
        controller: the law (a :class:`varigain.control.controller.Controller`) or a :class:`Peer`.
        trajectory: the desired path x_d(t), as for :func:`varigain.sim.simulate.simulate`.
        q0: the initial joint positions [rad].
        settings: control period, horizon and the guards' limits (default ``Settings()``).
        qd0: the initial joint velocities [rad/s] (default zero).
        drive_limits: clip current and voltage at the drives' limits.
        sensor: what the controller reads of the plant's force (:mod:`varigain.plant.sensor`,
            the compiled loop's model and generator); None: the force exactly. The records
            keep both (``force``, ``force_sensed``).

    Raises:
        ConfigError: inconsistent dimensions, or a plant that returns arrays of other shapes.
        SimulationError: the state diverged, J became near-singular or a joint left its limits;
            ``error.result`` holds the samples up to the failure.
    """
    settings = Settings() if settings is None else settings
    model = (controller.model if isinstance(controller, Controller) else None) or robot
    task = task_on(model, controller.task)
    n, m = robot.dof, task.dimension
    if robot.drives is None:
        raise ConfigError(f"robot {robot.name!r} has no drive data; the drives need them")
    check_records_fit(settings, n, m)
    sensor = sensor or Sensor()
    sensor.check(m, settings.control_period, settings.horizon)
    s_params = sensor.as_array(m, settings.control_period)
    s_state, s_rng = sensor.initial_state(m, settings.control_period)
    sensed = np.zeros(m)
    if isinstance(controller, Controller):
        step = ControllerStep(model, controller, trajectory, settings.control_period,
                              settings.max_condition, np.asarray(q0, dtype=float))  # fmt: skip
    else:
        step = controller.stepper(model, trajectory, settings.control_period,
                                  np.asarray(q0, dtype=float))  # fmt: skip
    samples = settings.steps + 1
    out = {k: np.zeros(s, dtype=np.uint8 if k == "saturation" else float)
           for k, s in record_shapes(samples, n, m).items()}  # fmt: skip
    q = np.array(q0, dtype=float).reshape(-1)
    qd = np.zeros(n) if qd0 is None else np.array(qd0, dtype=float).reshape(-1)
    f = _checked("reset", "f_m", plant.reset(q.copy(), qd.copy()), m)
    drives, gear = robot.drives.as_array(), robot.gear
    delivered = DriveOutput(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.uint8))
    tau, volt, amp, sat = delivered
    dt = settings.control_period
    status, count = Status.OK, samples
    wall = time.perf_counter()
    for k in range(samples):
        t = k * dt
        finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
        cond = 0.0  # within the bound unless the law says otherwise
        if finite:
            sense(s_params, s_state, s_rng, f, sensed)
            try:
                step.step(t, q, qd, sensed)
            except SingularityError:
                cond = getattr(step, "condition", np.nan)  # a peer may not say
        drive_output(drives, gear, drive_limits, step.tau, qd, delivered)
        out["t"][k] = t
        out["q"][k], out["qd"][k], out["force"][k] = q, qd, f
        out["tau_cmd"][k], out["tau"][k] = step.tau, tau
        out["voltage"][k], out["current"][k], out["saturation"][k] = volt, amp, sat
        out["cart"][k] = step.cart
        out["des"][k] = trajectory.at(t)
        # the compiled loop's guards, on the sample just recorded
        status = Status(guard(q, qd, cond, settings.max_joint_speed, settings.joint_limit_guard,
                              robot.joint_limits, settings.max_condition))  # fmt: skip
        if status != Status.OK:
            count = k + 1
            break
        if k == samples - 1:
            break
        q_new, qd_new, f_new = plant.step(tau.copy(), dt)
        q = _checked("step", "q", q_new, n)
        qd = _checked("step", "qd", qd_new, n)
        f = _checked("step", "f_m", f_new, m)
    wall = time.perf_counter() - wall
    if isinstance(controller, Controller):
        g = controller.gains
        law.lyapunov_records(g.kind, g.shape_code, g.params, controller.room is not None,
                             out["cart"], out["lyapunov"], count)  # fmt: skip
    message = reason(status, out["qd"][count - 1], cond, settings.max_joint_speed,
                     settings.max_condition)  # "" for a run that went to its end  # fmt: skip
    result = Result.from_loop(out, count, controller.name, wall, status == Status.OK,
                              message)  # fmt: skip
    if status != Status.OK:
        unit = "m" if task.kind == POSITION else "m, then rad"
        at = where(result.t[-1], result.q[-1], result.x[-1], unit, count - 1)
        raise SimulationError(f"{controller.name}: {message} {at}", result)
    return result


def _checked(call: str, name: str, value: object, size: int) -> np.ndarray:
    """The plant's answer as a float array of shape (size,), or a ConfigError naming it."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"the plant's {call}() returned {name} = {value!r}; expected "
                          f"{size} numbers") from None  # fmt: skip
    if arr.shape != (size,):
        raise ConfigError(
            f"the plant's {call}() returned {name} of shape {arr.shape}; expected ({size},)"
        )
    return arr


# -- the built-in plant as an external plant ---------------------------------------------------
@njit(cache=True)
def _accel(plant, q, qd, tau, work, out):
    """Qdd of eq. (1) at (q, qd) under ``tau``, and the contact force there into work's f.

    The loop's own kernels (:func:`varigain.sim.loop._accel_from_terms`): the same plant, and
    no LAPACK or BLAS call to compile (NumPy's solve and products took 11 s of compiling here).
    """
    _, t, fric, f, _, rhs, L = work
    _sense(plant, q, qd, work)
    if plant.friction_acts:  # else fric stays zero
        friction_torque(plant.gear, plant.viscous, plant.coulomb, plant.friction, qd, fric)
    _accel_from_terms(tau, fric, t, f, rhs, L, out, True)


@njit(cache=True)
def _advance(plant, q, qd, tau, h, substeps, work):
    """Classical RK4 over ``substeps`` steps of ``h`` [s], tau held; q, qd and f in place."""
    n = q.shape[0]
    a1, a2, a3, a4 = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    v2, v3, v4, qs = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    # element by element, the same arithmetic bit for bit: each array expression compiled a
    # kernel of its own (measured on the paper: the first step 4.1 s -> 3.3 s of compiling)
    for _ in range(substeps):
        _accel(plant, q, qd, tau, work, a1)
        for i in range(n):
            v2[i] = qd[i] + h / 2 * a1[i]
            qs[i] = q[i] + h / 2 * qd[i]
        _accel(plant, qs, v2, tau, work, a2)
        for i in range(n):
            v3[i] = qd[i] + h / 2 * a2[i]
            qs[i] = q[i] + h / 2 * v2[i]
        _accel(plant, qs, v3, tau, work, a3)
        for i in range(n):
            v4[i] = qd[i] + h * a3[i]
            qs[i] = q[i] + h * v3[i]
        _accel(plant, qs, v4, tau, work, a4)
        for i in range(n):
            q[i] += h / 6 * (qd[i] + 2 * v2[i] + 2 * v3[i] + v4[i])
            qd[i] += h / 6 * (a1[i] + 2 * a2[i] + 2 * a3[i] + a4[i])
    _sense(plant, q, qd, work)


@njit(cache=True)
def _sense(plant, q, qd, work):
    """The model terms and the contact force at (q, qd), into ``work``'s t and f."""
    ws, t, _, f, xdot, _, _ = work
    kernels.chain_terms(plant.model, plant.task, q, qd, ws, t)
    _contact(plant.contact, t.p, t.J, qd, xdot, f)


class SteppedPlant:
    """:class:`~varigain.plant.plant.Plant` as an :class:`ExternalPlant` (module doc).

    Args:
        plant: the robot as it really is, its friction and its environment (its drives and
            sensor stay with :func:`simulate_external`, which applies them).
        substeps: RK4 steps per control period (``Settings.plant_substeps``).
        task: the coordinates its contact force is given in, the controller's task (None: the
            tool point's position along the robot's workspace axes).
    """

    def __init__(self, plant: Plant, substeps: int = 1, task: PositionTask | None = None) -> None:
        """The plant's bundle as the compiled functions read it, and their scratch arrays."""
        robot = plant.robot
        if robot.drives is None:
            raise ConfigError(f"robot {robot.name!r} has no drive data; the plant needs them")
        task = task_on(robot, task)
        n, m = robot.dof, task.dimension
        self.substeps = int(substeps)
        self._plant = one_type(plant_data(plant, robot.kernel_data(), task.data(), 1.0))
        terms = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                           np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((0, 0)))  # fmt: skip
        # the kernels' workspace, the terms, friction, contact force, tool velocity, rhs, L
        self._work = (kernels.workspace(n), terms, np.zeros(n), np.zeros(m), np.zeros(m),
                      np.zeros(n), np.zeros((n, n)))  # fmt: skip
        self.q, self.qd = np.zeros(n), np.zeros(n)

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """Start at (q0, qd0); the contact force there [N]."""
        self.q, self.qd = np.array(q0, float), np.array(qd0, float)
        _sense(self._plant, self.q, self.qd, self._work)
        return self._work[3].copy()

    def step(self, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply ``tau`` [N m] for ``dt`` [s]; the new (q [rad], qd [rad/s], f_m [N])."""
        _advance(self._plant, self.q, self.qd, np.asarray(tau, float), dt / self.substeps,
                 self.substeps, self._work)  # fmt: skip
        return self.q.copy(), self.qd.copy(), self._work[3].copy()
