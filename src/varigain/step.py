"""The controller one sample at a time, for users who run their own loop or drive hardware.

:class:`ControllerStep` packs everything the control law needs into two flat arrays once, at
construction; each :meth:`ControllerStep.step` is then one call into a compiled kernel that
evaluates the model, the trajectory and the law of :mod:`varigain.control.law` (the very
functions the simulation loop runs) and advances the impedance filter, without allocating.
"""

from __future__ import annotations

import numpy as np

from varigain.control import law
from varigain.errors import ConfigError, SingularityError
from varigain.loop import CART, M_
from varigain.models import SerialChain, kernels
from varigain.simulate import Controller, compiled_loop
from varigain.trajectories import Trajectory


def _shapes(n: int, m: int) -> list[tuple[int, int]]:
    return [(n, 6), (n, 3), (3, m), (m, m), (m, m), (m, m), (2 * m, 2 * m), (2 * m, m),
            (n, n), (m, n), (n, 2 * n), (n, m), (law.CART_ROWS, m), (3, m)]  # fmt: skip


def _pack(
    robot: SerialChain, controller: Controller, trajectory: Trajectory, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The flat constants (header, vectors, inertias) and the stack of matrices.

    Matrices live in one 3-D array, each in the top-left corner of its slot, so that the
    kernel takes them as slices (free) rather than reshapes of a flat buffer.
    """
    n, m = robot.dof, len(robot.task_axes)
    disc = controller.impedance.discretise(dt)
    g = controller.gains
    dh, mass, com, inertia, armature, gravity, tool, _ = robot.kernel_args()
    head = [n, m, g.kind, g.shape_code, trajectory.kind, float(controller.force_feedforward),
            trajectory.params.size, 0.0]  # fmt: skip
    flat = np.concatenate([np.array(head, dtype=float), mass, np.ravel(inertia), armature,
                           gravity, tool, trajectory.params])  # fmt: skip
    shapes = _shapes(n, m)
    mats = np.zeros((len(shapes), max(r for r, _ in shapes), max(c for _, c in shapes)))
    for slot, value in enumerate((dh, com, g.params, disc.ainv, disc.damping, disc.stiffness,
                                  disc.phi, disc.gamma)):  # fmt: skip
        mats[slot, : value.shape[0], : value.shape[1]] = value
    return np.ascontiguousarray(flat), mats


def _state_layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """(start, size) of each vector in the state array.

    In the order :func:`varigain.loop.controller_step` reads them.
    """
    sizes = [("imp", 2 * m), ("scratch", 2 * m), ("ws", kernels.STRIDE * n), ("c", n),
             ("g", n), ("p", m), ("jdqd", m), ("y", n), ("tau", n)]  # fmt: skip
    out, start = {}, 0
    for name, size in sizes:
        out[name] = (start, size)
        start += size
    return out


class ControllerStep:
    """The paper's controller as a sampled-data block: ``tau = step(t, q, qd, f_m)``.

    Args:
        robot: the model the controller inverts.
        controller: gains and impedance.
        trajectory: the desired trajectory x_d(t).
        control_period: the sample time dt [s] the impedance filter is discretised for; call
            :meth:`step` once per period.
        max_condition: :meth:`step` raises when cond_F(J) exceeds it.
    """

    def __init__(
        self,
        robot: SerialChain,
        controller: Controller,
        trajectory: Trajectory,
        control_period: float = 1e-3,
        max_condition: float = 1e6,
    ) -> None:
        """Pack the data and allocate every buffer once."""
        if not np.isfinite(control_period) or control_period <= 0:
            raise ConfigError(
                f"control_period must be a finite number > 0 s; got {control_period!r}"
            )
        self.robot = robot
        self.n, self.m = robot.dof, len(robot.task_axes)
        self.max_condition = float(max_condition)
        self._cfg, self._mats = _pack(robot, controller, trajectory, control_period)
        self._rows = robot.rows
        self._kernel = compiled_loop(robot).controller_step
        layout = _state_layout(self.n, self.m)
        self._state = np.zeros(sum(size for _, size in layout.values()))
        t0, nt = layout["tau"]
        self.tau = self._state[t0 : t0 + nt]
        self.cart = self._mats[CART, : law.CART_ROWS, : self.m]

    def reset(self) -> None:
        """Forget the impedance filter's state (x_a = xd_a = 0)."""
        self._state[:] = 0.0
        self._mats[M_:] = 0.0

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Commanded joint torque [N m] at time ``t`` [s] from the measured state and force.

        ``q`` [rad], ``qd`` [rad/s] and ``force`` [N] must be float64 arrays of shape (n,),
        (n,) and (m,). The returned array is a buffer of this object, overwritten by the next
        call: copy it to keep it. Task-space quantities of the sample are in :attr:`cart`
        (rows as in :mod:`varigain.control.law`).

        Raises:
            SingularityError: cond_F(J) exceeds ``max_condition`` (or J is singular).
        """
        cond = self._kernel(self._cfg, self._mats, self._rows, self._state, t, q, qd, force)
        if cond <= self.max_condition:
            return self.tau
        raise SingularityError(
            f"task Jacobian is near-singular at t = {t} s: condition number {cond:.3g} "
            f"exceeds the threshold {self.max_condition:.3g}"
        )
