"""A position task: the tool point's position along some of the base frame's axes.

A task takes the robot, as mink's ``Task.compute_jacobian(configuration)``: it maps the
robot's joint state to the m task coordinates x the law of eq. (6) works on
(:meth:`PositionTask.terms`), says how a target and a measured x differ
(:meth:`PositionTask.compute_error`, :func:`varigain.tasks.error.task_error`) and which
posture reaches a target (:meth:`PositionTask.inverse_kinematics`). The robot knows no task:
only its tool point and the base-frame axes that point moves along
(:attr:`varigain.robots.SerialChain.workspace_axes`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from varigain._numerics import rounded
from varigain.bundles import POSE, POSITION, TaskData
from varigain.errors import ConfigError, SingularityError
from varigain.robots.chain import DynamicsTerms, SerialChain, position_axes
from varigain.tasks.error import AXES, task_error
from varigain.tasks.rotation import rotation_exp, rotation_log


@dataclass(frozen=True)
class OperationalSpaceTerms:
    """Eq. (2) terms: ``H*`` [kg], ``C* xd`` [N], ``g*`` [N]."""

    H: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray


@dataclass(frozen=True)
class PositionTask:
    """The tool point's position along ``axes`` of the base frame (0 = x, 1 = y, 2 = z) [m]."""

    axes: tuple[int, ...] = (0, 1, 2)
    kind: ClassVar[int] = POSITION
    name: ClassVar[str] = "position"

    def __post_init__(self) -> None:
        """Check the axes: 1 to 3 distinct values among 0, 1, 2."""
        object.__setattr__(self, "axes", position_axes("task axes", self.axes))

    @property
    def dimension(self) -> int:
        """m, the number of task coordinates."""
        return len(self.axes)

    @property
    def labels(self) -> tuple[str, ...]:
        """The coordinates' names, e.g. ("x", "y", "z")."""
        return tuple(AXES[a] for a in self.axes)

    @property
    def position_rows(self) -> int:
        """How many of the rows are positions [m] (the first ones; the rest are rotations)."""
        return len(self.axes)

    @property
    def rows(self) -> tuple[int, ...]:
        """The rows' codes: 0-2 base-frame position, 3-5 orientation (a pose's last)."""
        return self.axes

    def data(self) -> TaskData:
        """The task as the kernels read it."""
        return TaskData(self.kind, np.array(self.rows, dtype=np.int64), np.eye(3))

    def check(self, robot: SerialChain) -> PositionTask:
        """This task, if ``robot`` can be controlled in it; else a ConfigError that says why.

        At most as many rows as joints (fewer: a redundant arm, see
        :mod:`varigain.control.law`), and position rows only along the axes the robot's tool
        point moves along (another row of J would be zero at every posture).

        Args:
            robot: the robot the task would control.
        """
        if self.dimension > robot.dof:
            raise ConfigError(
                f"a {self.name} task on {self.labels} has {self.dimension} rows; {robot.name} "
                f"has {robot.dof} joints, and a task may have at most as many rows as joints"
            )
        outside = [AXES[a] for a in self.axes if a not in robot.workspace_axes]
        if outside:
            along = ", ".join(AXES[a] for a in robot.workspace_axes)
            raise ConfigError(
                f"the task's position rows include {', '.join(outside)}, along which the tool "
                f"point of {robot.name} does not move (it moves along {along})"
            )
        return self

    def terms(self, robot: SerialChain, q: object, qd: object | None = None) -> DynamicsTerms:
        """Every kinematic and dynamic term at one state, from one kernel call.

        M, c and g are the robot's; p, J and Jdot qd are this task's coordinates [m, rad],
        Jacobian and bias acceleration (a pose's orientation coordinates r = log(R_f^T R)).

        Args:
            robot: the robot.
            q: joint positions [rad], shape (n,).
            qd: joint velocities [rad/s], shape (n,); None: at rest.
        """
        out = robot.kernel_terms(self.data(), q, qd)
        if self.kind == POSE:  # the orientation rows' coordinates, r = log(R_f^T R)
            out.p[-3:] = rotation_log(out.R.ravel())
        return DynamicsTerms(*out)

    def compute_position(self, robot: SerialChain, q: object) -> np.ndarray:
        """The task coordinates x(q) [m], shape (m,).

        Args:
            robot: the robot.
            q: joint positions [rad], shape (n,).
        """
        return self.terms(robot, q).p

    def compute_jacobian(self, robot: SerialChain, q: object) -> np.ndarray:
        """J(q) = dx/dq [m/rad], shape (m, n).

        Args:
            robot: the robot.
            q: joint positions [rad], shape (n,).
        """
        return self.terms(robot, q).J

    def compute_error(self, target: object, x: object) -> np.ndarray:
        """The error e = target - x [m, rad], shape (m,): what the gains of eq. (6) act on.

        For a pose, x's orientation rows are the measured rotation vector r = log(R_f^T R).

        Args:
            target: the target coordinates, shape (m,).
            x: the measured coordinates, shape (m,).
        """
        t = np.array(target, dtype=float).reshape(-1)
        xv = np.array(x, dtype=float).reshape(-1)
        if t.shape != (self.dimension,) or xv.shape != (self.dimension,):
            raise ConfigError(
                f"target and x must have shape ({self.dimension},); got {t.shape}, {xv.shape}"
            )
        R = np.eye(3)
        if self.kind == POSE:
            R = np.array(rotation_exp(*xv[-3:])).reshape(3, 3)
        rows = np.stack([t, np.zeros(self.dimension), xv, np.zeros(self.dimension)])
        task_error(self.kind, R, self.dimension, rows, 0, 1, 2, 3)
        return rows[3]

    def operational_space(
        self, robot: SerialChain, q: object, qd: object, max_condition: float = 1e6
    ) -> OperationalSpaceTerms:
        """The terms of eq. (2): ``f_a = H* xdd + C* xd + g* (+ friction + f_m)``.

        ``H* = J^-T M J^-1`` [kg], ``C* xd = J^-T (C qd - M J^-1 Jdot qd)`` [N] and
        ``g* = J^-T g`` [N], for a square task.

        Args:
            robot: the robot.
            q: joint positions [rad], shape (n,).
            qd: joint velocities [rad/s], shape (n,).
            max_condition: the largest Frobenius condition number of J accepted.

        Raises:
            SingularityError: if the Frobenius condition number of J exceeds
                ``max_condition`` (the simulation loop uses the same measure).
        """
        t = self.terms(robot, q, qd)
        cond = float(np.linalg.cond(t.J, "fro"))
        if not np.isfinite(cond) or cond > max_condition:
            qv = rounded(np.asarray(q, dtype=float))
            raise SingularityError(
                f"task Jacobian is near-singular at q = {qv} rad: "
                f"condition number {cond:.3g} exceeds the threshold {max_condition:.3g}"
            )
        Jinv = np.linalg.inv(t.J)
        H = Jinv.T @ t.M @ Jinv
        mu = Jinv.T @ (t.c - t.M @ Jinv @ t.jdqd)
        return OperationalSpaceTerms(H=0.5 * (H + H.T), coriolis=mu, gravity=Jinv.T @ t.g)

    def inverse_kinematics(
        self,
        robot: SerialChain,
        x: object,
        arm: str = "right",
        elbow: str = "up",
        seed: object | None = None,
    ) -> np.ndarray:
        """Joint angles [rad] that put the task coordinates at ``x`` [m, rad].

        The robot's closed form where it has one for the tool point along all its workspace
        axes (``arm``, ``elbow`` pick its branch); else numerical IK within the joint limits
        (:mod:`varigain.tasks.ik`) from ``seed`` [rad] (default the robot's :attr:`home`).

        Args:
            robot: the robot.
            x: the target coordinates, shape (m,).
            arm: the closed form's shoulder branch, "right" or "left".
            elbow: the closed form's elbow branch, "up" or "down".
            seed: where numerical IK starts [rad], shape (n,).

        Raises:
            UnreachableError: beyond the reach bound, or no posture within the limits found.
        """
        from varigain.tasks.ik import TOLERANCE, numerical_ik

        xv = np.asarray(x, dtype=float)
        m = self.dimension
        if xv.shape != (m,):
            raise ConfigError(f"x must have shape ({m},); got shape {xv.shape}")
        if self._beyond_reach(robot, xv[None]).size:
            raise robot.unreachable(xv, "it lies beyond the arm's reach")
        ik = self._closed_form(robot)
        if ik is not None:
            return ik(robot, xv, arm, elbow)
        start = None if seed is None else robot.joint_vector("seed", seed)
        q, err = numerical_ik(robot, self, xv, start)
        if err >= TOLERANCE:
            raise robot.unreachable(xv, f"no posture within the joint limits reaches it (the "
                                        f"closest found is {1e3 * err:.3g} mm away)")  # fmt: skip
        return q

    def inverse_kinematics_rows(
        self, robot: SerialChain, x: object, arm: str = "right", elbow: str = "up"
    ) -> np.ndarray:
        """:meth:`inverse_kinematics` of each row of ``x`` (s, m) [m, rad]: (s, n) [rad].

        The robot's closed form takes all the rows at once (the design's regions map
        thousands of points); numerical IK goes row by row from the robot's home.

        Args:
            robot: the robot.
            x: the target coordinates, a point a row, shape (s, m).
            arm: the closed form's shoulder branch, "right" or "left".
            elbow: the closed form's elbow branch, "up" or "down".

        Raises:
            UnreachableError: for the first row out of reach, naming it.
        """
        xv = np.asarray(x, dtype=float)
        m = self.dimension
        if xv.ndim != 2 or xv.shape[1] != m:
            raise ConfigError(f"x must have shape (s, {m}); got shape {xv.shape}")
        ik = self._closed_form(robot)
        if ik is None or not len(xv):
            return np.array([self.inverse_kinematics(robot, r, arm, elbow) for r in xv]
                            ).reshape(len(xv), robot.dof)  # fmt: skip
        bad = self._beyond_reach(robot, xv)
        if bad.size:  # the closed form first names a row before it that it cannot reach
            ik(robot, xv[: int(bad[0])], arm, elbow)
            raise robot.unreachable(xv[int(bad[0])], "it lies beyond the arm's reach")
        return np.asarray(ik(robot, xv, arm, elbow))

    def _closed_form(self, robot: SerialChain) -> Callable[..., np.ndarray] | None:
        """The robot's closed-form IK if it solves this task, else None.

        It solves for the tool point along all of the robot's workspace axes.
        """
        if robot.ik is not None and self.kind != POSE and self.axes == robot.workspace_axes:
            return robot.ik
        return None

    def _beyond_reach(self, robot: SerialChain, xv: np.ndarray) -> np.ndarray:
        """Indices of the rows of ``xv`` (s, m) that are not finite or beyond the reach bound.

        Such a point cannot be reached on any branch; refusing it first also keeps absurd
        coordinates (1e308 m) out of the closed forms' squares.
        """
        far = np.abs(xv[:, : self.position_rows]).max(axis=1) > robot.reach()
        return np.flatnonzero(~np.isfinite(xv).all(axis=1) | far)


def task_on(robot: SerialChain, task: PositionTask | None = None) -> PositionTask:
    """``task`` checked on ``robot`` (:meth:`PositionTask.check`); None: the default task.

    The default is the tool point's position along all the axes it moves along (its
    ``workspace_axes``): what a Controller, a peer or a plant given no task tracks.

    Args:
        robot: the robot.
        task: the task, or None.
    """
    if task is None:  # a system (varigain.systems) has its own default: all its outputs
        default = getattr(robot, "default_task", None)
        task = default() if default is not None else PositionTask(robot.workspace_axes)
    return task.check(robot)
