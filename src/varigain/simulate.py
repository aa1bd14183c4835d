"""The sampled-data closed loop of Fig. 1, compiled whole, and the Result it returns.

Per control sample k (t_k = k dt): the sensors read q, qd and the contact force; the control
law (:mod:`varigain.control.law`) computes the commanded torque; the drives turn it into the
torque they can deliver, which is held (zero-order hold) while the plant

    M(q) qdd + C(q, qd) qd + g(q) + theta(qd) + J^T f_m(x, xd) = tau_delivered     eq. (1)

is integrated to t_{k+1} by classical fixed-step Runge-Kutta 4 with ``plant_substeps`` steps.
The contact force inside the plant is evaluated at every Runge-Kutta stage; the sensor reads it
once per sample. One compiled kernel runs every sample of a run: no Python in between.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from varigain.control import law
from varigain.control.gains import Gains
from varigain.control.gains import potential as gains_potential
from varigain.control.impedance import Impedance, impedance_update
from varigain.errors import ConfigError, SimulationError
from varigain.models import SerialChain, kernels
from varigain.plant.contact import PlaneContact, plane_force
from varigain.plant.drives import drive_output
from varigain.plant.friction import Friction, friction_torque
from varigain.result import Result
from varigain.trajectories import Trajectory
from varigain.trajectories import evaluate as trajectory_evaluate

OK, NON_FINITE, SINGULAR, JOINT_LIMIT = 0, 1, 2, 3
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


@njit(cache=True, inline="always")
def _accel_from_terms(
    gear, viscous, coulomb, fparams, qd, tau, M, c, g, J, fenv, fric, rhs, L, qdd
):
    """Qdd of eq. (1) from the model terms and the contact force at one state."""
    n = qd.shape[0]
    m = J.shape[0]
    friction_torque(gear, viscous, coulomb, fparams, qd, fric)
    for i in range(n):
        v = tau[i] - c[i] - g[i] - fric[i]
        for r in range(m):
            v -= J[r, i] * fenv[r]
        rhs[i] = v
    return kernels.cholesky_solve(M, rhs, L, qdd)


@njit(cache=True, inline="always")
def _task_velocity(J, qd, out):
    for r in range(J.shape[0]):
        v = 0.0
        for j in range(qd.shape[0]):
            v += J[r, j] * qd[j]
        out[r] = v


@njit(cache=True, inline="always")
def _sense(chain, env, q, qd, ws, M, c, g, p, J, jdqd, xdot, force):
    """Model terms at (q, qd) and the environment's force at the tool, into the arrays."""
    dh, mass, com, inertia, armature, gravity, tool, rows = chain
    kernels.evaluate(
        dh, mass, com, inertia, armature, gravity, tool, rows, q, qd, ws, M, c, g, p, J, jdqd
    )
    _task_velocity(J, qd, xdot)
    plane_force(env, p, xdot, force)


@njit(cache=True, inline="always")
def _plant_accel(
    chain, gear, viscous, coulomb, fparams, env, q, qd, tau, ws, M, c, g, p, J, jdqd, xdot,
    fenv, fric, rhs, L, qdd,
):  # fmt: skip
    _sense(chain, env, q, qd, ws, M, c, g, p, J, jdqd, xdot, fenv)
    return _accel_from_terms(gear, viscous, coulomb, fparams, qd, tau, M, c, g, J, fenv, fric,
                             rhs, L, qdd)  # fmt: skip


@njit(cache=True, nogil=True)
def run_loop(
    chain, gear, viscous, coulomb, fparams, drives, limits_on, env, traj_kind, traj_params,
    gkind, shape, gparams, phi, gamma, ainv, imp_b, imp_k, feedforward, q0, qd0, dt, nsub,
    max_cond, qlim, guard, t_out, q_out, qd_out, cart_out, des_out, f_out, taucmd_out, tau_out,
    volt_out, amp_out, sat_out, lyap_out,
):  # fmt: skip
    """Run every sample; returns (status, number of samples recorded)."""
    n = q0.shape[0]
    m = chain[-1].shape[0]  # the task rows
    steps = t_out.shape[0] - 1
    ws = kernels.workspace(n)
    M, c, g = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    J, jdqd, p = np.zeros((m, n)), np.zeros(m), np.zeros(m)
    lu, Jinv, y = np.zeros((n, 2 * n)), np.zeros((n, m)), np.zeros(n)
    xdot, fenv, fric, rhs, L = np.zeros(m), np.zeros(m), np.zeros(n), np.zeros(n), np.zeros((n, n))
    f = np.zeros(m)
    state = np.zeros(2 * m)
    scratch = np.zeros(2 * m)
    q, qd = q0.copy(), qd0.copy()
    tau = np.zeros(n)
    kq, kv = np.zeros((4, n)), np.zeros((4, n))  # RK4 stage velocities and accelerations
    qs, vs = np.zeros(n), np.zeros(n)
    h = dt / nsub
    for k in range(steps + 1):
        t = k * dt
        # sensors: joint state and the force of the environment at the tool
        _sense(chain, env, q, qd, ws, M, c, g, p, J, jdqd, xdot, f)
        trajectory_evaluate(
            traj_kind, traj_params, m, t, des_out[k, 0], des_out[k, 1], des_out[k, 2]
        )
        cart = cart_out[k]
        cond = law.control_sample(
            gkind, shape, gparams, ainv, imp_b, imp_k, state, feedforward, qd, f, des_out[k, 0],
            des_out[k, 1], des_out[k, 2], M, c, g, p, J, jdqd, lu, Jinv, y, cart, taucmd_out[k],
        )  # fmt: skip
        drive_output(drives, gear, limits_on, taucmd_out[k], qd, tau, volt_out[k], amp_out[k],
                     sat_out[k])  # fmt: skip
        t_out[k] = t
        for i in range(n):
            q_out[k, i] = q[i]
            qd_out[k, i] = qd[i]
            tau_out[k, i] = tau[i]
        ed2 = 0.0
        for r in range(m):
            f_out[k, r] = f[r]
            ed2 += cart[law.ED, r] ** 2
        lyap_out[k] = 0.5 * ed2 + gains_potential(gkind, shape, gparams, cart[law.E])
        # guards on the sample just recorded, so the offending state is the last one kept
        for i in range(n):
            if not (np.isfinite(q[i]) and np.isfinite(qd[i])):
                return NON_FINITE, k + 1
        if guard:
            for i in range(n):
                if q[i] < qlim[i, 0] or q[i] > qlim[i, 1]:
                    return JOINT_LIMIT, k + 1
        if not cond <= max_cond:
            return SINGULAR, k + 1
        if k == steps:
            break
        impedance_update(phi, gamma, state, f, scratch)
        for sub in range(nsub):
            # classical RK4; stage s starts from q + a_s h kq[s-1], qd + a_s h kv[s-1]
            if sub == 0:
                # the first stage is at the sampled state: reuse the sensor's model terms
                ok = _accel_from_terms(gear, viscous, coulomb, fparams, qd, tau, M, c, g, J, f,
                                       fric, rhs, L, kv[0])  # fmt: skip
            else:
                ok = _plant_accel(chain, gear, viscous, coulomb, fparams, env, q, qd, tau,
                                  ws, M, c, g, p, J, jdqd, xdot, fenv, fric, rhs, L,
                                  kv[0])  # fmt: skip
            for i in range(n):
                kq[0, i] = qd[i]
            for st in range(1, 4):
                a = 0.5 * h if st < 3 else h
                for i in range(n):
                    qs[i] = q[i] + a * kq[st - 1, i]
                    vs[i] = qd[i] + a * kv[st - 1, i]
                    kq[st, i] = vs[i]
                ok &= _plant_accel(chain, gear, viscous, coulomb, fparams, env, qs, vs, tau,
                                   ws, M, c, g, p, J, jdqd, xdot, fenv, fric, rhs, L,
                                   kv[st])  # fmt: skip
            for i in range(n):
                q[i] += h / 6.0 * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
                qd[i] += h / 6.0 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
            if not ok:  # M not positive definite: only with a non-finite state
                return NON_FINITE, k + 1
    return OK, steps + 1


def simulate(
    plant: Plant,
    controller: Controller,
    trajectory: Trajectory,
    q0: object,
    settings: Settings | None = None,
    qd0: object | None = None,
) -> Result:
    """Run the closed loop from rest (or ``qd0``) at ``q0`` [rad] and return the Result.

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
    out = {
        "t": np.zeros(N),
        "q": np.zeros((N, n)),
        "qd": np.zeros((N, n)),
        "cart": np.zeros((N, law.CART_ROWS, m)),
        "des": np.zeros((N, 3, m)),
        "force": np.zeros((N, m)),
        "tau_cmd": np.zeros((N, n)),
        "tau": np.zeros((N, n)),
        "voltage": np.zeros((N, n)),
        "current": np.zeros((N, n)),
        "saturated": np.zeros((N, n), dtype=np.bool_),
        "lyapunov": np.zeros(N),
    }
    chain = tuple(np.ascontiguousarray(a) for a in robot.kernel_args())
    wall = time.perf_counter()
    status, count = run_loop(
        chain, robot.gear, robot.viscous, robot.coulomb, plant.friction.as_array(),
        robot.drives.as_array(), plant.drive_limits, plant.contact.as_array(), trajectory.kind,
        trajectory.params, controller.gains.kind, controller.gains.shape_code,
        controller.gains.params, disc.phi, disc.gamma, disc.ainv, disc.damping, disc.stiffness,
        controller.force_feedforward, q_init, qd_init, settings.control_period,
        int(settings.plant_substeps), settings.max_condition, robot.joint_limits,
        settings.joint_limit_guard, out["t"], out["q"], out["qd"], out["cart"], out["des"],
        out["force"], out["tau_cmd"], out["tau"], out["voltage"], out["current"],
        out["saturated"], out["lyapunov"],
    )  # fmt: skip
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


def _message(status: int) -> str:
    return {
        OK: "",
        NON_FINITE: "the state became non-finite",
        SINGULAR: "the task Jacobian became near-singular",
        JOINT_LIMIT: "a joint left its limits",
    }[status]
