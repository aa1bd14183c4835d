"""TSID's task-space inverse dynamics with torque bounds: the QP peer a user would pick instead.

TSID (Del Prete et al., https://github.com/stack-of-tasks/tsid, PyPI ``tsid``) solves, at each
sample, a quadratic programme for the joint accelerations and torques of the rigid-body model:
minimise |J qdd + Jdot qd - a_des|^2 subject to M qdd + h = tau and tau_lo <= tau <= tau_hi,
with a_des = xdd_d + K_v (xd_d - xd) + K_p (x_d - x) (TSID's TaskSE3Equality, its translation
rows on the task axes). The torque bounds are the drives' windows at the measured joint speed
(current, and the supply less the back-EMF, times ``utilisation``: the very windows of the
drives law, :func:`varigain.control.room.torque_window`), so that where the PD asks for more
than the drives give, the QP finds the torque inside them whose task acceleration is closest,
instead of clipping joint by joint. It is the torque-bounded alternative to the saturating
gains: the bound is enforced in the solver, not designed into the law.

What it does not have, and the comparison states: the impedance loop (it tracks x_d; the
contact force is not fed back) and the friction (neither law models it). It runs in Python,
behind :class:`varigain.sim.external.SteppedPlant` through
:func:`varigain.sim.external.simulate_external`: the same plant, drives and guards as the compiled
laws. TSID is an optional dependency (``pip install 'varigain[peers]'``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from varigain.control import law as law_rows
from varigain.control.gains import SATURATING
from varigain.control.room import drive_rows, torque_window
from varigain.errors import ConfigError, SimulationError
from varigain.peers.pinocchio_model import pinocchio_model
from varigain.robots import SerialChain
from varigain.robots.urdf import need_pinocchio
from varigain.tasks import PositionTask, task_on
from varigain.trajectories import Trajectory


def need_tsid() -> Any:
    """The tsid module, or a ConfigError saying what to install."""
    try:
        with warnings.catch_warnings():
            # its bindings register one boost converter twice, which Python reports on import
            warnings.filterwarnings("ignore", "to-Python converter", RuntimeWarning)
            import tsid
    except ImportError:
        raise ConfigError(
            "the TSID peer needs tsid, which has no working wheel on PyPI: docs/modelling.md "
            "§9.3 says how to build it"
        ) from None
    return tsid


@dataclass(frozen=True)
class TsidPeer:
    """The TSID peer as a controller of :func:`varigain.sim.external.simulate_external`.

    Attributes:
        name: its name in the records and the report.
        kp: K_p per task axis [1/s^2]; K_v = 2 sqrt(K_p) (critical damping, as Table 1's).
        utilisation: the fraction of each drive's current and voltage limits the bounds allow.
    """

    name: str
    kp: np.ndarray
    utilisation: float = 0.9
    model: SerialChain | None = None  # the controller's model; None: the plant's robot
    task: PositionTask | None = None  # what it tracks; None: the workspace's position

    def stepper(self, robot: SerialChain, trajectory: Trajectory, dt: float,
                q0: np.ndarray) -> TsidStep:  # fmt: skip
        """The step object for one run of the plant ``robot``."""
        model = self.model or robot
        return TsidStep(model, task_on(model, self.task), trajectory, np.asarray(self.kp, float),
                        self.utilisation)  # fmt: skip


def for_experiment(exp: Any) -> TsidPeer:
    """The TSID peer of a scenario's experiment, or a ConfigError saying why it has none.

    Its k_p is the scenario's first saturating controller's (the law it stands beside), its
    bounds the drives' windows at ``design.utilisation``, its model the controller's. It needs
    a square position task of a robot with drives.
    """
    robot, task = exp.robot, exp.task
    kp = next((c.gains.kp for c in exp.controllers if c.gains.kind == SATURATING), None)
    if kp is None:
        raise ConfigError("the TSID peer takes its k_p from a saturating controller; the "
                          "scenario has none")  # fmt: skip
    if robot.drives is None:
        raise ConfigError("the TSID peer bounds the torque by the drives; the robot has none")
    if robot.dof != task.dimension or task.position_rows != task.dimension:
        raise ConfigError(f"the TSID peer needs a square position task; the robot has "
                          f"{robot.dof} joints and the task {task.dimension} rows "
                          f"({task.position_rows} of them positions)")  # fmt: skip
    utilisation = exp.design.utilisation
    return TsidPeer("tsid", np.asarray(kp, float), utilisation, model=robot, task=task)


class TsidStep:
    """One TSID solve per sample; ``tau`` [N m] and ``cart`` (the law's records) after each."""

    def __init__(self, robot: SerialChain, task: PositionTask, trajectory: Trajectory,
                 kp: np.ndarray, utilisation: float) -> None:  # fmt: skip
        """The formulation on ``robot``'s Pinocchio model: the task, the bounds, the solver."""
        tsid = need_tsid()
        if task.position_rows != task.dimension:
            raise ConfigError("the TSID peer tracks a position task; this task has "
                              "orientation rows")  # fmt: skip
        pin = need_pinocchio()
        self.pin, self.robot, self.trajectory = pin, robot, trajectory
        self.model, self.frame = pinocchio_model(robot)
        self.data = self.model.createData()
        self.axes = list(task_on(robot, task).axes)
        n, m = robot.dof, len(self.axes)
        try:
            self.wrapper = tsid.RobotWrapper(self.model, tsid.FIXED_BASE_SYSTEM, False)
            self.form = tsid.InverseDynamicsFormulationAccForce("tsid", self.wrapper, False)
        except MemoryError:  # what the PyPI wheel's bindings do against a libtsid built here
            raise ConfigError(
                "tsid's Python bindings do not match its C++ library (PyPI's tsid wheel "
                "against a libtsid built from its sdist); ci/install-tsid in varigain's "
                "repository builds matching ones"
            ) from None
        self.task = tsid.TaskSE3Equality("tool", self.wrapper, "tool")
        mask = np.zeros(6)
        mask[self.axes] = 1.0
        gains = np.zeros(6)
        gains[self.axes] = kp
        self.kp, self.kv = kp, 2.0 * np.sqrt(kp)
        self.task.setKp(gains)
        self.task.setKd(2.0 * np.sqrt(gains))
        self.task.setMask(mask)
        self.task.useLocalFrame(False)  # the errors in world axes, as the task's rows are
        self.form.addMotionTask(self.task, 1.0, 1, 0.0)
        self.bounds = tsid.TaskActuationBounds("drives", self.wrapper)
        self.form.addActuationTask(self.bounds, 1.0, 0, 0.0)
        self.solver = tsid.SolverHQuadProgFast("qp")
        self.solver.resize(self.form.nVar, self.form.nEq, self.form.nIn)
        self.sample = tsid.TrajectorySample(12, 6)
        self.rows, self.utilisation = drive_rows(robot), float(utilisation)
        self.lo, self.hi = np.zeros(n), np.zeros(n)
        self.tau = np.zeros(n)
        self.cart = np.zeros((law_rows.CART_ROWS, m))

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, xd, xdd = self.trajectory.at(t)
        pos, vel, acc = np.zeros(3), np.zeros(6), np.zeros(6)
        # the axes off the task follow the tool (masked out of the task in any case)
        pos[self.axes], vel[self.axes], acc[self.axes] = x, xd, xdd
        self.sample.value(np.concatenate([pos, np.eye(3).reshape(-1)]))
        self.sample.derivative(vel)
        self.sample.second_derivative(acc)
        return x, xd, xdd

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, f: np.ndarray) -> None:
        """Solve at (t, q, qd); the measured force ``f`` is not used (module doc)."""
        pin, c = self.pin, self.cart
        for j in range(q.shape[0]):
            self.lo[j], self.hi[j] = torque_window(self.rows, self.utilisation, qd[j], j)
        self.bounds.setBounds(self.lo, self.hi)
        x_d, xd_d, xdd_d = self._reference(t)
        self.task.setReference(self.sample)
        hqp = self.form.computeProblemData(t, q, qd)
        sol = self.solver.solve(hqp)
        if sol.status != 0:
            raise SimulationError(
                f"TSID's QP found no solution at t = {t:.4f} s (status {sol.status}): no "
                "torque within the drives' bounds"
            )
        self.tau[:] = self.form.getActuatorForces(sol)
        qdd = self.form.getAccelerations(sol)
        pin.forwardKinematics(self.model, self.data, q, qd, qdd)
        pin.updateFramePlacements(self.model, self.data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        x = self.data.oMf[self.frame].translation[self.axes]
        xdot = pin.getFrameVelocity(self.model, self.data, self.frame, frame).linear[self.axes]
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.frame,
                                                frame).linear[self.axes]  # fmt: skip
        R = law_rows
        c[R.X], c[R.XDOT], c[R.XO], c[R.XDO], c[R.XDDO] = x, xdot, x_d, xd_d, xdd_d
        c[R.E], c[R.ED] = x_d - x, xd_d - xdot
        c[R.KP], c[R.KV], c[R.ACC] = self.kp, self.kv, acc


__all__ = ["TsidPeer", "TsidStep", "for_experiment", "need_tsid"]
