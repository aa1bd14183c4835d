"""A planar five-bar parallel linkage: two driven base joints, the end point P the output.

Base joints at B1 = (0, 0) and B2 = (d, 0); proximal links of length l1 at the driven angles
q1, q2 (from the x axis) end at the elbows E_i = B_i + l1 (cos q_i, sin q_i); distal links of
length l2 meet at P, on the branch above the line E1 E2. The chain closes: |P - E_i| = l2.
Differentiating the closure, A P_dot = B q_dot with A's rows (P - E_i)^T and
B = diag((P - E_i) . t_i), t_i = l1 (-sin q_i, cos q_i): J = A^-1 B. A is singular where the
distal links align (the parallel singularity: P not held), B where a proximal link aligns with
its distal one (the serial singularity).

Mass model: each proximal link turns with its motor, inertia I about its base joint; the end
effector and the distal links are a point mass m_p at P. So T = 1/2 I |q_dot|^2 +
1/2 m_p |J q_dot|^2 and V = m_p g P_y, and Lagrange's equations give M = I 1 + m_p J^T J,
h = m_p J^T (Jdot q_dot) + m_p g J^T e_y (the terms in dJ/dq cancel). u: the motor torques.
p = (d, l1, l2 [m], I [kg m^2], m_p [kg], g [m/s^2]).
"""

import math


def _closure(p, q, qd):
    """P, J (by rows), P_dot and Jdot q_dot of the closed chain at (q, q_dot)."""
    d, l1, l2 = p[0], p[1], p[2]
    c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    e1x, e1y = l1 * c1, l1 * s1
    e2x, e2y = d + l1 * c2, l1 * s2
    wx, wy = e2x - e1x, e2y - e1y
    half2 = 0.25 * (wx * wx + wy * wy)
    height = math.sqrt(l2 * l2 - half2)  # NaN where the distal links cannot meet
    size = math.sqrt(wx * wx + wy * wy)
    px = 0.5 * (e1x + e2x) - height * wy / size
    py = 0.5 * (e1y + e2y) + height * wx / size
    a1x, a1y, a2x, a2y = px - e1x, py - e1y, px - e2x, py - e2y  # rows of A
    b1 = a1x * (-l1 * s1) + a1y * (l1 * c1)
    b2 = a2x * (-l1 * s2) + a2y * (l1 * c2)
    det = a1x * a2y - a1y * a2x
    # J = A^-1 diag(b1, b2)
    j00, j01 = a2y * b1 / det, -a1y * b2 / det
    j10, j11 = -a2x * b1 / det, a1x * b2 / det
    vx, vy = j00 * qd[0] + j01 * qd[1], j10 * qd[0] + j11 * qd[1]
    # Jdot q_dot = A^-1 r, r_i = -|P_dot - E_i_dot|^2 - l1 q_i_dot^2 (P - E_i) . (cos q_i, sin q_i)
    d1x, d1y = vx + l1 * s1 * qd[0], vy - l1 * c1 * qd[0]
    d2x, d2y = vx + l1 * s2 * qd[1], vy - l1 * c2 * qd[1]
    r1 = -(d1x * d1x + d1y * d1y) - l1 * qd[0] * qd[0] * (a1x * c1 + a1y * s1)
    r2 = -(d2x * d2x + d2y * d2y) - l1 * qd[1] * qd[1] * (a2x * c2 + a2y * s2)
    ax, ay = (a2y * r1 - a1y * r2) / det, (-a2x * r1 + a1x * r2) / det
    return px, py, j00, j01, j10, j11, ax, ay


def inertia(p, q, M):
    """M(q) = I 1 + m_p J^T J into M."""
    _, _, j00, j01, j10, j11, _, _ = _closure(p, q, (0.0, 0.0))
    mp = p[4]
    M[0, 0] = p[3] + mp * (j00 * j00 + j10 * j10)
    M[0, 1] = mp * (j00 * j01 + j10 * j11)
    M[1, 0] = M[0, 1]
    M[1, 1] = p[3] + mp * (j01 * j01 + j11 * j11)


def bias(p, q, qd, h):
    """H = m_p J^T (Jdot q_dot + g e_y) into h."""
    _, _, j00, j01, j10, j11, ax, ay = _closure(p, q, qd)
    mp, g = p[4], p[5]
    h[0] = mp * (j00 * ax + j10 * (ay + g))
    h[1] = mp * (j01 * ax + j11 * (ay + g))


def output(p, q, qd, y, J, jdqd):
    """The end point P, its Jacobian J and Jdot q_dot."""
    px, py, j00, j01, j10, j11, ax, ay = _closure(p, q, qd)
    y[0], y[1] = px, py
    J[0, 0], J[0, 1], J[1, 0], J[1, 1] = j00, j01, j10, j11
    jdqd[0], jdqd[1] = ax, ay
