"""A rigid spacecraft's attitude with three body torques, in modified Rodrigues parameters.

q = sigma, the MRPs of the body in the reference frame (sigma = tan(theta / 4) e: no
singularity short of a full turn, so a large slew has none on the way). With the body rate
omega = T(sigma) sigma_dot, T = 4 B^T / (1 + s)^2, s = sigma^T sigma and
B = (1 - s) I + 2 [sigma x] + 2 sigma sigma^T (sigma_dot = B omega / 4), Euler's equations
J omega_dot + omega x J omega = u become, premultiplied by T^T,

    T^T J T sigma_ddot + T^T (omega x J omega + J T_dot sigma_dot) = T^T u,

M = T^T J T, h = T^T (omega x J omega + J T_dot sigma_dot), G = T^T. The output is sigma.
p = (J11, J22, J33, J12, J13, J23) [kg m^2]; u: body torques [N m].

Written with tuples, not arrays: the loop calls these at every Runge-Kutta stage, and a small
array made per call costs more than the arithmetic.
"""


def _tensor(p):
    return ((p[0], p[3], p[4]), (p[3], p[1], p[5]), (p[4], p[5], p[2]))


def _b_transpose(s0, s1, s2, n2):
    """B^T = (1 - s) I - 2 [sigma x] + 2 sigma sigma^T, by rows."""
    d = 1.0 - n2
    return (
        (d + 2 * s0 * s0, 2 * s0 * s1 + 2 * s2, 2 * s0 * s2 - 2 * s1),
        (2 * s1 * s0 - 2 * s2, d + 2 * s1 * s1, 2 * s1 * s2 + 2 * s0),
        (2 * s2 * s0 + 2 * s1, 2 * s2 * s1 - 2 * s0, d + 2 * s2 * s2),
    )


def _t(q):
    """T = 4 B^T / (1 + s)^2, so that omega = T sigma_dot."""
    s0, s1, s2 = q[0], q[1], q[2]
    n2 = s0 * s0 + s1 * s1 + s2 * s2
    f = 4.0 / ((1.0 + n2) * (1.0 + n2))
    b = _b_transpose(s0, s1, s2, n2)
    return (
        (f * b[0][0], f * b[0][1], f * b[0][2]),
        (f * b[1][0], f * b[1][1], f * b[1][2]),
        (f * b[2][0], f * b[2][1], f * b[2][2]),
    )


def _t_dot_v(q, v):
    """dT/dt v for sigma_dot = v (T's derivative along the motion, applied to v)."""
    s0, s1, s2 = q[0], q[1], q[2]
    d0, d1, d2 = v[0], v[1], v[2]
    n2 = s0 * s0 + s1 * s1 + s2 * s2
    n2d = 2.0 * (s0 * d0 + s1 * d1 + s2 * d2)
    f = 4.0 / ((1.0 + n2) * (1.0 + n2))
    fd = -2.0 * f * n2d / (1.0 + n2)
    b = _b_transpose(s0, s1, s2, n2)
    # d(B^T)/dt = -n2d I - 2 [v x] + 2 (v sigma^T + sigma v^T)
    bd = (
        (-n2d + 4 * s0 * d0, 2 * (d0 * s1 + s0 * d1) + 2 * d2, 2 * (d0 * s2 + s0 * d2) - 2 * d1),
        (2 * (d1 * s0 + s1 * d0) - 2 * d2, -n2d + 4 * s1 * d1, 2 * (d1 * s2 + s1 * d2) + 2 * d0),
        (2 * (d2 * s0 + s2 * d0) + 2 * d1, 2 * (d2 * s1 + s2 * d1) - 2 * d0, -n2d + 4 * s2 * d2),
    )
    return (
        (fd * b[0][0] + f * bd[0][0]) * d0
        + (fd * b[0][1] + f * bd[0][1]) * d1
        + (fd * b[0][2] + f * bd[0][2]) * d2,
        (fd * b[1][0] + f * bd[1][0]) * d0
        + (fd * b[1][1] + f * bd[1][1]) * d1
        + (fd * b[1][2] + f * bd[1][2]) * d2,
        (fd * b[2][0] + f * bd[2][0]) * d0
        + (fd * b[2][1] + f * bd[2][1]) * d1
        + (fd * b[2][2] + f * bd[2][2]) * d2,
    )


def _mul(A, v):
    return (
        A[0][0] * v[0] + A[0][1] * v[1] + A[0][2] * v[2],
        A[1][0] * v[0] + A[1][1] * v[1] + A[1][2] * v[2],
        A[2][0] * v[0] + A[2][1] * v[1] + A[2][2] * v[2],
    )


def _mul_t(A, v):
    """A^T v."""
    return (
        A[0][0] * v[0] + A[1][0] * v[1] + A[2][0] * v[2],
        A[0][1] * v[0] + A[1][1] * v[1] + A[2][1] * v[2],
        A[0][2] * v[0] + A[1][2] * v[1] + A[2][2] * v[2],
    )


def inertia(p, q, M):
    """M(q) into M."""
    J, T = _tensor(p), _t(q)
    for j in range(3):
        col = _mul(J, (T[0][j], T[1][j], T[2][j]))  # J T e_j
        tc = _mul_t(T, col)  # T^T J T e_j
        for i in range(3):
            M[i, j] = tc[i]


def bias(p, q, qd, h):
    """h(q, qd) into h."""
    J, T = _tensor(p), _t(q)
    w = _mul(T, qd)
    jw = _mul(J, w)
    jtd = _mul(J, _t_dot_v(q, qd))
    r = (
        w[1] * jw[2] - w[2] * jw[1] + jtd[0],
        w[2] * jw[0] - w[0] * jw[2] + jtd[1],
        w[0] * jw[1] - w[1] * jw[0] + jtd[2],
    )
    out = _mul_t(T, r)
    for i in range(3):
        h[i] = out[i]


def actuation(p, q, G):
    """G(q) into G."""
    T = _t(q)
    for i in range(3):
        for j in range(3):
            G[i, j] = T[j][i]


def output(p, q, qd, y, J, jdqd):
    """The output y = phi(q), its Jacobian J and Jdot qd."""
    for i in range(3):
        y[i] = q[i]
        jdqd[i] = 0.0
        for j in range(3):
            J[i, j] = 1.0 if i == j else 0.0
