"""The paper's controller as data: its task, gains, impedance, model, posture and drives law."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from varigain.bundles import LawData
from varigain.control import room
from varigain.control.gains import Gains
from varigain.control.impedance import Impedance
from varigain.control.posture import Posture
from varigain.control.room import DriveRoom
from varigain.robots import SerialChain
from varigain.tasks import PositionTask, task_on


def posture_rows(controller: Controller, robot: SerialChain, q0: np.ndarray) -> np.ndarray:
    """The law's posture rows (k_p,n, k_max,n, v_0,n, q_n), (4, n); (4, 0) without null space.

    q_n is the controller's posture target, else the robot's posture, else ``q0``.
    """
    n, m = robot.dof, controller.task_of(robot).dimension
    if n == m:
        return np.zeros((4, 0))
    posture = controller.posture
    return np.vstack([posture.gains(n).params, posture.resolve(n, robot.posture, q0)])


@dataclass(frozen=True)
class Controller:
    """The paper's controller: gains of eq. (6) and the impedance of eq. (5).

    Attributes:
        name: label used in results and reports.
        task: what it tracks (:mod:`varigain.tasks`), which sets the m rows of its gains,
            impedance and trajectory; None: the tool point's position along all the axes it
            moves along (:attr:`varigain.robots.SerialChain.workspace_axes`).
        gains: constant or saturating PD gains.
        impedance: desired impedance A, B, K.
        force_feedforward: add the measured force J^T f_m to the torque (eq. 4).
        model: the rigid-body model the law inverts; None: the plant's robot itself (the
            model is exact). A different chain (same joints and task) is a model mismatch.
        posture: the null-space posture of an arm with more joints than task rows
            (:mod:`varigain.control.posture`); unused when they are as many.
        room: the drives law (:class:`varigain.control.room.DriveRoom`): k_max of the
            saturating gains follows the room the drives leave at each sample; None: the gains'
            own k_max.
    """

    name: str
    gains: Gains
    impedance: Impedance
    force_feedforward: bool = True
    model: SerialChain | None = None
    posture: Posture = field(default_factory=Posture)
    room: DriveRoom | None = None
    task: PositionTask | None = None

    def task_of(self, robot: SerialChain) -> PositionTask:
        """The task this controller tracks on ``robot``, checked against it.

        Args:
            robot: the robot it controls (its model).

        Raises:
            ConfigError: a task the robot cannot be controlled in (:meth:`PositionTask.check`).
        """
        return task_on(robot, self.task)

    def law_data(self, model: SerialChain, dt: float, q0: np.ndarray) -> LawData:
        """What the compiled law reads (:class:`varigain.bundles.LawData`), for ``model``.

        Args:
            model: the robot the law inverts.
            dt: the control period [s] (the impedance filter is discretised at it).
            q0: the run's initial joint positions [rad] (a posture task's default target).
        """
        disc, kind = self.impedance.discretise(dt), self.task_of(model).kind
        return LawData(self.gains.kind, self.gains.shape_code, self.gains.params, disc.maps,
                       disc.bound, self.force_feedforward, kind, disc.force_target,
                       posture_rows(self, model, q0), *self.room_fields(model, dt))  # fmt: skip

    def room_fields(self, model: SerialChain, dt: float) -> tuple:
        """LawData's fields of the drives law, from ``follows_drives`` on, for ``model``.

        Args:
            model: the robot the law inverts.
            dt: the control period [s].
        """
        if self.room is None:
            return room.no_room(model.dof, self.task_of(model).dimension)
        return self.room.law_fields(model, dt)

    def initial_law_state(self) -> np.ndarray:
        """The law's state at a run's start (:func:`varigain.control.room.initial_state`)."""
        return room.initial_state(self.gains.kp)
