"""One axis of magnetic levitation: a steel ball below an electromagnet.

q = z, the gap between the magnet's face and the ball [m], positive downwards. The magnet pulls
with k i^2 / z^2, so m z_ddot = m g - k i^2 / z^2: M = m, h = -m g, G = -k / z^2 and the input
u = i^2 [A^2], which the coil's current bounds to 0 <= u <= i_max^2 (the magnet only pulls).
Strongly non-linear, and unstable without control. The output is z.
p = (m [kg], g [m/s^2], k [N m^2/A^2]).
"""


def inertia(p, q, M):
    """M(q) into M."""
    M[0, 0] = p[0]


def bias(p, q, qd, h):
    """h(q, qd) into h."""
    h[0] = -p[0] * p[1]


def actuation(p, q, G):
    """G(q) into G."""
    G[0, 0] = -p[2] / (q[0] * q[0])


def output(p, q, qd, y, J, jdqd):
    """The output y = phi(q), its Jacobian J and Jdot qd."""
    y[0] = q[0]
    J[0, 0] = 1.0
    jdqd[0] = 0.0
