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


def _pack(
    robot: SerialChain, controller: Controller, trajectory: Trajectory, dt: float
) -> np.ndarray:
    n, m = robot.dof, len(robot.task_axes)
    disc = controller.impedance.discretise(dt)
    g = controller.gains
    head = [n, m, g.kind, g.shape_code, trajectory.kind, float(controller.force_feedforward),
            trajectory.params.size, 0.0]  # fmt: skip
    parts = [np.array(head, dtype=float)]
    parts += [np.ravel(a).astype(float) for a in robot.kernel_args()[:-1]]  # rows go apart
    parts += [np.ravel(a) for a in (g.params, disc.ainv, disc.damping, disc.stiffness, disc.phi,
                                    disc.gamma, trajectory.params)]  # fmt: skip
    return np.ascontiguousarray(np.concatenate(parts))


def _state_layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """(start, size) of each buffer in the state array, in the order :func:`_step` reads."""
    sizes = [
        ("imp", 2 * m), ("scratch", 2 * m), ("ws", kernels.STRIDE * n), ("M", n * n), ("c", n),
        ("g", n), ("p", m), ("J", m * n), ("jdqd", m), ("lu", 2 * n * n), ("Jinv", n * m),
        ("y", n), ("cart", law.CART_ROWS * m), ("tau", n), ("des", 3 * m),
    ]  # fmt: skip
    out, start = {}, 0
    for name, size in sizes:
        out[name] = (start, size)
        start += size
    return out


@njit(cache=True)
def _step(cfg, rows, state, t, q, qd, f):
    n = int(cfg[0])
    m = int(cfg[1])
    gkind = int(cfg[2])
    shape = int(cfg[3])
    tkind = int(cfg[4])
    ff = cfg[5] != 0.0
    ntp = int(cfg[6])
    o = _HEADER
    dh = cfg[o : o + 6 * n].reshape((n, 6))
    o += 6 * n
    mass = cfg[o : o + n]
    o += n
    com = cfg[o : o + 3 * n].reshape((n, 3))
    o += 3 * n
    inertia = cfg[o : o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    armature = cfg[o : o + n]
    o += n
    gravity = cfg[o : o + 3]
    tool = cfg[o + 3 : o + 6]
    o += 6
    gparams = cfg[o : o + 3 * m].reshape((3, m))
    o += 3 * m
    ainv = cfg[o : o + m * m].reshape((m, m))
    o += m * m
    imp_b = cfg[o : o + m * m].reshape((m, m))
    o += m * m
    imp_k = cfg[o : o + m * m].reshape((m, m))
    o += m * m
    phi = cfg[o : o + 4 * m * m].reshape((2 * m, 2 * m))
    o += 4 * m * m
    gamma = cfg[o : o + 2 * m * m].reshape((2 * m, m))
    o += 2 * m * m
    tparams = cfg[o : o + ntp]
    s = 0
    imp = state[s : s + 2 * m]
    s += 2 * m
    scratch = state[s : s + 2 * m]
    s += 2 * m
    ws = state[s : s + kernels.STRIDE * n]
    s += kernels.STRIDE * n
    M = state[s : s + n * n].reshape((n, n))
    s += n * n
    c = state[s : s + n]
    s += n
    g = state[s : s + n]
    s += n
    p = state[s : s + m]
    s += m
    J = state[s : s + m * n].reshape((m, n))
    s += m * n
    jdqd = state[s : s + m]
    s += m
    lu = state[s : s + 2 * n * n].reshape((n, 2 * n))
    s += 2 * n * n
    Jinv = state[s : s + n * m].reshape((n, m))
    s += n * m
    y = state[s : s + n]
    s += n
    cart = state[s : s + law.CART_ROWS * m].reshape((law.CART_ROWS, m))
    s += law.CART_ROWS * m
    tau = state[s : s + n]
    s += n
    des = state[s : s + 3 * m].reshape((3, m))
    kernels.evaluate(dh, mass, com, inertia, armature, gravity, tool, rows, q, qd, ws, M, c, g, p,
                     J, jdqd)  # fmt: skip
    trajectory_evaluate(tkind, tparams, m, t, des[0], des[1], des[2])
    cond = law.control_sample(gkind, shape, gparams, ainv, imp_b, imp_k, imp, ff, qd, f,
                              des[0], des[1], des[2], M, c, g, p, J, jdqd, lu, Jinv, y, cart,
                              tau)  # fmt: skip
    impedance_update(phi, gamma, imp, f, scratch)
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
        self._cfg = _pack(robot, controller, trajectory, control_period)
        self._rows = robot.rows
        layout = _state_layout(self.n, self.m)
        self._state = np.zeros(sum(size for _, size in layout.values()))
        t0, nt = layout["tau"]
        c0, nc = layout["cart"]
        self.tau = self._state[t0 : t0 + nt]
        self.cart = self._state[c0 : c0 + nc].reshape(law.CART_ROWS, self.m)
        self.last_condition = 1.0

    def reset(self) -> None:
        """Forget the impedance filter's state (x_a = xd_a = 0)."""
        self._state[:] = 0.0

    def step(self, t: float, q: np.ndarray, qd: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Commanded joint torque [N m] at time ``t`` [s] from the measured state and force.

        ``q`` [rad], ``qd`` [rad/s] and ``force`` [N] must be float64 arrays of shape (n,),
        (n,) and (m,). The returned array is a buffer of this object, overwritten by the next
        call: copy it to keep it. Task-space quantities of the sample are in :attr:`cart`
        (rows as in :mod:`varigain.control.law`).
        """
        cond = _step(self._cfg, self._rows, self._state, t, q, qd, force)
        if not cond <= self.max_condition:
            raise SingularityError(
                f"task Jacobian is near-singular at t = {t} s: condition number {cond:.3g} "
                f"exceeds the threshold {self.max_condition:.3g}"
            )
        self.last_condition = cond
        return self.tau
