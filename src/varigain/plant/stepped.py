"""The built-in plant one control period at a time, for a controller that is not varigain's.

:func:`varigain.external.simulate_external` runs a controller against any plant that speaks
:class:`varigain.external.ExternalPlant`. :class:`SteppedPlant` is the built-in plant in that
form: eq. (1), M(q) qdd + C(q, qd) qd + g(q) + theta(qd) + J^T f_m = tau, with the same
compiled model terms, friction (:func:`varigain.plant.friction.friction_torque`) and plane
(:func:`varigain.plant.contact.plane_force`) the loop inlines, and classical RK4 over the
scenario's substeps with tau held, the stages in Python. A peer controller that cannot be
compiled into the loop (:mod:`varigain.peers`) thus runs against the very plant varigain's own
laws run against; the tests hold it to the compiled loop's runs within 1e-9 m.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.bundles import ModelTerms
from varigain.models import kernels
from varigain.plant.contact import plane_force
from varigain.plant.friction import friction_torque
from varigain.simulate import Plant


@njit(cache=True)
def _accel(chain, task, fric_data, env, q, qd, tau, ws, t, fric, f, out):
    """Qdd of eq. (1) at (q, qd) under ``tau``; the contact force there into ``f``."""
    kernels.chain_terms(chain, task, q, qd, ws, t)
    plane_force(env, t.p, t.J @ qd, f)
    gear, viscous, coulomb, params, acts = fric_data
    if acts:
        friction_torque(gear, viscous, coulomb, params, qd, fric)
    out[:] = np.linalg.solve(t.M, tau - t.c - t.g - fric - t.J.T @ f)


@njit(cache=True)
def _advance(chain, task, fric_data, env, q, qd, tau, h, substeps, ws, t, fric, f):
    """Classical RK4 over ``substeps`` steps of ``h`` [s], tau held; q, qd and f in place."""
    n = q.shape[0]
    a1, a2, a3, a4 = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for _ in range(substeps):
        _accel(chain, task, fric_data, env, q, qd, tau, ws, t, fric, f, a1)
        v2 = qd + h / 2 * a1
        _accel(chain, task, fric_data, env, q + h / 2 * qd, v2, tau, ws, t, fric, f, a2)
        v3 = qd + h / 2 * a2
        _accel(chain, task, fric_data, env, q + h / 2 * v2, v3, tau, ws, t, fric, f, a3)
        v4 = qd + h * a3
        _accel(chain, task, fric_data, env, q + h * v3, v4, tau, ws, t, fric, f, a4)
        q += h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    kernels.chain_terms(chain, task, q, qd, ws, t)
    plane_force(env, t.p, t.J @ qd, f)


class SteppedPlant:
    """:class:`~varigain.simulate.Plant` as an external plant (module doc).

    Args:
        plant: the robot as it really is, its friction and its environment (its drives and
            sensor stay with :func:`~varigain.external.simulate_external`, which applies them).
        substeps: RK4 steps per control period (``Settings.plant_substeps``).
    """

    def __init__(self, plant: Plant, substeps: int = 1) -> None:
        """The plant's data as the compiled functions read them, and their scratch arrays."""
        robot = plant.robot
        n, m = robot.dof, len(robot.task_axes)
        self.substeps = int(substeps)
        self._chain, self._task = robot.kernel_data(), robot.task.data()
        self._fric_data = (np.ascontiguousarray(robot.gear, float),
                           np.ascontiguousarray(robot.viscous, float),
                           np.ascontiguousarray(robot.coulomb, float), plant.friction.as_array(),
                           bool(plant.friction.acts(robot.viscous, robot.coulomb)))  # fmt: skip
        self._env = plant.contact.as_array()
        self._ws = kernels.workspace(n)
        self._t = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                             np.zeros((m, n)), np.zeros(m), np.eye(3))  # fmt: skip
        self._fric, self._f = np.zeros(n), np.zeros(m)
        self.q, self.qd = np.zeros(n), np.zeros(n)

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """Start at (q0, qd0); the contact force there [N]."""
        self.q, self.qd = np.array(q0, float), np.array(qd0, float)
        kernels.chain_terms(self._chain, self._task, self.q, self.qd, self._ws, self._t)
        plane_force(self._env, self._t.p, self._t.J @ self.qd, self._f)
        return self._f.copy()

    def step(self, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply ``tau`` [N m] for ``dt`` [s]; the new (q [rad], qd [rad/s], f_m [N])."""
        _advance(self._chain, self._task, self._fric_data, self._env, self.q, self.qd,
                 np.asarray(tau, float), dt / self.substeps, self.substeps, self._ws, self._t,
                 self._fric, self._f)  # fmt: skip
        return self.q.copy(), self.qd.copy(), self._f.copy()
