"""Compiled kinematics and dynamics of a serial chain of revolute joints (standard DH).

One implementation of each equation, used by the Python API, the single-step controller and
the compiled simulation loop alike.

Conventions (Corke/Paul standard DH, SI units):
    * link transform ``A_i = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; joint ``i`` turns
      about ``z_{i-1}`` through ``o_{i-1}``; link ``i`` is rigidly attached to frame ``i``.
    * ``dh`` rows are ``(theta_offset [rad], d [m], a [m], alpha [rad])``.
    * ``com[i]`` [m] and ``inertia[i]`` [kg m^2] (about the COM) are in link frame ``i``.
    * ``armature[i] = G_i^2 Jm_i`` [kg m^2] is added to ``M_ii`` (motor rotor inertia).
    * ``g(q)`` is the holding torque: ``tau = M qdd + C qd + g``.
    * the end-effector point is ``tool`` [m] in frame ``n``; the task rows pick which Cartesian
      coordinates form the task space.

Everything is written with explicit loops into caller-provided arrays so that the simulation
loop calls it without allocating.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _cross(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _matvec(A, v, out):
    for r in range(3):
        out[r] = A[r, 0] * v[0] + A[r, 1] * v[1] + A[r, 2] * v[2]


def workspace(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch arrays for :func:`evaluate` on an ``n``-joint chain (vectors, matrices)."""
    return np.zeros((6 * n + 12, 3)), np.zeros((2 * n + 1, 3, 3))


@njit(cache=True)
def frames(dh, q, R, o):
    """Fill rotations ``R[i]`` and origins ``o[i]`` of frames 0..n in the base frame."""
    n = q.shape[0]
    for r in range(3):
        o[0, r] = 0.0
        for c in range(3):
            R[0, r, c] = 1.0 if r == c else 0.0
    for i in range(n):
        th = q[i] + dh[i, 0]
        d = dh[i, 1]
        a = dh[i, 2]
        al = dh[i, 3]
        ct = np.cos(th)
        st = np.sin(th)
        ca = np.cos(al)
        sa = np.sin(al)
        # local rotation columns of Rz(th) Rx(al) and translation (a ct, a st, d)
        l00, l01, l02 = ct, -st * ca, st * sa
        l10, l11, l12 = st, ct * ca, -ct * sa
        l20, l21, l22 = 0.0, sa, ca
        t0, t1, t2 = a * ct, a * st, d
        for r in range(3):
            p0 = R[i, r, 0]
            p1 = R[i, r, 1]
            p2 = R[i, r, 2]
            R[i + 1, r, 0] = p0 * l00 + p1 * l10 + p2 * l20
            R[i + 1, r, 1] = p0 * l01 + p1 * l11 + p2 * l21
            R[i + 1, r, 2] = p0 * l02 + p1 * l12 + p2 * l22
            o[i + 1, r] = o[i, r] + p0 * t0 + p1 * t1 + p2 * t2


@njit(cache=True)
def evaluate(
    dh, mass, com, inertia, armature, gravity, tool, rows, q, qd, wv, wm, M, c, g, p, J, jdqd
):
    """All terms the controller and the plant need, from one pass over the chain.

    Args:
        dh, mass, com, inertia, armature, gravity, tool, rows: the chain data (module doc).
        q, qd: joint positions [rad] and velocities [rad/s], shape (n,).
        wv, wm: scratch from :func:`workspace`.
        M: out, (n, n) joint inertia [kg m^2], armature included.
        c: out, (n,) Coriolis and centrifugal torque ``C(q, qd) qd`` [N m].
        g: out, (n,) gravity holding torque [N m].
        p: out, (m,) task position [m].
        J: out, (m, n) task (linear) Jacobian [m/rad].
        jdqd: out, (m,) ``Jdot qd`` [m/s^2].
    """
    n = q.shape[0]
    R = wm[0 : n + 1]
    Iw = wm[n + 1 : 2 * n + 1]
    o = wv[0 : n + 1]
    cw = wv[n + 1 : 2 * n + 1]  # COM of link k+1 in base frame
    w = wv[2 * n + 1 : 3 * n + 2]  # angular velocity of link i (row i, i = 0..n)
    al = wv[3 * n + 2 : 4 * n + 3]  # angular acceleration with qdd = 0
    ao = wv[4 * n + 3 : 5 * n + 4]  # acceleration of origin o_i with qdd = 0
    F = wv[5 * n + 4 : 6 * n + 4]  # inertial force m a_c of link k+1, qdd = 0
    t1 = wv[6 * n + 4]
    t2 = wv[6 * n + 5]
    t3 = wv[6 * n + 6]
    pe = wv[6 * n + 7]
    N = wv[6 * n + 8]
    frames(dh, q, R, o)
    for r in range(3):
        w[0, r] = 0.0
        al[0, r] = 0.0
        ao[0, r] = 0.0
    for i in range(n):
        z = R[i, :, 2]
        for r in range(3):
            w[i + 1, r] = w[i, r] + qd[i] * z[r]
            t1[r] = qd[i] * z[r]
        _cross(w[i], t1, t2)
        for r in range(3):
            al[i + 1, r] = al[i, r] + t2[r]
            t1[r] = o[i + 1, r] - o[i, r]
        _cross(al[i + 1], t1, t2)
        _cross(w[i + 1], t1, t3)
        _cross(w[i + 1], t3, t1)
        for r in range(3):
            ao[i + 1, r] = ao[i, r] + t2[r] + t1[r]
    # link COM positions, world inertias, inertial forces with qdd = 0
    for k in range(n):
        _matvec(R[k + 1], com[k], t1)
        for r in range(3):
            cw[k, r] = o[k + 1, r] + t1[r]
        for r in range(3):
            for s in range(3):
                acc = 0.0
                for u in range(3):
                    for v in range(3):
                        acc += R[k + 1, r, u] * inertia[k, u, v] * R[k + 1, s, v]
                Iw[k, r, s] = acc
        _cross(al[k + 1], t1, t2)
        _cross(w[k + 1], t1, t3)
        _cross(w[k + 1], t3, t1)
        for r in range(3):
            F[k, r] = mass[k] * (ao[k + 1, r] + t2[r] + t1[r])
    # c_i and g_i: z_{i-1} . sum_{k>=i} [N_k + (c_k - o_{i-1}) x F_k]
    for i in range(n):
        z = R[i, :, 2]
        ci = 0.0
        gi = 0.0
        for k in range(i, n):
            _matvec(Iw[k], al[k + 1], t1)
            _matvec(Iw[k], w[k + 1], t2)
            _cross(w[k + 1], t2, t3)
            for r in range(3):
                N[r] = t1[r] + t3[r]
                t1[r] = cw[k, r] - o[i, r]
            _cross(t1, F[k], t2)
            ci += _dot(z, N) + _dot(z, t2)
            # holding torque against gravity: force -m g at the COM
            for r in range(3):
                t3[r] = -mass[k] * gravity[r]
            _cross(t1, t3, t2)
            gi += _dot(z, t2)
        c[i] = ci
        g[i] = gi
    # M_ij = sum_{k >= max(i,j)} m_k Jv_k[:, i].Jv_k[:, j] + z_i^T I_k z_j
    for i in range(n):
        for j in range(i, n):
            zi = R[i, :, 2]
            zj = R[j, :, 2]
            acc = 0.0
            for k in range(j, n):
                for r in range(3):
                    t1[r] = cw[k, r] - o[i, r]
                    t2[r] = cw[k, r] - o[j, r]
                _cross(zi, t1, t3)
                _cross(zj, t2, t1)
                acc += mass[k] * _dot(t3, t1)
                _matvec(Iw[k], zj, t2)
                acc += _dot(zi, t2)
            if i == j:
                acc += armature[i]
            M[i, j] = acc
            M[j, i] = acc
    # end-effector point, Jacobian, Jdot qd
    _matvec(R[n], tool, t1)
    for r in range(3):
        pe[r] = o[n, r] + t1[r]
    _cross(al[n], t1, t2)
    _cross(w[n], t1, t3)
    _cross(w[n], t3, N)
    for a_ in range(rows.shape[0]):
        r = rows[a_]
        p[a_] = pe[r]
        jdqd[a_] = ao[n, r] + t2[r] + N[r]
    for i in range(n):
        z = R[i, :, 2]
        for r in range(3):
            t1[r] = pe[r] - o[i, r]
        _cross(z, t1, t3)
        for a_ in range(rows.shape[0]):
            J[a_, i] = t3[rows[a_]]


@njit(cache=True)
def inertia_derivatives(dh, mass, com, inertia, q):
    """``dM[l] = dM/dq_l`` [kg m^2/rad], shape (n, n, n), from the kinematic Hessian.

    Uses ``dz_{i-1}/dq_l = z_{l-1} x z_{i-1}`` (l < i), ``dc_k/dq_l = z_{l-1} x (c_k - o_{l-1})``
    (l <= k) and ``dI_k/dq_l = [z_{l-1}]x I_k - I_k [z_{l-1}]x`` (l <= k), all exact.
    """
    n = q.shape[0]
    R = np.zeros((n + 1, 3, 3))
    o = np.zeros((n + 1, 3))
    frames(dh, q, R, o)
    cw = np.zeros((n, 3))
    Iw = np.zeros((n, 3, 3))
    for k in range(n):
        cw[k] = o[k + 1] + R[k + 1] @ com[k]
        Iw[k] = R[k + 1] @ inertia[k] @ R[k + 1].T
    z = np.zeros((n, 3))
    for i in range(n):
        z[i] = R[i, :, 2]
    dM = np.zeros((n, n, n))
    Jv = np.zeros((n, 3))  # row i: column i of the COM Jacobian of link k
    dJv = np.zeros((n, 3))
    dz = np.zeros((n, 3))
    a1 = np.zeros(3)
    a2 = np.zeros(3)
    b = np.zeros(3)
    for l_ in range(n):
        zl = z[l_]
        S = np.array([[0.0, -zl[2], zl[1]], [zl[2], 0.0, -zl[0]], [-zl[1], zl[0], 0.0]])
        for i in range(n):
            if l_ < i:
                _cross(zl, z[i], dz[i])
            else:
                dz[i] = 0.0
        for k in range(n):
            Jv[:] = 0.0
            dJv[:] = 0.0
            for i in range(k + 1):
                rk = cw[k] - o[i]
                _cross(z[i], rk, Jv[i])
                if l_ < i:
                    # both z_i and (c_k - o_i) turn with joint l
                    _cross(dz[i], rk, a1)
                    _cross(zl, rk, b)
                    _cross(z[i], b, a2)
                    dJv[i] = a1 + a2
                elif l_ <= k:
                    _cross(zl, cw[k] - o[l_], b)
                    _cross(z[i], b, dJv[i])
            dI = S @ Iw[k] - Iw[k] @ S if l_ <= k else np.zeros((3, 3))
            for i in range(k + 1):
                for j in range(k + 1):
                    val = mass[k] * (_dot(dJv[i], Jv[j]) + _dot(Jv[i], dJv[j]))
                    val += _dot(dz[i], Iw[k] @ z[j]) + _dot(z[i], Iw[k] @ dz[j])
                    val += _dot(z[i], dI @ z[j])
                    dM[l_, i, j] += val
    return dM


@njit(cache=True)
def coriolis_matrix(dh, mass, com, inertia, q, qd):
    """Christoffel-symbol Coriolis matrix ``C(q, qd)`` [N m s/rad], shape (n, n).

    ``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k``, so that ``Mdot - 2C`` is
    skew-symmetric and ``C qd`` equals the Coriolis vector of :func:`evaluate`.
    """
    n = q.shape[0]
    dM = inertia_derivatives(dh, mass, com, inertia, q)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = acc
    return C


@njit(cache=True)
def cholesky_solve(A, b, L, x):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n small); ``L`` is scratch.

    Returns False if ``A`` is not numerically positive definite.
    """
    n = b.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@njit(cache=True)
def invert(A, W, out):
    """Inverse of the square matrix ``A`` by Gauss-Jordan elimination with partial pivoting.

    ``W`` is (n, 2n) scratch. Returns the Frobenius condition number ``|A|_F |A^-1|_F``
    (infinite when ``A`` is exactly singular, in which case ``out`` is left unspecified).
    """
    n = A.shape[0]
    norm_a = 0.0
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
            W[i, n + j] = 1.0 if i == j else 0.0
            norm_a += A[i, j] * A[i, j]
    for col in range(n):
        piv = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                piv = r
        if best == 0.0:
            return np.inf
        if piv != col:
            for j in range(2 * n):
                tmp = W[col, j]
                W[col, j] = W[piv, j]
                W[piv, j] = tmp
        d = 1.0 / W[col, col]
        for j in range(2 * n):
            W[col, j] *= d
        for r in range(n):
            if r != col:
                f = W[r, col]
                if f != 0.0:
                    for j in range(2 * n):
                        W[r, j] -= f * W[col, j]
    norm_i = 0.0
    for i in range(n):
        for j in range(n):
            out[i, j] = W[i, n + j]
            norm_i += out[i, j] * out[i, j]
    return np.sqrt(norm_a * norm_i)
