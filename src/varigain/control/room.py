"""The drives' room at one state: the largest box of feedback acceleration they can give.

The law's torque is affine in the commanded task acceleration a (eq. 4 in joint form):

    tau = B a + h,   B = M J^-1,   h = C qd + g - B Jdot qd + J^T f_m      (the model's terms)

Drive j (:mod:`varigain.plant.drives`) delivers tau_j = G_j Km_j i_j with |i_j| <= u i_max,j
(the amplifier) and |R_j i_j + Km_j G_j qd_j| <= u V_max,j (the supply less the back-EMF at
the present joint speed), u the utilisation: a window [T_lo,j, T_hi,j] of torque at this
speed, not symmetric about zero when qd_j != 0. The box |a_i - c_i| <= w_i s around the
feed-forward c (xdd_o: the reference's acceleration less the impedance term) fits every
window if and only if, for every joint j,

    T_lo,j <= t_j - sum_i |B_ji| w_i s   and   t_j + sum_i |B_ji| w_i s <= T_hi,j,   t = B c + h

(a box's image under a row of B spans t_j +- sum_i |B_ji| w_i s). So the largest s is

    s* = min_j min(T_hi,j - t_j, t_j - T_lo,j) / sum_i |B_ji| w_i

exactly, in O(n m) with no allocation and no LP. s* < 0 says the feed-forward alone does not
fit (the reference asks more than the drives give). A joint with no B (a row of zeros) limits
nothing unless its own torque t_j already lies outside its window (then s* = -inf).
Torque-limited drives (a URDF's effort limits, :meth:`varigain.models.Drives.torque_limits`)
are the same with Km = R = 1 and no voltage limit: a constant window.

The tests compare s* with a linear programme over the box's vertices
(``scipy.optimize.linprog``) and with the drive model itself at random states.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.models import SerialChain


@njit(cache=True, inline="always")
def torque_window(drives, gear, utilisation, qd, j):
    """(T_lo, T_hi) [N m]: the torque drive j can deliver at joint speed ``qd`` [rad/s].

    ``drives`` (4, n): rows Km [N m/A], R [ohm], i_max [A], V_max [V]; ``gear`` (n,). Past the
    speed at which the back-EMF leaves the supply less than R i_max, the window is empty
    (T_lo > T_hi): no torque of either sign is in reach, and the room is negative.
    """
    km, res, imax, vmax = drives[0, j], drives[1, j], drives[2, j], drives[3, j]
    gk = gear[j] * km
    emf = gk * qd
    i_lo = max(-utilisation * imax, (-utilisation * vmax - emf) / res)
    i_hi = min(utilisation * imax, (utilisation * vmax - emf) / res)
    if gk >= 0.0:
        return gk * i_lo, gk * i_hi
    return gk * i_hi, gk * i_lo


@njit(cache=True, inline="always")
def drive_room(B, h, center, drives, gear, utilisation, qd, shape):
    """s* of the module doc: the largest s with the box |a_i - center_i| <= shape_i s in reach.

    Args:
        B: (n, m) torque per unit of task acceleration [N m / (m/s^2)], M J^-1.
        h: (n,) the torque at a = 0 [N m].
        center: (m,) the feed-forward acceleration c [m/s^2].
        drives, gear: the drives' rows (Km, R, i_max, V_max) and the gear ratios.
        utilisation: the fraction of each limit the law may use.
        qd: (n,) joint speeds [rad/s].
        shape: (m,) the box's shape w (all ones: balanced) [-].

    Returns:
        s* [m/s^2 per unit of shape]: +inf when nothing binds, -inf when a joint's torque at the
        centre is outside its window with no acceleration to move it, negative when the
        centre alone does not fit.
    """
    n, m = B.shape[0], B.shape[1]
    best = np.inf
    for j in range(n):
        lo, hi = torque_window(drives, gear, utilisation, qd[j], j)
        t = h[j]
        spread = 0.0
        for i in range(m):
            t += B[j, i] * center[i]
            spread += abs(B[j, i]) * shape[i]
        left = min(hi - t, t - lo)
        if spread > 0.0:
            best = min(best, left / spread)
        elif left < 0.0:
            best = -np.inf
    return best


@njit(cache=True, inline="always")
def kmax_of_room(s):
    """k_max [m/s^2] with k + 2 sqrt(k) = s (eq. 11 with v_0 = sqrt(k_max/k_p)); 0 for s <= 0."""
    if s <= 0.0:
        return 0.0
    r = np.sqrt(1.0 + s) - 1.0
    return r * r


def room_at(
    robot: SerialChain,
    q: np.ndarray,
    qd: np.ndarray,
    center: np.ndarray,
    force: np.ndarray | None = None,
    utilisation: float = 0.9,
    shape: np.ndarray | None = None,
) -> tuple[float, np.ndarray, np.ndarray]:
    """s* at one state of ``robot`` (a square task), with B and h: :func:`drive_room` in Python.

    ``force``: the measured contact force f_m [N] the law feeds forward (default none).
    """
    t = robot.terms(q, qd)
    m = t.J.shape[0]
    Jinv = np.linalg.inv(t.J)
    B = t.M @ Jinv
    h = t.c + t.g - B @ t.jdqd + (t.J.T @ force if force is not None else 0.0)
    drives = robot.drives
    if drives is None:
        raise ValueError(f"{robot.name} has no drives")
    w = np.ones(m) if shape is None else np.asarray(shape, float)
    gear = np.asarray(robot.gear, float)
    s = drive_room(B, h, np.asarray(center, float), drives.as_array(), gear, float(utilisation),
                   np.asarray(qd, float), w)  # fmt: skip
    return float(s), B, h
