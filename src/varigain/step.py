"""The controller one sample at a time, for users who run their own loop or drive hardware.

:class:`ControllerStep` packs everything the control law needs into two flat arrays once, at
construction; each :meth:`ControllerStep.step` is then one call into a compiled kernel that
evaluates the model, the trajectory and the law of :mod:`varigain.control.law` (the very
functions the simulation loop runs) and advances the impedance filter, without allocating.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.control import law
from varigain.control.impedance import impedance_update
from varigain.errors import ConfigError, SingularityError
from varigain.models import SerialChain, kernels
from varigain.simulate import Controller
from varigain.trajectories import Trajectory
from varigain.trajectories import evaluate as trajectory_evaluate

_HEADER = 8  # n, m, gains kind, shape, trajectory kind, feedforward, len(traj params), spare
# slots of the matrix stack: constants first, then the per-sample scratch the law fills
DH, COM, GAINS, AINV, IMP_B, IMP_K, PHI, GAMMA, M_, J_, LU, JINV, CART, DES = range(14)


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
    """(start, size) of each vector in the state array, in the order :func:`_step` reads."""
    sizes = [("imp", 2 * m), ("scratch", 2 * m), ("ws", kernels.STRIDE * n), ("c", n),
             ("g", n), ("p", m), ("jdqd", m), ("y", n), ("tau", n)]  # fmt: skip
    out, start = {}, 0
    for name, size in sizes:
        out[name] = (start, size)
        start += size
    return out


@njit(cache=True)
def _step(cfg, mats, rows, state, t, q, qd, f):
    n = int(cfg[0])
    m = int(cfg[1])
    gkind = int(cfg[2])
    shape = int(cfg[3])
    tkind = int(cfg[4])
    ff = cfg[5] != 0.0
    ntp = int(cfg[6])
    o = _HEADER
    mass = cfg[o : o + n]
    o += n
    inertia = cfg[o : o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    armature = cfg[o : o + n]
    o += n
    gravity = cfg[o : o + 3]
    tool = cfg[o + 3 : o + 6]
    o += 6
    tparams = cfg[o : o + ntp]
    s = 0
    imp = state[s : s + 2 * m]
    s += 2 * m
    scratch = state[s : s + 2 * m]
    s += 2 * m
    ws = state[s : s + kernels.STRIDE * n]
    s += kernels.STRIDE * n
    c = state[s : s + n]
    s += n
    g = state[s : s + n]
    s += n
    p = state[s : s + m]
    s += m
    jdqd = state[s : s + m]
    s += m
    y = state[s : s + n]
    s += n
    tau = state[s : s + n]
    dh = mats[DH, :n, :6]
    M = mats[M_, :n, :n]
    J = mats[J_, :m, :n]
    des = mats[DES, :3, :m]
    kernels.evaluate(dh, mass, mats[COM, :n, :3], inertia, armature, gravity, tool, rows, q, qd,
                     ws, M, c, g, p, J, jdqd)  # fmt: skip
    trajectory_evaluate(tkind, tparams, m, t, des[0], des[1], des[2])
    cart = mats[CART, : law.CART_ROWS, :m]
    cond = law.control_sample(gkind, shape, mats[GAINS, :3, :m], mats[AINV, :m, :m],
                              mats[IMP_B, :m, :m], mats[IMP_K, :m, :m], imp, ff, qd, f, des[0],
                              des[1], des[2], M, c, g, p, J, jdqd, mats[LU, :n, : 2 * n],
                              mats[JINV, :n, :m], y, cart, tau)  # fmt: skip
    impedance_update(mats[PHI, : 2 * m, : 2 * m], mats[GAMMA, : 2 * m, :m], imp, f, scratch)
    return cond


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
        cond = _step(self._cfg, self._mats, self._rows, self._state, t, q, qd, force)
        if cond <= self.max_condition:
            return self.tau
        raise SingularityError(
            f"task Jacobian is near-singular at t = {t} s: condition number {cond:.3g} "
            f"exceeds the threshold {self.max_condition:.3g}"
        )
