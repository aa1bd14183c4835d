"""How stiff the plant's ODE is, and the Runge-Kutta steps per control period that keep up.

Between two control samples the torque is held and RK4 integrates eq. (1). The smooth signs of
the friction (``tanh(qd / v_s)`` with v_s = 1e-4 rad/s) and the plane's spring make that ODE
stiff: linearised at rest, with the tool on the plane,

    M dqd = -(D_f + J^T C J) qd - J^T K J dq,

D_f the friction's slope at qd = 0 (joint by joint), C = D_m n n^T + (mu F / v_t) (I - n n^T)
on the position rows (the plane's damping, and its drag's slope at v_t = 0 under a normal
force F), K = K_m n n^T. Its rates are the eigenvalues of [[0, I], [-M^-1 J^T K J,
-M^-1 (D_f + J^T C J)]]. RK4 is stable for h |lambda| up to 2.79 on the real axis and 2.83 on
the imaginary one, and accurate well inside: the steps per period are the fewest with
h |lambda| <= ``HL_TARGET`` (issue 27: at h |lambda| = 2.48, the paper's Coulomb sweep moved
by up to 13 % when the step was refined).

The rates are taken at one state, the run's start (the inertia along a path changes them by
its own ratio); a scenario that fixes ``plant_step`` or ``plant_substeps`` is not changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varigain.plant.contact import PlaneContact
from varigain.plant.friction import Friction
from varigain.tasks import PositionTask, task_on

#: The largest h |lambda| the automatic choice allows [-].
HL_TARGET = 2.0
#: The most steps per period the automatic choice takes [-]: the data sheet's full Coulomb
#: friction needs 43 on the paper's robot; a plant stiffer than 100 steps allow (or with
#: absurd data) runs at 100 and the report states its h |lambda|, rather than a run that
#: silently costs thousands of times the paper's.
AUTO_MOST = 100


@dataclass(frozen=True)
class Stiffness:
    """The plant's fastest rates at a state [1/s], and the steps per period they ask for.

    Attributes:
        friction: the fastest rate of the friction alone.
        contact: of the plane alone (its spring, damping and drag), 0 without contact.
        total: of both together.
        substeps: the fewest RK4 steps per ``period`` with h * total <= HL_TARGET.
        period: the control period [s].
    """

    friction: float
    contact: float
    total: float
    substeps: int
    period: float

    @property
    def step_times_rate(self) -> float:
        """The product h |lambda| at the chosen step [-]."""
        return self.period / self.substeps * self.total


def friction_slope(friction: Friction, gear: np.ndarray, viscous: np.ndarray,
                   coulomb: np.ndarray) -> np.ndarray:  # fmt: skip
    """The slope d theta_i / d qd_i at qd = 0 [N m s / rad], the steepest point of the smooth sign.

    The torque of :func:`varigain.plant.friction.friction_torque`: G^2 b_v s_v qd plus
    |G| s_c f_c(tanh(qd / v_s)), whose slope at 0 is the larger of Tc+ and |Tc-| over v_s.
    """
    g = np.abs(np.asarray(gear, float))
    c = np.abs(np.asarray(coulomb, float)).max(axis=1)
    return (g * g * friction.viscous_scale * np.asarray(viscous, float)
            + g * friction.coulomb_scale * c / friction.velocity_scale)  # fmt: skip


def rates(M: np.ndarray, J: np.ndarray, slope: np.ndarray, contact: PlaneContact,
          normal_force: float) -> tuple[float, float, float]:  # fmt: skip
    """(friction, contact, total) fastest rates [1/s] of the linearised plant (module doc).

    ``J``: the task Jacobian (m, n); ``normal_force``: F [N] under the drag (>= 0).
    """
    n = M.shape[0]
    D_f = np.diag(slope)
    K = np.zeros((J.shape[0], J.shape[0]))
    C = np.zeros_like(K)
    if contact.enabled:
        nv = contact.normal
        rows = nv.shape[0] if contact.linear_rows is None else contact.linear_rows
        K = contact.stiffness * np.outer(nv, nv)
        C = contact.damping * np.outer(nv, nv)
        if contact.friction > 0.0:
            P = np.zeros_like(K)
            P[:rows, :rows] = np.eye(rows)
            drag = contact.friction * normal_force / contact.slip_velocity
            C = C + drag * (P - np.outer(nv, nv))
    stiff, damp = J.T @ K @ J, J.T @ C @ J

    def fastest(Kq: np.ndarray, Bq: np.ndarray) -> float:
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -np.linalg.solve(M, Kq)
        A[n:, n:] = -np.linalg.solve(M, Bq)
        return float(np.max(np.abs(np.linalg.eigvals(A))))

    zero = np.zeros((n, n))
    return fastest(zero, D_f), fastest(stiff, damp), fastest(stiff, D_f + damp)


def substeps_for(rate: float, period: float, most: int) -> int:
    """The fewest steps per ``period`` [s] with h * ``rate`` <= HL_TARGET, at most ``most``."""
    return int(min(most, max(1, np.ceil(period * rate / HL_TARGET - 1e-12))))


def of_plant(plant: object, q: np.ndarray, period: float, normal_force: float,
             most: int, task: PositionTask | None = None) -> Stiffness:  # fmt: skip
    """:class:`Stiffness` of a :class:`varigain.plant.plant.Plant` at rest at ``q`` [rad].

    ``task``: the controller's, whose coordinates the contact is given in (None: the tool
    point along the robot's workspace axes).
    """
    robot = plant.robot  # type: ignore[attr-defined]
    terms = task_on(robot, task).terms(robot, np.asarray(q, float), np.zeros(robot.dof))
    with np.errstate(all="ignore"):  # absurd data (1e308, 1e-320) give inf: the cap
        slope = friction_slope(plant.friction, robot.gear, robot.viscous, robot.coulomb)  # type: ignore[attr-defined]
        try:
            f, c, total = rates(terms.M, terms.J, slope, plant.contact, normal_force)  # type: ignore[attr-defined]
        except (np.linalg.LinAlgError, ValueError):
            f = c = total = float("inf")
    if not np.isfinite(total):
        return Stiffness(f, c, float("inf"), most, period)
    return Stiffness(f, c, total, substeps_for(total, period, most), period)
