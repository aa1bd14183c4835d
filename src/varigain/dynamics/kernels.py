"""Compiled kinematics and dynamics of a serial chain of revolute and prismatic joints.

One implementation of each equation, used by the Python API, the single-step controller and
the compiled simulation loop alike.

Conventions (SI units):
    * joint ``i`` sits at a fixed placement ``P_i = (R_i, p_i)`` in the frame of body ``i-1``
      (the base's for the first joint) and moves along that frame's z axis: a revolute joint
      turns about it, body ``i``'s frame is ``B_i = B_(i-1) P_i Rz(q_i)`` (q_i [rad]); a
      prismatic joint slides along it, ``B_i = B_(i-1) P_i Tz(q_i)`` (q_i [m]). Any such
      chain takes this form (a URDF joint's axis is folded into its placement,
      :mod:`varigain.robots.chain`); standard DH is the revolute case
      ``P_i = Tz(d_(i-1)) Tx(a_(i-1)) Rx(alpha_(i-1)) Rz(theta_i)``.
    * ``joints`` rows are ``(R_i row-major (9), p_i (3), kind)``, kind 0 for a revolute joint
      and 1 for a prismatic one, as :func:`kernel_joints` makes them.
    * a joint's torque, velocity and limits are a force [N], a speed [m/s] and positions [m]
      for a prismatic joint: every "[N m]" and "[rad]" below reads so on its entries.
    * ``com[i]`` [m] and ``inertia[i]`` [kg m^2] (about the COM) are in body ``i``'s frame.
    * ``armature[i] = G_i^2 Jm_i`` [kg m^2] is added to ``M_ii`` (motor rotor inertia).
    * ``g(q)`` is the holding torque: ``tau = M qdd + C qd + g``.
    * the end-effector point is ``tool`` [m] in the last body's frame; the task rows pick which
      Cartesian coordinates form the task space.

Everything is written with explicit loops into caller-provided arrays so that the simulation
loop calls it without allocating.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain._numerics import sincos

#: Workspace floats per link used by :func:`chain_terms`: the motion (w, u), COM, force,
#: moment and world inertia (6), in that order.
STRIDE = 21


@njit(cache=True, inline="always")
def workspace(n):
    """Scratch array for :func:`chain_terms` on an ``n``-joint chain.

    Inlined: a loop form's n is a constant, which numba would compile a copy of its own for.
    """
    return np.zeros(STRIDE * n)


def kernel_joints(placements: np.ndarray, prismatic: object = None) -> np.ndarray:
    """Joint placements (n, 3, 4) ``[R | p]`` as the kernels read them: shape (n, 13).

    ``prismatic`` (n,) flags the joints that slide (None: every joint turns); it is the last
    column, 1.0 for a prismatic joint.

    Rotation entries within 4 ulp of 0 or +-1 are made exact: alpha = pi/2 is not a double,
    and cos(pi/2) = 6.1e-17 would otherwise keep terms that are zero in the robot's geometry
    alive in the generated kernels (:mod:`varigain.jit`).
    """
    n = placements.shape[0]
    rot = np.array(placements[:, :, :3], dtype=float).reshape(n, 9)
    for exact in (0.0, 1.0, -1.0):
        rot[np.abs(rot - exact) <= 4 * np.finfo(float).eps] = exact
    kind = np.zeros(n) if prismatic is None else np.asarray(prismatic, dtype=float)
    return np.ascontiguousarray(np.column_stack([rot, placements[:, :, 3], kind]))


@njit(cache=True, inline="always")
def _cr(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _dt(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True, inline="always")
def _sc(s, a):
    return (s * a[0], s * a[1], s * a[2])


@njit(cache=True, inline="always")
def _rv(R, v):
    return (
        R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
        R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
        R[6] * v[0] + R[7] * v[1] + R[8] * v[2],
    )


@njit(cache=True, inline="always")
def _sv(S6, v):
    """Symmetric matrix stored as (xx, yy, zz, xy, yz, xz) times v."""
    return (
        S6[0] * v[0] + S6[3] * v[1] + S6[5] * v[2],
        S6[3] * v[0] + S6[1] * v[1] + S6[4] * v[2],
        S6[5] * v[0] + S6[4] * v[1] + S6[2] * v[2],
    )


@njit(cache=True, inline="always")
def _place(joints, i, R):
    """Joint i's frame from body i-1's rotation R: (rotation R P_R, offset R p of its origin)."""
    P = joints[i]
    Rn = (
        R[0] * P[0] + R[1] * P[3] + R[2] * P[6],
        R[0] * P[1] + R[1] * P[4] + R[2] * P[7],
        R[0] * P[2] + R[1] * P[5] + R[2] * P[8],
        R[3] * P[0] + R[4] * P[3] + R[5] * P[6],
        R[3] * P[1] + R[4] * P[4] + R[5] * P[7],
        R[3] * P[2] + R[4] * P[5] + R[5] * P[8],
        R[6] * P[0] + R[7] * P[3] + R[8] * P[6],
        R[6] * P[1] + R[7] * P[4] + R[8] * P[7],
        R[6] * P[2] + R[7] * P[5] + R[8] * P[8],
    )
    return Rn, _rv(R, (P[9], P[10], P[11]))


@njit(cache=True, inline="always")
def _turn(R, qi):
    """R Rz(q_i): the joint's frame turned by its angle (its z axis and origin stay)."""
    s, c = sincos(qi)
    return (
        c * R[0] + s * R[1], c * R[1] - s * R[0], R[2],
        c * R[3] + s * R[4], c * R[4] - s * R[3], R[5],
        c * R[6] + s * R[7], c * R[7] - s * R[6], R[8],
    )  # fmt: skip


@njit(cache=True)
def frames(joints, q, R, o):
    """Fill body rotations ``R[i]`` (n, 3, 3) and origins ``o[i]`` (n, 3), base frame.

    A revolute joint i turns about ``R[i][:, 2]`` through ``o[i]``, a prismatic one slides
    body i's origin ``o[i]`` along it. ``joints`` is the (n, 13) array of :func:`kernel_joints`.
    """
    Rt = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    ot = (0.0, 0.0, 0.0)
    for i in range(q.shape[0]):
        Rt, r = _place(joints, i, Rt)
        ot = _add(ot, r)
        if joints[i, 12] == 0.0:
            Rt = _turn(Rt, q[i])
        else:
            ot = _add(ot, _sc(q[i], (Rt[2], Rt[5], Rt[8])))
        for a in range(3):
            o[i, a] = ot[a]
            for b in range(3):
                R[i, a, b] = Rt[3 * a + b]


@njit(cache=True)
def chain_terms(chain, task, q, qd, ws, out):
    """All terms the controller and the plant need, from one pass over the chain.

    A forward pass carries the frame, the angular velocity and the accelerations (with
    qdd = 0) of each body in registers and stores per body what the backward pass needs: the
    joint's motion in Pluecker coordinates about the base origin (w_i, u_i) (a revolute joint
    about the axis z_i through o_i: (z_i, o_i x z_i); a prismatic one along z_i: (0, z_i)),
    COM c_i, inertial force F_i, moment N_i and world inertia I_i. The backward pass
    accumulates the links' wrenches (Coriolis and gravity torques in O(n): joint j's share of
    a wrench (N about the origin, F) is w_j . N + u_j . F) and composite bodies for the
    inertia matrix, in O(n^2): with C_j the links j..n (mass m_j, first moment
    h_j = sum m_k c_k, inertia I_j about the base origin), C_j moving at unit rate with joint j
    has the linear momentum ``h = w_j x h_j + m_j u_j`` and the angular momentum about the
    origin ``L = I_j w_j + h_j x u_j``, and ``M_ij = w_i . L + u_i . h`` for i <= j
    (Featherstone's composite-rigid-body algorithm in base coordinates: 11 operations per
    entry, no division).

    Args:
        chain: the chain data, :class:`varigain.bundles.ChainData` (joints, mass, com,
            inertia, armature, gravity, tool as in the module doc; ``joints`` as made by
            :func:`kernel_joints`).
        task: :class:`varigain.bundles.TaskData`; its rows pick the task coordinates.
        q, qd: joint positions [rad] and velocities [rad/s], shape (n,).
        ws: scratch from :func:`workspace`.
        out: :class:`varigain.bundles.ModelTerms`, filled: M (n, n) joint inertia [kg m^2],
            armature included; c (n,) Coriolis and centrifugal torque ``C(q, qd) qd`` [N m];
            g (n,) gravity holding torque [N m]; p (m,) task position [m]; J (m, n) task
            Jacobian [m/rad]; jdqd (m,) ``Jdot qd`` [m/s^2]. A pose task's orientation rows
            (:mod:`varigain.tasks`) have J = R_f^T w_j, jdqd = R_f^T alpha (the tool's
            angular acceleration at qdd = 0) [rad/s^2] and p = 0; R (3, 3) = R_f^T R_tool is
            then filled, and left alone for a position task.
    """
    joints, mass, com, inertia, armature, gravity, tool = chain
    rows = task.rows
    M, c, g, p, J, jdqd = out.M, out.c, out.g, out.p, out.J, out.jdqd
    n = q.shape[0]
    R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    zero = (0.0, 0.0, 0.0)
    o = zero
    w = zero
    al = zero
    ao = zero
    for i in range(n):
        b = i * STRIDE
        # joint i's placement on body i-1, which carries it rigidly
        R, r = _place(joints, i, R)
        o = _add(o, r)
        ao = _add(ao, _add(_cr(al, r), _cr(w, _cr(w, r))))
        z = (R[2], R[5], R[8])
        if joints[i, 12] == 0.0:  # revolute: the motion (z, o x z), the axis's moment
            u = _cr(o, z)
            ws[b] = z[0]
            ws[b + 1] = z[1]
            ws[b + 2] = z[2]
            qz = _sc(qd[i], z)
            al = _add(al, _cr(w, qz))
            w = _add(w, qz)
            R = _turn(R, q[i])
        else:  # prismatic: the motion (0, z); the body slides by d = q z at the rate qd z
            u = z
            ws[b] = 0.0
            ws[b + 1] = 0.0
            ws[b + 2] = 0.0
            d = _sc(q[i], z)
            o = _add(o, d)
            # the slid origin's acceleration at qdd = 0: a rigid offset's, and Coriolis
            ao = _add(_add(ao, _cr(al, d)), _add(_cr(w, _cr(w, d)), _sc(2.0 * qd[i], _cr(w, z))))
        ws[b + 3] = u[0]
        ws[b + 4] = u[1]
        ws[b + 5] = u[2]
        # link i
        rc = _rv(R, (com[i, 0], com[i, 1], com[i, 2]))
        ci = _add(o, rc)
        # world inertia R I R^T (symmetric)
        I00, I01, I02 = inertia[i, 0, 0], inertia[i, 0, 1], inertia[i, 0, 2]
        I11, I12, I22 = inertia[i, 1, 1], inertia[i, 1, 2], inertia[i, 2, 2]
        a00 = R[0] * I00 + R[1] * I01 + R[2] * I02
        a01 = R[0] * I01 + R[1] * I11 + R[2] * I12
        a02 = R[0] * I02 + R[1] * I12 + R[2] * I22
        a10 = R[3] * I00 + R[4] * I01 + R[5] * I02
        a11 = R[3] * I01 + R[4] * I11 + R[5] * I12
        a12 = R[3] * I02 + R[4] * I12 + R[5] * I22
        w00 = a00 * R[0] + a01 * R[1] + a02 * R[2]
        w11 = a10 * R[3] + a11 * R[4] + a12 * R[5]
        Iw = (
            w00,
            w11,
            (I00 + I11 + I22) - w00 - w11,  # a rotation keeps the trace: one row of R I less
            a00 * R[3] + a01 * R[4] + a02 * R[5],
            a10 * R[6] + a11 * R[7] + a12 * R[8],
            a00 * R[6] + a01 * R[7] + a02 * R[8],
        )
        ac = _add(ao, _add(_cr(al, rc), _cr(w, _cr(w, rc))))
        mk = mass[i]
        F = _sc(mk, ac)
        N = _add(_sv(Iw, al), _cr(w, _sv(Iw, w)))
        ws[b + 6] = ci[0]
        ws[b + 7] = ci[1]
        ws[b + 8] = ci[2]
        ws[b + 9] = F[0]
        ws[b + 10] = F[1]
        ws[b + 11] = F[2]
        ws[b + 12] = N[0]
        ws[b + 13] = N[1]
        ws[b + 14] = N[2]
        for s_ in range(6):
            ws[b + 15 + s_] = Iw[s_]
    # end effector
    rt = _rv(R, (tool[0], tool[1], tool[2]))
    pe = _add(o, rt)
    ae = _add(ao, _add(_cr(al, rt), _cr(w, _cr(w, rt))))
    F = task.frame
    for a_ in range(rows.shape[0]):
        r_ = rows[a_]
        if r_ < 3:
            p[a_] = pe[r_]
            jdqd[a_] = ae[r_]
        else:  # orientation: the angular acceleration in the task frame, R_f^T alpha
            k_ = r_ - 3
            p[a_] = 0.0
            jdqd[a_] = F[0, k_] * al[0] + F[1, k_] * al[1] + F[2, k_] * al[2]
    if task.kind == 1:  # a pose: the tool's orientation in the task frame, R_f^T R
        for a_ in range(3):
            for b_ in range(3):
                out.R[a_, b_] = F[0, a_] * R[b_] + F[1, a_] * R[3 + b_] + F[2, a_] * R[6 + b_]
    # backward
    Nc = zero
    Fc = zero
    Gm = zero
    Gf = zero
    hc = zero
    mc = 0.0
    C0 = 0.0
    C1 = 0.0
    C2 = 0.0
    C3 = 0.0
    C4 = 0.0
    C5 = 0.0  # composite inertia about origin
    gv = (gravity[0], gravity[1], gravity[2])
    for j in range(n - 1, -1, -1):
        b = j * STRIDE
        z = (ws[b], ws[b + 1], ws[b + 2])  # w_j, the joint's angular part (0 if it slides)
        cj = (ws[b + 6], ws[b + 7], ws[b + 8])
        Fj = (ws[b + 9], ws[b + 10], ws[b + 11])
        Nj = (ws[b + 12], ws[b + 13], ws[b + 14])
        mk = mass[j]
        Nc = _add(Nc, _add(Nj, _cr(cj, Fj)))
        Fc = _add(Fc, Fj)
        hold = _sc(-mk, gv)
        Gm = _add(Gm, _cr(cj, hold))
        Gf = _add(Gf, hold)
        # joint j's share of the links' wrench about the base origin (moment N, force F)
        uj = (ws[b + 3], ws[b + 4], ws[b + 5])
        c[j] = _dt(z, Nc) + _dt(uj, Fc)
        g[j] = _dt(z, Gm) + _dt(uj, Gf)
        mc += mk
        s = _sc(mk, cj)  # link j's first moment about the base origin
        hc = _add(hc, s)
        x0, x1, x2 = s[0] * cj[0], s[1] * cj[1], s[2] * cj[2]
        # the parallel-axis term m (|c|^2 1 - c c^T), entry by entry
        C0 += ws[b + 15] + (x1 + x2)
        C1 += ws[b + 16] + (x0 + x2)
        C2 += ws[b + 17] + (x0 + x1)
        C3 += ws[b + 18] - s[0] * cj[1]
        C4 += ws[b + 19] - s[1] * cj[2]
        C5 += ws[b + 20] - s[0] * cj[2]
        # the momentum of C_j turning at unit rate about axis j: angular about the base
        # origin L0 = C z_j + h_c x u_j, linear h = z_j x h_c + m_c u_j (h_c = sum m_k c_k)
        L0 = _add(_sv((C0, C1, C2, C3, C4, C5), z), _cr(hc, uj))
        h = _add(_cr(z, hc), _sc(mc, uj))
        for i in range(j + 1):
            bi = i * STRIDE
            zi = (ws[bi], ws[bi + 1], ws[bi + 2])
            ui = (ws[bi + 3], ws[bi + 4], ws[bi + 5])
            val = _dt(zi, L0) + _dt(ui, h)  # M_ij: axis i's share of that momentum
            if i == j:
                val += armature[j]
            M[i, j] = val
            M[j, i] = val
        col = _add(_cr(z, pe), uj)  # the tool point's velocity, w_j x p + u_j
        for a_ in range(rows.shape[0]):
            r_ = rows[a_]
            if r_ < 3:
                J[a_, j] = col[r_]
            else:  # orientation: the joint's angular motion in the task frame, R_f^T w_j
                k_ = r_ - 3
                J[a_, j] = F[0, k_] * z[0] + F[1, k_] * z[1] + F[2, k_] * z[2]


@njit(cache=True, inline="always")
def _row(a, i):
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(cache=True, inline="always")
def _put(a, i, v):
    a[i, 0], a[i, 1], a[i, 2] = v[0], v[1], v[2]


@njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def _mat(M, k):
    """``M[k]`` of a stack M of 3x3 matrices as the row-major 9-tuple :func:`_rv` takes."""
    return (M[k, 0, 0], M[k, 0, 1], M[k, 0, 2], M[k, 1, 0], M[k, 1, 1], M[k, 1, 2],
            M[k, 2, 0], M[k, 2, 1], M[k, 2, 2])  # fmt: skip


@njit(cache=True)
def inertia_derivatives(joints, mass, com, inertia, q):
    """``dM[l] = dM/dq_l`` [kg m^2/rad], shape (n, n, n), from the kinematic Hessian.

    With revolute axes z_i through o_i and joint l turning: ``dz_i/dq_l = z_l x z_i``
    (l < i), ``dp/dq_l = z_l x (p - o_l)`` for a point p it carries (COMs c_k, l <= k, and
    the origins o_i, l < i) and ``dI_k/dq_l = [z_l]x I_k - I_k [z_l]x`` (l <= k); joint l
    sliding moves those points by z_l and turns nothing. Joint i's column of the Jacobian of
    c_k is z_i x (c_k - o_i) (revolute) or z_i (prismatic), its angular column z_i or 0.
    All exact. Written on 3-tuples, without matrix products or ``np.cross``: those compiled
    NumPy's general implementations, 12 s of this kernel's first call (measured on the
    PUMA), for nothing larger than 3 x 3.
    """
    n = q.shape[0]
    R = np.zeros((n, 3, 3))
    o = np.zeros((n, 3))
    frames(joints, q, R, o)
    cw = np.zeros((n, 3))
    Iw = np.zeros((n, 3, 3))  # R_k I_k R_k^T
    for k in range(n):
        _put(cw, k, _add(_row(o, k), _rv(_mat(R, k), _row(com, k))))
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for c in range(3):
                    inner = 0.0
                    for d in range(3):
                        inner += inertia[k, c, d] * R[k, b, d]
                    acc += R[k, a, c] * inner
                Iw[k, a, b] = acc
    z = np.zeros((n, 3))
    om = np.zeros((n, 3))  # the angular columns
    slide = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        zi = (R[i, 0, 2], R[i, 1, 2], R[i, 2, 2])
        _put(z, i, zi)
        slide[i] = joints[i, 12] != 0.0
        if not slide[i]:
            _put(om, i, zi)
    dM = np.zeros((n, n, n))
    Jv = np.zeros((n, 3))  # row i: column i of the COM Jacobian of link k
    dJv = np.zeros((n, 3))
    dz = np.zeros((n, 3))
    dom = np.zeros((n, 3))
    zero = (0.0, 0.0, 0.0)
    for l_ in range(n):
        zl = _row(z, l_)
        turns = not slide[l_]
        for i in range(n):
            d = _cr(zl, _row(z, i)) if turns and l_ < i else zero
            _put(dz, i, d)
            _put(dom, i, zero if slide[i] else d)
        for k in range(n):
            ck = _row(cw, k)
            for i in range(k + 1):  # rows beyond k are not read for link k
                zi = _row(z, i)
                if slide[i]:
                    _put(Jv, i, zi)
                    _put(dJv, i, _row(dz, i))
                    continue
                rk = _sub(ck, _row(o, i))
                _put(Jv, i, _cr(zi, rk))
                if l_ < i:  # joint l moves c_k and o_i alike: rk turns with it, or stays
                    drk = _cr(zl, rk) if turns else zero
                elif l_ <= k:  # it moves c_k only
                    drk = _cr(zl, _sub(ck, _row(o, l_))) if turns else zl
                else:
                    drk = zero
                _put(dJv, i, _add(_cr(_row(dz, i), rk), _cr(zi, drk)))
            moving = turns and l_ <= k
            Ik = _mat(Iw, k)
            for j in range(k + 1):  # what column j needs, once for all its rows i
                omj, Jvj, dJvj = _row(om, j), _row(Jv, j), _row(dJv, j)
                I_omj, I_domj = _rv(Ik, omj), _rv(Ik, _row(dom, j))
                # dI_k om_j = z_l x (I_k om_j) - I_k (z_l x om_j)
                dI_omj = _sub(_cr(zl, I_omj), _rv(Ik, _cr(zl, omj))) if moving else zero
                for i in range(k + 1):
                    val = mass[k] * (_dt(_row(dJv, i), Jvj) + _dt(_row(Jv, i), dJvj))
                    val += _dt(_row(dom, i), I_omj) + _dt(_row(om, i), I_domj)
                    if moving:
                        val += _dt(_row(om, i), dI_omj)
                    dM[l_, i, j] += val
    return dM


@njit(cache=True)
def coriolis_matrix(joints, mass, com, inertia, q, qd):
    """Christoffel-symbol Coriolis matrix ``C(q, qd)`` [N m s/rad], shape (n, n).

    ``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k``, so that ``Mdot - 2C`` is
    skew-symmetric and ``C qd`` equals the Coriolis vector of :func:`chain_terms`.
    """
    n = q.shape[0]
    dM = inertia_derivatives(joints, mass, com, inertia, q)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = acc
    return C


@njit(cache=True, inline="always")
def ldl_solve(A, b, L, x):
    """Solve ``A x = b`` for symmetric positive definite ``A`` (n small) by ``A = L D L^T``.

    ``L`` is (n, n) scratch holding the unit lower factor below the diagonal, ``L_ij d_j``
    above it and ``1 / d_j`` on it. The plant solves this once per Runge-Kutta stage, on the
    critical path of the loop, where latency counts: n divisions and no square roots
    (Cholesky needs n of each). Returns False if a pivot d_j is not positive (``A`` not
    numerically positive definite, or not finite).
    """
    if not ldl_factor(A, L):
        return False
    ldl_back(L, b, x, b.shape[0])
    return True


@njit(cache=True, inline="always")
def ldl_factor(A, L):
    """The factor of :func:`ldl_solve` into ``L``; False if a pivot is not positive."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[k, j]
        if not d > 0.0:
            return False
        r = 1.0 / d
        L[j, j] = r
        for i in range(j + 1, n):
            u = A[i, j]
            for k in range(j):
                u -= L[i, k] * L[k, j]
            L[j, i] = u
            L[i, j] = u * r
    return True


@njit(cache=True, inline="always")
def ldl_back(L, b, x, n):
    """X = A^-1 b from :func:`ldl_factor`'s ``L``, on the first n entries of b and x."""
    for i in range(n):
        z = b[i]
        for k in range(i):
            z -= L[i, k] * x[k]
        x[i] = z
    for i in range(n - 1, -1, -1):
        v = x[i] * L[i, i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v


@njit(cache=True, inline="always")
def spd_solve(A, b, L, x):
    """Solve ``A x = b`` for symmetric positive definite ``A``; False if it is not (or not finite).

    3x3 systems (the plant's joint accelerations of a 3-dof arm, four times per sample on the
    loop's critical path) by cofactors: one division after a few independent products, where
    the LDL^T factorisation chains three. Like :func:`invert` its error is of order cond(A)
    eps. Other sizes by :func:`ldl_solve` (``L`` its scratch).
    """
    if b.shape[0] != 3:
        return ldl_solve(A, b, L, x)
    a00, a01, a02 = A[0, 0], A[0, 1], A[0, 2]
    a11, a12, a22 = A[1, 1], A[1, 2], A[2, 2]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    # Sylvester's criterion on the leading minors; NaN fails every comparison
    if not (a00 > 0.0 and c22 > 0.0 and det > 0.0):
        return False
    r = 1.0 / det
    b0, b1, b2 = b[0], b[1], b[2]
    x[0] = (c00 * b0 + c01 * b1 + c02 * b2) * r
    x[1] = (c01 * b0 + c11 * b1 + c12 * b2) * r
    x[2] = (c02 * b0 + c12 * b1 + c22 * b2) * r
    return True


@njit(cache=True, inline="always")
def _invert3(A, out):
    """Inverse of a 3x3 matrix by cofactors; False when its determinant is 0."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if det == 0.0:
        return False
    r = 1.0 / det
    out[0, 0] = c00 * r
    out[1, 0] = c01 * r
    out[2, 0] = c02 * r
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) * r
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) * r
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) * r
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) * r
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) * r
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) * r
    return True


@njit(cache=True)
def invert(A, W, out):
    """Inverse of the square matrix ``A``; returns the Frobenius condition ``|A|_F |A^-1|_F``.

    3x3 matrices (the task Jacobian of a 3-dof arm, inverted every control sample) by
    cofactors, as Eigen's fixed-size ``inverse()`` does: a short dependency chain, with an
    error of order cond(A) eps like elimination, and the loop stops long before cond_F
    grows large (``Settings.max_condition``). Other sizes by Gauss-Jordan elimination with
    partial pivoting, ``W`` being (n, 2n) scratch. The condition is infinite when ``A`` is
    exactly singular, in which case ``out`` is left unspecified.
    """
    n = A.shape[0]
    if n == 3:
        if not _invert3(A, out):
            return np.inf
        norm_a = 0.0
        norm_i = 0.0
        for i in range(3):
            for j in range(3):
                norm_a += A[i, j] * A[i, j]
                norm_i += out[i, j] * out[i, j]
        return np.sqrt(norm_a * norm_i)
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


#: Slots of :func:`task_inverse_in`'s scratch, each (>= n, >= n): M's factor, X = M^-1 J^T
#: (n, m), J X and its factor (m, m), and J#^T = (J X)^-1 X^T (m, n).
FACTOR, MINV_JT, GRAM, INVERSE_T = range(4)
TASK_INVERSE_SLOTS = 4


@njit(cache=True)
def task_inverse(J, M, out):
    """The dynamically consistent inverse J# = M^-1 J^T (J M^-1 J^T)^-1 of a wide J (m < n).

    The generalised inverse of the operational-space formulation (Khatib, 1987): J J# = I, and
    joint accelerations J# (a - Jdot qd) realise the task acceleration a with the least
    kinetic energy; N = I - J# J projects onto the motions that leave the task alone. ``out``
    is (n, m). Returns ``|J|_F |J#|_F`` (infinite when J M^-1 J^T is singular), the condition
    the loop's guard reads. :func:`task_inverse_in` is the same in caller-given scratch.
    """
    m, n = J.shape
    return task_inverse_in(J, M, out, np.zeros((TASK_INVERSE_SLOTS, n, n)), n, m)


@njit(cache=True, inline="always")
def task_inverse_in(J, M, out, S, n, m):
    """:func:`task_inverse` with its scratch in the slots of ``S`` (FACTOR .. INVERSE_T).

    Inlined where n and m are constants (the loop compiled for a robot), its loops unroll;
    every matrix is a slot of one array, indexed in place, as a view would cost reference
    counting, and the right-hand sides of each solve are eliminated together, so the CPU
    overlaps their chains (measured on the Panda: 1150 ns per call as one out-of-line kernel
    on views, one right-hand side at a time; 430 ns so). M is factored once (LDL^T) for the m
    columns of X, and J X, positive definite for a J of full rank, by LDL^T too; nothing is
    allocated.
    """
    for i in range(n):
        for j in range(i + 1):
            S[FACTOR, i, j] = M[i, j]
    if not ldl_in_place(S, FACTOR, n):
        return np.inf
    for i in range(n):
        for r in range(m):
            S[MINV_JT, i, r] = J[r, i]
    ldl_back_all(S, FACTOR, MINV_JT, n, m)
    for i in range(m):  # J X, lower triangle: the factor reads no more
        for j in range(i + 1):
            v = 0.0
            for k in range(n):
                v += J[i, k] * S[MINV_JT, k, j]
            S[GRAM, i, j] = v
    if not ldl_in_place(S, GRAM, m):
        return np.inf
    for r in range(m):
        for i in range(n):
            S[INVERSE_T, r, i] = S[MINV_JT, i, r]
    ldl_back_all(S, GRAM, INVERSE_T, m, n)
    norm_j, norm_o = 0.0, 0.0
    for r in range(m):
        for i in range(n):
            v = S[INVERSE_T, r, i]
            out[i, r] = v
            norm_o += v * v
            norm_j += J[r, i] * J[r, i]
    return np.sqrt(norm_j * norm_o)


@njit(cache=True, inline="always")
def ldl_in_place(S, s, n):
    """:func:`ldl_factor` of the symmetric matrix in the lower triangle of S[s, :n, :n].

    The factor replaces it, laid out as :func:`ldl_factor`'s ``L``. Right-looking: after
    column j, every entry below is updated by it, the same products in the same order as the
    left-looking :func:`ldl_factor`, but independent of one another. False if a pivot is not
    positive.
    """
    for j in range(n):
        d = S[s, j, j]
        if not d > 0.0:
            return False
        r = 1.0 / d
        S[s, j, j] = r
        for i in range(j + 1, n):
            u = S[s, i, j]
            S[s, j, i] = u
            S[s, i, j] = u * r
        for i in range(j + 1, n):
            lij = S[s, i, j]
            for k in range(j + 1, i + 1):
                S[s, i, k] -= lij * S[s, j, k]
    return True


@njit(cache=True, inline="always")
def ldl_back_all(S, s, t, n, cols):
    """S[t, :n, :cols] <- A^-1 S[t, :n, :cols], A's factor in slot s: all columns at once."""
    for i in range(n):
        for k in range(i):
            lik = S[s, i, k]
            for c in range(cols):
                S[t, i, c] -= lik * S[t, k, c]
    for i in range(n - 1, -1, -1):
        d = S[s, i, i]
        for c in range(cols):
            S[t, i, c] *= d
        for k in range(i + 1, n):
            lki = S[s, k, i]
            for c in range(cols):
                S[t, i, c] -= lki * S[t, k, c]


@njit(cache=True, inline="always")
def matmul(A, B, out):
    """The product A B, written into ``out``."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            v = 0.0
            for k in range(A.shape[1]):
                v += A[i, k] * B[k, j]
            out[i, j] = v
