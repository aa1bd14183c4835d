"""The control law of Fig. 1: impedance outer loop, eq. (6) acceleration, eq. (4) inner loop.

Per control sample, from the measured joint state (q, qd) and contact force f_m:

    x = FK(q), xd = J qd                                      (task coordinates, velocity)
    x_a, xd_a, xdd_a from the impedance filter, eq. (5)
    x_o = x_d - x_a  (and its derivatives)                    (modified reference)
    e = x_o - x, ed = xd_o - xd                               (x tilde and its rate)
    a = xdd_o + K_v(e, ed) ed + K_p(e) e                      eq. (6)
    tau = M J^-1 (a - Jdot qd) + C qd + g + J^T f_m           eq. (4) in joint form

The joint form equals J^T (H* a + C* xd + g* + f_m) without forming H*. For a pose task the
orientation rows' x, x_o and e are rotation vectors and their rates angular velocities
(:mod:`varigain.models.task`); the gains act on them per axis as on positions. The controller
has no friction term: friction is the paper's unmodelled dynamics. For an arm with more joints
than task rows (n > m) J^-1 becomes the dynamically consistent inverse J# = M^-1 J^T (J M^-1
J^T)^-1 (:func:`varigain.models.kernels.task_inverse`), and J's null space holds a posture with
saturating joint gains of its own (:mod:`varigain.control.posture`); the square case is the
paper's law unchanged. Near a singularity either inverse becomes a damped one
(:mod:`varigain.control.singular`).
"""

from __future__ import annotations

from numba import njit

from varigain.control import gains as gains_kernels
from varigain.control import singular
from varigain.control.impedance import clip_acceleration, impedance_output
from varigain.models import kernels
from varigain.models.task import task_error

#: Rows of the Cartesian record filled by :func:`control_sample`.
X, XDOT, XO, XDO, XDDO, E, ED, KP, KV, XA, XDA, XDDA, ACC, FS = range(14)
CART_ROWS = 14


@njit(cache=True, inline="always")
def control_sample(law, imp_state, q, qd, f, ref, terms, work):
    """One evaluation of the control law; fills ``work.cart`` and ``work.tau``.

    Args:
        law: :class:`varigain.bundles.LawData`: the gains, the impedance filter's output map,
            the feedforward flag and the task's kind (the model terms come in ``terms``).
        imp_state: the impedance filter's state (x_a, xd_a), (2m,).
        q, qd: measured joint position [rad] and velocity [rad/s], (n,).
        f: measured contact force f_m [N], (m,).
        ref: (3, m) desired trajectory rows x_d [m], xd_d [m/s], xdd_d [m/s^2].
        terms: :class:`varigain.bundles.ModelTerms` at the measured state.
        work: :class:`varigain.bundles.LawWork`: scratch (lu, Jinv, y) and outputs (cart:
            rows X .. FS of the task-space quantities, (CART_ROWS, m), FS the force the law
            read; tau: the commanded
            joint torque [N m], (n,)).

    Returns:
        The Frobenius condition number of J (infinite when J is singular).
    """
    M, c, g, p, J, jdqd = terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd
    lu, Jinv, y, cart, tau = work
    n = qd.shape[0]
    m = p.shape[0]
    for i in range(m):
        cart[X, i] = p[i]
        cart[FS, i] = f[i]
    impedance_output(law.impedance, imp_state, f, law.force_target, cart[XA], cart[XDA],
                     cart[XDDA])  # fmt: skip
    if law.accel_bound.shape[0] > 0:
        clip_acceleration(law.accel_bound, cart[XDDA])
    for i in range(m):
        v = 0.0
        for j in range(n):
            v += J[i, j] * qd[j]
        cart[XDOT, i] = v
        cart[XO, i] = ref[0, i] - cart[XA, i]
        cart[XDO, i] = ref[1, i] - cart[XDA, i]
        cart[XDDO, i] = ref[2, i] - cart[XDDA, i]
        cart[ED, i] = cart[XDO, i] - v
    task_error(law.task_kind, terms.R, cart[XO], cart[XA], cart[X], cart[E])
    gains_kernels.gain_diagonals(law.gain_kind, law.shape, law.gains, cart[E], cart[ED],
                                 cart[KP], cart[KV])  # fmt: skip
    for i in range(m):
        cart[ACC, i] = cart[XDDO, i] + cart[KV, i] * cart[ED, i] + cart[KP, i] * cart[E, i]
    if n == m:
        cond = kernels.invert(J, lu, Jinv)
        lam2 = singular.damping_squared(J, cond)
        if lam2 > 0.0:  # near a singularity: the damped inverse (control.singular)
            singular.damped_inverse(J, M, False, lam2, Jinv)
        for j in range(n):
            # the joint acceleration the law asks for: J^-1 (a - Jdot qd)
            v = 0.0
            for r in range(m):
                v += Jinv[j, r] * (cart[ACC, r] - jdqd[r])
            y[j] = v
    else:  # a redundant arm, in a kernel of its own: inlined, it would cost every loop's compile
        cond = redundant_acceleration(law, terms, cart[ACC], q, qd, work)
    feedforward = law.feedforward
    for i in range(n):
        acc = c[i] + g[i]
        for j in range(n):
            acc += M[i, j] * y[j]
        if feedforward:
            for r in range(m):
                acc += J[r, i] * f[r]
        tau[i] = acc
    return cond


@njit(cache=True)
def work_columns(n, m):
    """Columns of the law's (n, .) scratch ``LawWork.lu``.

    The elimination's 2n, or for a redundant arm what :func:`redundant_acceleration` keeps
    there: n + 3m + 2 for the task's inverse, then 7 joint vectors.
    """
    return max(2 * n, n + 3 * m + 9) if n > m else 2 * n


@njit(cache=True)
def redundant_acceleration(law, terms, a, q, qd, work):
    """The joint acceleration for n > m: y = J# (a - Jdot qd) + (I - J# J) qdd_n.

    J# is the dynamically consistent inverse (into ``work.Jinv``); qdd_n is the posture's
    saturating PD (:func:`posture_acceleration`), which the projection keeps out of the task
    (J (I - J# J) = 0). Near a singularity the task's inverse is damped
    (:mod:`varigain.control.singular`), but the projection keeps the exact J#: a damped one
    is no right inverse (J J# != I), and its projection would let the posture into the task.
    Everything lives in ``work``'s arrays (:func:`work_columns`): nothing is allocated.
    Returns the condition of :func:`kernels.task_inverse`.
    """
    J, jdqd = terms.J, terms.jdqd
    W, Jinv, y = work.lu, work.Jinv, work.y
    n, m = qd.shape[0], a.shape[0]
    cond = kernels.task_inverse_in(J, terms.M, Jinv, W)
    c0 = n + 3 * m + 2
    z, Jz = W[:, c0], W[:m, c0 + 1]
    posture_acceleration(law.shape, law.posture, q, qd, z, W[:, c0 + 2 : c0 + 7])
    for r in range(m):
        v = 0.0
        for k in range(n):
            v += J[r, k] * z[k]
        Jz[r] = v
    for j in range(n):  # the projected posture, z - J# (J z)
        v = z[j]
        for r in range(m):
            v -= Jinv[j, r] * Jz[r]
        y[j] = v
    lam2 = singular.damping_squared(J, cond)
    if lam2 > 0.0:
        singular.damped_inverse(J, terms.M, True, lam2, Jinv)
    for j in range(n):
        v = y[j]
        for r in range(m):
            v += Jinv[j, r] * (a[r] - jdqd[r])
        y[j] = v
    return cond


@njit(cache=True)
def posture_acceleration(shape, posture, q, qd, out, scratch):
    """qdd_n = K_p,n(e) e + K_v,n(e, -qd) (-qd), e = q_n - q [rad/s^2] (control.posture).

    ``scratch`` is (n, >= 4): the columns hold e, -qd and the two gains.
    """
    n = q.shape[0]
    e, ed, kp, kv = scratch[:, 0], scratch[:, 1], scratch[:, 2], scratch[:, 3]
    for i in range(n):
        e[i] = posture[3, i] - q[i]
        ed[i] = -qd[i]
    gains_kernels.gain_diagonals(gains_kernels.SATURATING, shape, posture, e, ed, kp, kv)
    for i in range(n):
        out[i] = kp[i] * e[i] + kv[i] * ed[i]
