"""The drives' room the brute-force way, for the tests: the torque's affine map, each drive's
window from the drive equations (not the kernels'), and a linear programme over the box's
vertices (``scipy.optimize.linprog``)."""

import itertools

import numpy as np
from scipy.optimize import linprog


def affine_torque(robot, q, qd, f):
    """(B, h) of tau = B a + h for a square task: B = M J^-1, h = C qd + g - B Jdot qd + J^T f."""
    terms = robot.terms(q, qd)
    B = terms.M @ np.linalg.inv(terms.J)
    return B, terms.c + terms.g - B @ terms.jdqd + terms.J.T @ f


def windows(robot, qd, u):
    """Each drive's torque window at speed qd, from the drive equations (not the kernel's)."""
    km, res, imax, vmax = robot.drives.as_array()
    gk = robot.gear * km
    emf = gk * qd
    i_lo = np.maximum(-u * imax, (-u * vmax - emf) / res)
    i_hi = np.minimum(u * imax, (u * vmax - emf) / res)  # below i_lo: no current is possible
    return np.where(gk >= 0, gk * i_lo, gk * i_hi), np.where(gk >= 0, gk * i_hi, gk * i_lo)


def lp_room(B, t, w, lo, hi):
    """max s such that every vertex of the box diag(w) s sigma around the centre, whose torque
    is t, keeps the torque in [lo, hi]; the linprog result."""
    rows, rhs = [], []
    for sigma in itertools.product((-1.0, 1.0), repeat=B.shape[1]):
        d = B @ (w * np.array(sigma))
        rows += [d, -d]
        rhs += [hi - t, t - lo]
    return linprog([-1.0], A_ub=np.concatenate(rows).reshape(-1, 1), b_ub=np.concatenate(rhs),
                   bounds=[(None, None)], method="highs")  # fmt: skip
