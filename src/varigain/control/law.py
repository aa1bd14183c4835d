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
(:mod:`varigain.tasks`); the gains act on them per axis as on positions. The controller
has no friction term: friction is the paper's unmodelled dynamics. For an arm with more joints
than task rows (n > m) J^-1 becomes the dynamically consistent inverse J# = M^-1 J^T (J M^-1
J^T)^-1 (:func:`varigain.dynamics.kernels.task_inverse`), and J's null space holds a posture with
saturating joint gains of its own (:mod:`varigain.control.posture`); the square case is the
paper's law unchanged. Near a singularity either inverse becomes a damped one
(:mod:`varigain.control.singular`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varigain.control import gains as gains_kernels
from varigain.control import room, singular
from varigain.control.impedance import clip_acceleration, impedance_output
from varigain.dynamics import kernels
from varigain.tasks.error import task_error

#: Rows of the Cartesian record filled by :func:`control_sample`.
#: XA, XDA and XDDA follow one another (:func:`varigain.control.impedance.impedance_output`).
#: KMAX, ROOM and DHAT are the drives law's (:mod:`varigain.control.room`): the k_max it used,
#: its room w_i s* and its disturbance estimate [m/s^2]; zero for the other laws. LAG: the time
#: its reference governor has taken off the reference's clock [s], on every axis.
X, XDOT, XO, XDO, XDDO, E, ED, KP, KV, XA, XDA, XDDA, ACC, FS, KMAX, ROOM, DHAT, LAG = range(18)
CART_ROWS = 18


#: Slot of the law's scratch ``LawWork.scratch`` after the task inverse's
#: (:data:`kernels.TASK_INVERSE_SLOTS`): rows of joint vectors, the posture's acceleration
#: (POSTURE_ROW), then J times it (TASK_ROW).
VECTORS = kernels.TASK_INVERSE_SLOTS
POSTURE_ROW, TASK_ROW = 0, 1
#: Slot of the drives law's B = M J^-1 (n, m), after the vectors; then a system's G(q)^-1.
B_SLOT = VECTORS + 1
G_SLOT = VECTORS + 2
SCRATCH_SLOTS = VECTORS + 3


@njit(cache=True, inline="always")
def control_sample(law, imp_state, q, qd, f, ref, terms, work):
    """One evaluation of the control law; fills ``work.cart`` and ``work.tau``.

    ``work.Jinv`` holds J's inverse at the measured state on entry (:func:`task_inverse`, which
    the loop calls first, so that a loop compiled for a robot can trace it).

    Args:
        law: :class:`varigain.bundles.LawData`: the gains, the impedance filter's output map,
            the feedforward flag and the task's kind (the model terms come in ``terms``).
        imp_state: the impedance filter's state (x_a, xd_a), (2m,).
        q, qd: measured joint position [rad] and velocity [rad/s], (n,).
        f: measured contact force f_m [N], (m,).
        ref: (3, m) desired trajectory rows x_d [m], xd_d [m/s], xdd_d [m/s^2].
        terms: :class:`varigain.bundles.ModelTerms` at the measured state.
        work: :class:`varigain.bundles.LawWork`: the sizes n and m (constants in a loop
            compiled for a robot, so that every loop here unrolls), scratch (lu, scratch, Jinv,
            y) and outputs (cart: rows X .. FS of the task-space quantities, (CART_ROWS, m), FS
            the force the law read; tau: the commanded joint torque [N m], (n,)) and the
            drives law's state (rule: k_max and its rule's, updated in place; unused by the
            other laws).

    Returns:
        The Frobenius condition number of J (infinite when J is singular).
    """
    M, c, g, p, J, jdqd = terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd
    n, m = work.n, work.m
    Jinv, y, cart, tau = work.Jinv, work.y, work.cart, work.tau
    for i in range(m):
        cart[X, i] = p[i]
        cart[FS, i] = f[i]
    impedance_output(law.impedance, imp_state, f, law.force_target, m, cart, XA)  # XDA, XDDA next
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
    task_error(law.task_kind, terms.R, m, cart, XO, XA, X, E)
    follows = law.follows_drives
    if follows:  # the torque at the feed-forward first: the room is measured around it
        for i in range(m):
            cart[ACC, i] = cart[XDDO, i]
    else:
        _feedback(law.gain_kind, law.shape, law.gains, cart, m)
    norm_j, norm_i = 0.0, 0.0
    for i in range(m):
        for j in range(n):
            norm_j += J[i, j] * J[i, j]
            norm_i += Jinv[j, i] * Jinv[j, i]
    cond = np.sqrt(norm_j * norm_i)
    lam2 = singular.damping_squared(J, cond)
    if n == m:
        if lam2 > 0.0:  # near a singularity: the damped inverse (control.singular)
            # weighted = n != m, False here: a value, not the constant False, which numba
            # would compile a second copy of the kernel for (1 s of every new loop form)
            singular.damped_inverse(J, M, n != m, lam2, Jinv)
        for j in range(n):
            # the joint acceleration the law asks for: J^-1 (a - Jdot qd)
            v = 0.0
            for r in range(m):
                v += Jinv[j, r] * (cart[ACC, r] - jdqd[r])
            y[j] = v
    else:
        redundant_acceleration(law, terms, cart, q, qd, work, lam2)
    feedforward = law.feedforward
    for i in range(n):
        acc = c[i] + g[i]
        for j in range(n):
            acc += M[i, j] * y[j]
        if feedforward:
            for r in range(m):
                acc += J[r, i] * f[r]
        tau[i] = acc
    if follows:
        follow_drives(law, qd, M, terms.G, cart, work)
    return cond


@njit(cache=True, inline="always")
def _feedback(kind, shape, params, cart, m):
    """The gains of eqs. (7)-(10) at the sample's error, and a of eq. (6) into cart[ACC]."""
    for i in range(m):
        kp, kv = gains_kernels.axis_gains(kind, shape, params, i, cart[E, i], cart[ED, i])
        cart[KP, i] = kp
        cart[KV, i] = kv
        cart[ACC, i] = cart[XDDO, i] + kv * cart[ED, i] + kp * cart[E, i]


@njit(cache=True, inline="always")
def follow_drives(law, qd, M, G, cart, work):
    """The drives law (``a_max = "drives"``): k_max from the room the drives leave now.

    On entry ``work.tau`` and ``work.y`` are the torque and joint acceleration at a = xdd_o
    (no feedback), and ``work.Jinv`` the inverse that maps a to y (damped near a singularity,
    J# for n > m): the torque is affine in a with B = M J^-1 (:mod:`varigain.control.room`),
    whatever the task. The feed-forward loses the disturbance estimate d^
    (:func:`room.observe`, zero without an observer); then the room s* of the box around
    xdd_o - d^, k_max,i(t) by :func:`room.follow_room`, the saturating gains with that k_max
    and v_0 = sqrt(k_max / k_p), and the torque moved by B (a - xdd_o + d^). A system with
    an actuation map (``G`` (n, n), not (0, 0)) has its room on u = G^-1 tau
    (:func:`room.mapped_room`); where G is singular the room is -inf and k_max holds.
    """
    n, m = work.n, work.m
    Jinv, tau, state = work.Jinv, work.tau, work.rule
    B = work.scratch[B_SLOT]
    for j in range(n):
        for i in range(m):
            v = 0.0
            for k in range(n):
                v += M[j, k] * Jinv[k, i]
            B[j, i] = v
    axes = law.room_axes
    for i in range(m):  # the feed-forward: xdd_o less the disturbance estimate (0 without)
        cart[DHAT, i] = room.observe(axes, state, law.observer_gain, law.inv_dt, cart[XDOT, i],
                                     i)  # fmt: skip
    _move(work, B, DHAT, -2)  # to the torque at a = xdd_o - d^
    if G.shape[0] == 0:
        s = room.drive_room(B[:, :m], tau, law.room_drives, law.utilisation, qd,
                            axes[room.SHAPE])  # fmt: skip
    else:
        Ginv = work.scratch[G_SLOT]
        if kernels.invert(G, work.lu, Ginv) < np.inf:
            s = room.mapped_room(Ginv, B[:, :m], tau, law.room_drives, law.utilisation, qd,
                                 axes[room.SHAPE])  # fmt: skip
        else:
            s = -np.inf
    for i in range(m):
        cart[ROOM, i] = axes[room.SHAPE, i] * s
        cart[KMAX, i] = room.follow_room(axes, state, s, law.dwell, law.rise, law.rise_budget, i)
        state[room.ROOM_PREV, i] = s
        cart[LAG, i] = state[room.LAG, 0]
    room.advance_clock(state, s, law.governor_rate, law.governor_floor, law.governor_margin,
                       1.0 / law.inv_dt)  # fmt: skip
    _feedback(gains_kernels.SATURATING, law.shape, state, cart, m)
    _move(work, B, ACC, XDDO)  # by the feedback
    for i in range(m):
        cart[ACC, i] -= cart[DHAT, i]
        state[room.A_PREV, i] = cart[ACC, i]


@njit(cache=True, inline="always")
def _move(work, B, row, base):
    """work.y and work.tau moved by a task acceleration: cart[row] - cart[base].

    ``base`` -2: by -cart[row] alone.
    """
    n, m, Jinv, y, tau, cart = work.n, work.m, work.Jinv, work.y, work.tau, work.cart
    for j in range(n):
        v = 0.0
        for r in range(m):
            v += Jinv[j, r] * (cart[row, r] - cart[base, r] if base >= 0 else -cart[row, r])
        y[j] += v
    for i in range(n):
        v = 0.0
        for r in range(m):
            v += B[i, r] * (cart[row, r] - cart[base, r] if base >= 0 else -cart[row, r])
        tau[i] += v


@njit(cache=True, inline="always")
def redundant_acceleration(law, terms, cart, q, qd, work, lam2):
    """The joint acceleration for n > m: y = J# (a - Jdot qd) + (I - J# J) qdd_n, a = cart[ACC].

    J# is the dynamically consistent inverse in ``work.Jinv`` (:func:`task_inverse`); qdd_n is
    the posture's saturating PD (:mod:`varigain.control.posture`: eqs. 7-10 per joint toward
    q_n), which the projection keeps out of the task (J (I - J# J) = 0). Away from
    singularities (``lam2`` = 0) y = qdd_n + J# (a - Jdot qd - J qdd_n). Near one the task's
    inverse is damped (:mod:`varigain.control.singular`, lambda^2 = ``lam2``), but the
    projection keeps the exact J#: a damped one is no right inverse (J J# != I), and its
    projection would let the posture into the task. Its vectors live in ``work.scratch``'s
    VECTORS slot: nothing is allocated. Inlined, so that n and m are the loop's constants.
    """
    J, M, jdqd, posture = terms.J, terms.M, terms.jdqd, law.posture
    S, Jinv, y = work.scratch, work.Jinv, work.y
    n, m = work.n, work.m
    for i in range(n):  # qdd_n, with e = q_n - q and its rate -qd
        e, ed = posture[3, i] - q[i], -qd[i]
        kp, kv = gains_kernels.axis_gains(gains_kernels.SATURATING, law.shape, posture, i, e, ed)
        S[VECTORS, POSTURE_ROW, i] = kp * e + kv * ed
    for r in range(m):
        v = 0.0
        for k in range(n):
            v += J[r, k] * S[VECTORS, POSTURE_ROW, k]
        S[VECTORS, TASK_ROW, r] = v
    if lam2 > 0.0:
        for j in range(n):  # the projected posture with the exact J#, then the damped task
            v = S[VECTORS, POSTURE_ROW, j]
            for r in range(m):
                v -= Jinv[j, r] * S[VECTORS, TASK_ROW, r]
            y[j] = v
        singular.damped_inverse(J, M, n != m, lam2, Jinv)  # True: as the square case's call
        for j in range(n):
            v = y[j]
            for r in range(m):
                v += Jinv[j, r] * (cart[ACC, r] - jdqd[r])
            y[j] = v
        return
    for j in range(n):
        v = S[VECTORS, POSTURE_ROW, j]
        for r in range(m):
            v += Jinv[j, r] * (cart[ACC, r] - jdqd[r] - S[VECTORS, TASK_ROW, r])
        y[j] = v


@njit(cache=True, inline="always")
def task_inverse(terms, work):
    """J's inverse at the model's state into ``work.Jinv``, for :func:`control_sample`.

    J^-1 for a square J (:func:`kernels.invert`); for n > m the dynamically consistent
    inverse J# (:func:`kernels.task_inverse_in`, in ``work.scratch``). Where it does not exist
    (J or J M^-1 J^T singular, M not positive definite) the matrix is infinite, and so is the
    condition number the law computes from it (the loop's guard stops there). The loop
    compiled for a redundant robot replaces this with the same elimination traced for its
    n and m (:func:`varigain.jit.emit.inverse_source`).
    """
    n, m, Jinv = work.n, work.m, work.Jinv
    if n == m:
        ok = kernels.invert(terms.J, work.lu, Jinv) < np.inf
    else:
        ok = kernels.task_inverse_in(terms.J, terms.M, Jinv, work.scratch, n, m) < np.inf
    if not ok:
        singular_inverse(Jinv)


@njit(cache=True, inline="always")
def singular_inverse(Jinv):
    """Mark the task's inverse as not existing: every entry infinite."""
    for i in range(Jinv.shape[0]):
        for j in range(Jinv.shape[1]):
            Jinv[i, j] = np.inf


@njit(cache=True, nogil=True)
def lyapunov_records(gkind, shape, gparams, follows, cart_out, lyap_out, count):
    """V of eq. (15) per recorded sample: 1/2 |ed|^2 + int_0^e mu^T K_p(mu) dmu.

    Run after the loop rather than in it: V feeds nothing back, and its exp and log calls
    would otherwise sit on the loop's critical path. Here, not in the loop's template
    (:mod:`varigain.sim.loop`), so that every loop form and the external plant's loop share
    one compiled copy. The drives law's V uses the sample's k_max (``follows``: the record's
    KMAX row).
    """
    for k in range(count):  # scalar reads: views of the record's rows would cost refcounting
        v = 0.0
        for r in range(cart_out.shape[2]):
            v += 0.5 * cart_out[k, ED, r] ** 2
            e = cart_out[k, E, r]
            if follows:
                kmax = cart_out[k, KMAX, r]
                v += gains_kernels.saturating_potential(shape, gparams[0, r], kmax, e)
            else:
                v += gains_kernels.axis_potential(gkind, shape, gparams, r, e)
        lyap_out[k] = v
