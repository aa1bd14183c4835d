"""What the drives must supply over the region: sampled at states, and enclosed over boxes.

The law's torque (eq. 4, joint form) is tau = M J^-1 (a - Jdot qd) + C qd + g + J^T f_m, that
is tau = B a + b with B = M J^-1 and b = -B Jdot qd + C qd + g + J^T f_m. For every commanded
acceleration in the box |a_j| <= a_max,j and every contact force with |f_m,r| <= F, joint i
needs at most

    |tau_i| <= sum_j |B_ij| a_max,j + |-B Jdot qd + C qd + g|_i + F sum_r |J_ri| + allowance_i,

the current |tau_i| / (|G_i| Km_i) and the voltage R_i i + Km_i |G_i| |qd_i| (docs/modelling.md
§9). :func:`sampled` evaluates these terms at states with the compiled model; :func:`enclosed`
bounds them over whole boxes of joint positions, with every joint velocity of the region, by
running the model kernel's own code on intervals (:mod:`.interval`): the magnitudes it returns
hold for every state of a box, which is what makes the design a certificate.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numba import njit

from varigain.bundles import ModelTerms
from varigain.design.interval import Dual, Interval, MeanValue, inverse, product
from varigain.dynamics import kernels
from varigain.jit.trace import chain_terms_twin
from varigain.robots import SerialChain


@dataclass(frozen=True)
class Demand:
    """Magnitudes of the torque's parts, per state or per box (k of them).

    Attributes:
        B: (k, n, m) |M J^-1| [kg m], the torque per unit commanded acceleration.
        b: (k, n) |-M J^-1 Jdot qd + C qd + g| [N m], the torque at a = 0 and f_m = 0.
        JT: (k, n) sum_r |J_ri| [m], the torque per newton of contact force on every axis.
        singular: (k,) True where det J may vanish (boxes only).
        position: (k, m, 2) the task position's enclosure [m] (a point for a state).
        spread: (k, n) how wide the torque's enclosure is for each joint's half-width
            [N m] (boxes only): the joint to split is the one that spreads it most.
    """

    B: np.ndarray
    b: np.ndarray
    JT: np.ndarray
    singular: np.ndarray
    position: np.ndarray
    spread: np.ndarray


def sampled(robot: SerialChain, q: np.ndarray, qd: np.ndarray) -> Demand:
    """The demand at each state (q[k], qd[k]), from the compiled model.

    All states in one compiled call and the products over the stack: the same kernel and
    the same LAPACK inverse as one state at a time, which took 2.4 s for the 23,416 states of
    the paper's design plan, 10 us a state in Python's overhead alone.
    """
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    k, n, m = len(q), robot.dof, len(robot.workspace_axes)
    t = ModelTerms(np.zeros((k, n, n)), np.zeros((k, n)), np.zeros((k, n)), np.zeros((k, m)),
                   np.zeros((k, m, n)), np.zeros((k, m)), np.eye(3), np.zeros((0, 0)))  # fmt: skip
    if k:
        _terms_at(robot.kernel_data(), robot.tool_point(), np.ascontiguousarray(q),
                  np.ascontiguousarray(qd), t)  # fmt: skip
    Bk = t.M @ np.linalg.inv(t.J)
    return Demand(
        np.abs(Bk),
        np.abs(t.c + t.g - (Bk @ t.jdqd[:, :, None])[:, :, 0]),
        np.abs(t.J).sum(axis=1),
        np.zeros(k, dtype=bool),
        np.stack([t.p, t.p], axis=2),
        np.zeros((k, n)),
    )


@njit(cache=True)
def _terms_at(chain, rows, q, qd, stack):
    """:func:`kernels.chain_terms` at each state (q[k], qd[k]) into row k of ``stack``.

    ``stack``: a ModelTerms whose arrays have a leading axis of states (R and G shared).
    """
    ws = kernels.workspace(q.shape[1])
    for k in range(q.shape[0]):
        out = ModelTerms(stack.M[k], stack.c[k], stack.g[k], stack.p[k], stack.J[k],
                         stack.jdqd[k], stack.R, stack.G)  # fmt: skip
        kernels.chain_terms(chain, rows, q[k], qd[k], ws, out)


def _run_twin(robot: SerialChain, q: np.ndarray, qd: np.ndarray) -> ModelTerms:
    n, m = robot.dof, len(robot.workspace_axes)
    out = ModelTerms(*(np.empty(shape, dtype=object) for shape in
                       ((n, n), n, n, m, (m, n), m, (3, 3), (0, 0))))  # fmt: skip
    ws = np.empty(kernels.STRIDE * n, dtype=object)
    chain_terms_twin()(robot.kernel_data(), robot.tool_point(), q, qd, ws, out)
    return out


def _patterns(n: int) -> list[np.ndarray]:
    """The point velocities the kernel runs at: 0, e_a, and e_a + e_c for a < c."""
    eye = np.eye(n)
    pairs = [eye[a] + eye[c] for a in range(n) for c in range(a + 1, n)]
    return [np.zeros(n), *eye, *pairs]


def _outputs(robot: SerialChain, boxes: np.ndarray) -> list[ModelTerms]:
    """The kernel's outputs over each box, one ModelTerms of MeanValue per velocity pattern.

    Each is the kernel's code on intervals with derivatives over the box
    (:class:`.interval.Dual`) and on the box's centre (:class:`.interval.MeanValue`). Every
    pattern runs in one pass of each: the boxes repeated once per pattern along the arrays'
    axis. The arithmetic is element-wise, so each box's bounds are the same bits as a pass per
    pattern gives, and Python's overhead per operation, most of the cost on a few hundred
    boxes, is paid once instead of 1 + n (n + 1) / 2 times (measured on the paper's design:
    its certificate 10.3 s -> 8.3 s, before the rounding steps of :func:`.interval.next_down`).
    """
    n, k = robot.dof, len(boxes)
    patterns = np.array(_patterns(n))
    reps = len(patterns)
    centre, radius = boxes.mean(axis=2), 0.5 * (boxes[:, :, 1] - boxes[:, :, 0])
    qb = np.empty(n, dtype=object)
    qc = np.empty(n, dtype=object)
    qd = np.empty(n, dtype=object)
    for j in range(n):
        seed = tuple(Interval(np.ones(k * reps)) if a == j else None for a in range(n))
        qb[j] = Dual(Interval(np.tile(boxes[:, j, 0], reps), np.tile(boxes[:, j, 1], reps)),
                     seed)  # fmt: skip
        qc[j] = Interval(np.tile(centre[:, j], reps))
        qd[j] = Interval(np.repeat(patterns[:, j], k))
    over, at_c = _run_twin(robot, qb, qd), _run_twin(robot, qc, qd)
    out = []
    for p in range(reps):
        part = slice(p * k, (p + 1) * k)
        fields = []
        for key, a, c in zip(ModelTerms._fields, over, at_c, strict=True):
            if key in ("R", "G"):  # a pose's orientation (not covered), an arm's empty G
                fields.append(a)
                continue
            t = np.empty(a.shape, dtype=object)
            for idx in np.ndindex(a.shape):
                t[idx] = MeanValue.of(_part(a[idx], part), _part(c[idx], part), radius)
            fields.append(t)
        out.append(ModelTerms(*fields))
    return out


def _part(x: Any, part: slice) -> Any:
    """The boxes ``part`` of a pass's value (an Interval, a Dual; a constant as it is)."""
    if isinstance(x, Dual):
        return Dual(_part(x.value, part), tuple(None if g is None else _part(g, part)
                                                for g in x.grad))  # fmt: skip
    if isinstance(x, Interval) and np.ndim(x.lo):
        return Interval(x.lo[part], None if x.hi is x.lo else x.hi[part])  # a point stays one
    return x


def _neumann(E: np.ndarray, C: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(I - E)^-1 C enclosed entry by entry, and where it holds (rho = ||E||_inf < 1).

    (I - E)^-1 C = C + E C + E^2 (I - E)^-1 C, whose last term is at most
    rho^2 / (1 - rho) max_l |C_lj| per entry.
    """
    m, k = C.shape[1], C.shape[0]
    rho = np.zeros(k)
    for r in range(m):
        rho = np.maximum(rho, np.nextafter(sum(E[r, c].magnitude() for c in range(m)), np.inf))
    good = ok & (rho < 1.0)
    tail = np.where(good, rho * rho / np.where(good, 1.0 - rho, 1.0), np.inf)
    tail = np.nextafter(tail, np.inf)
    inv = np.empty((m, m), dtype=object)
    for r in range(m):
        for c in range(m):
            acc = Interval(C[:, r, c])
            for l_ in range(m):
                acc = acc + E[r, l_] * C[:, l_, c]
            bound = np.nextafter(tail * np.abs(C[:, :, c]).max(axis=1), np.inf)
            inv[r, c] = acc + Interval(-bound, bound)
    return inv, good


def _inverse(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J^-1 over each box in mean-value form, and where a singularity is not excluded.

    Preconditioned at the centre: with C = J(c)^-1 and E = I - C J (small on a small box, and
    carried in mean-value form, so that its spread is sum_j |C dJ/dq_j| r_j rather than
    |C| times J's), J^-1 = (I - E)^-1 C (:func:`_neumann`); at the centre the same with E's
    value there (rounding only). The derivatives are d(J^-1) = -J^-1 dJ J^-1 over the box. Near
    a singularity rho nears 1 and the tail grows; the adjugate's enclosure, also rigorous, is
    intersected in. A box is flagged where neither excludes a singularity (rho >= 1 and det J's
    enclosure holds 0): it may hold one, or is too wide to tell.
    """
    m = J.shape[0]
    k = J[0, 0].radius.shape[0]
    mid = np.array([[0.5 * (J[r, c].at.lo + J[r, c].at.hi) for c in range(m)] for r in range(m)])
    mid = np.moveaxis(np.broadcast_to(mid, (m, m, k)), 2, 0)  # (k, m, m)
    ok = np.abs(np.linalg.det(mid)) > 1e-12 * np.abs(mid).max(axis=(1, 2)) ** m
    C = np.linalg.inv(np.where(ok[:, None, None], mid, np.eye(m)))
    E = np.empty((m, m), dtype=object)
    for r in range(m):
        for c in range(m):
            acc = 1.0 if r == c else 0.0
            for l_ in range(m):
                acc = acc - J[l_, c] * Interval(C[:, r, l_])
            E[r, c] = acc
    hull, good = _neumann(_entries(E, lambda e: e.hull), C, ok)
    at, _ = _neumann(_entries(E, lambda e: e.at), C, ok)
    detf: MeanValue = J[0, 0] * 0.0  # det J in mean-value form
    for perm, sign in _PERMUTATIONS[m]:
        term = J[0, perm[0]]
        for r in range(1, m):
            term = term * J[r, perm[r]]
        detf = detf + term if sign > 0 else detf - term
    adj, det = inverse(_entries(J, lambda e: e.hull), detf.hull)
    for r in range(m):
        for c in range(m):
            a, p = hull[r, c], adj[r, c]
            hull[r, c] = Interval(np.maximum(a.lo, p.lo), np.minimum(a.hi, p.hi))
    grads = []
    for j in range(len(J[0, 0].grad)):  # d(J^-1)/dq_j = -J^-1 (dJ/dq_j) J^-1 over the box
        dj = _entries(J, partial(_derivative, j=j))
        known = any(e.grad[j] is not None for e in J.flat)
        grads.append(-product(product(hull, dj), hull) if known else None)
    inv = np.empty((m, m), dtype=object)
    radius = J[0, 0].radius
    for r in range(m):
        for c in range(m):
            g = tuple(None if d is None else d[r, c] for d in grads)
            inv[r, c] = MeanValue(hull[r, c], g, at[r, c], radius)
    return inv, ~good & det.contains_zero()


def _derivative(e: MeanValue, j: int) -> Interval:
    g = e.grad[j]
    return Interval(0.0) if g is None else g


def _entries(A: np.ndarray, part: Callable[[Any], Interval]) -> np.ndarray:
    """An object array of one part of each entry of ``A`` (its hull, its centre value, ...)."""
    out = np.empty(A.shape, dtype=object)
    for idx in np.ndindex(A.shape):
        out[idx] = part(A[idx])
    return out


def _permutations(m: int) -> list[tuple[tuple[int, ...], int]]:
    """The permutations of range(m) with their signs (Leibniz's formula for det)."""
    out = []
    for perm in itertools.permutations(range(m)):
        inversions = sum(perm[a] > perm[b] for a in range(m) for b in range(a + 1, m))
        out.append((perm, -1 if inversions % 2 else 1))
    return out


_PERMUTATIONS = {m: _permutations(m) for m in (1, 2, 3)}


def enclosed(robot: SerialChain, boxes: np.ndarray, qd_max: np.ndarray) -> Demand:
    """Bounds on the demand over each box of joint positions (k, n, 2), for |qd| <= qd_max (k, n).

    :func:`_enclosed`; where J^-1 has no finite enclosure its products are infinite or NaN,
    which the result flags (``singular``), so NumPy's warnings about them are expected.
    """
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        return _enclosed(robot, boxes, qd_max)


def _enclosed(robot: SerialChain, boxes: np.ndarray, qd_max: np.ndarray) -> Demand:
    """The enclosures of :func:`enclosed`.

    The kernel's outputs over the box in mean-value form (:func:`_outputs`), J^-1
    preconditioned (:func:`_inverse`), B = M J^-1 in the same form. The velocity terms are
    quadratic forms, C qd = qd^T G_i qd per joint and Jdot qd = qd^T L_r qd per task row, so the
    torque's velocity part is qd^T W_i qd with W_i = G_i - sum_r B_ir L_r; its entries come
    from the kernel at the point velocities e_a and e_a + e_c (polarisation, in mean-value form
    too). Over the velocity box |qd_a| <= v_a, qd^T W_i qd lies within
    [sum_a min(W_aa, 0) v_a^2 - S, sum_a max(W_aa, 0) v_a^2 + S], S = sum_{a<c} |2 W_ac| v_a v_c
    (the diagonal terms have the sign of W_aa), so |b_i| <= the larger end's magnitude with g_i
    added. The velocities stay points in the kernel (an interval velocity would not shrink with
    the boxes: the bisection is over positions only).
    """
    n, m, k = robot.dof, len(robot.workspace_axes), len(boxes)
    outs = _outputs(robot, boxes)
    rest = outs[0]
    Jinv, singular = _inverse(rest.J)
    Bi = product(rest.M, Jinv)
    B = np.zeros((k, n, m))
    JT = np.zeros((k, n))
    spread = np.zeros((k, n))
    for i in range(n):
        for r in range(m):
            B[:, i, r] = Bi[i, r].hull.magnitude()
            JT[:, i] += rest.J[r, i].hull.magnitude()
            spread += _spread(Bi[i, r])
        spread += _spread(rest.g[i])

    def w(t: ModelTerms, i: int) -> MeanValue:
        acc = t.c[i]
        for r in range(m):
            acc = acc - Bi[i, r] * t.jdqd[r]
        return acc

    single = outs[1 : 1 + n]
    pairs = iter(outs[1 + n :])
    hi = [rest.g[i].hull.hi for i in range(n)]
    lo = [rest.g[i].hull.lo for i in range(n)]
    for a in range(n):
        for i in range(n):  # W_i,aa v_a^2: the sign of W_i,aa
            wf = w(single[a], i)
            spread += _spread(wf) * qd_max[:, a : a + 1] ** 2
            waa = wf.hull
            hi[i] = hi[i] + np.maximum(waa.hi, 0.0) * qd_max[:, a] ** 2
            lo[i] = lo[i] + np.minimum(waa.lo, 0.0) * qd_max[:, a] ** 2
        for c in range(a + 1, n):
            both = next(pairs)
            for i in range(n):  # 2 W_i,ac = w(e_a + e_c) - w(e_a) - w(e_c)
                two_w = (w(both, i) - w(single[a], i) - w(single[c], i)).hull
                s = two_w.magnitude() * qd_max[:, a] * qd_max[:, c]
                hi[i], lo[i] = hi[i] + s, lo[i] - s
    b = np.stack([np.maximum(np.abs(h), np.abs(l_)) for h, l_ in zip(hi, lo, strict=True)], 1)
    # the sums above are rounded to nearest: widen them by a relative ulp bound
    b = np.nextafter(b * (1.0 + 8 * n * n * np.finfo(float).eps), np.inf)
    position = np.stack([np.stack([rest.p[r].hull.lo, rest.p[r].hull.hi], axis=1)
                         for r in range(m)], axis=1)  # fmt: skip
    return Demand(
        B,
        b,
        JT,
        singular | ~np.isfinite(B).all(axis=(1, 2)),
        position,
        np.where(np.isnan(spread), np.inf, spread),
    )  # inf: J^-1 not enclosed


def _spread(f: MeanValue) -> np.ndarray:
    """(k, n) |df/dq_j| r_j over each box: what each joint's half-width adds to f's form."""
    out = np.zeros_like(f.radius)
    for j, g in enumerate(f.grad):
        if g is not None:
            out[:, j] = g.magnitude() * f.radius[:, j]
    return out


@dataclass(frozen=True)
class Drives:
    """What the design holds each joint to (limits times the utilisation)."""

    gkm: np.ndarray  # |G| Km [N m/A], joint torque per ampere
    resistance: np.ndarray  # [ohm]
    current: np.ndarray  # u i_max [A]
    voltage: np.ndarray  # u V_max [V]

    @classmethod
    def of(cls, robot: SerialChain, utilisation: float) -> Drives:
        """The robot's drives at ``utilisation`` of their limits."""
        assert robot.drives is not None
        km, res, imax, vmax = robot.drives.as_array()
        return cls(np.abs(robot.gear) * km, res, utilisation * imax, utilisation * vmax)

    def current_budget(self, qd_max: np.ndarray) -> np.ndarray:
        """The current [A] each joint may draw: its limit, or less where the voltage binds.

        V = R i + Km |G| |qd| <= u V_max gives i <= (u V_max - Km |G| qd_max) / R.
        """
        return np.minimum(self.current, (self.voltage - self.gkm * qd_max) / self.resistance)


def currents(d: Demand, a_max: np.ndarray, force: float, allowance: np.ndarray,
             gkm: np.ndarray) -> np.ndarray:  # fmt: skip
    """(k, n) worst current [A] per state or box at the commanded-acceleration box a_max."""
    torque = d.B @ a_max + d.b + force * d.JT + allowance
    return torque / gkm


def scale_limits(
    d: Demand,
    direction: tuple[np.ndarray, np.ndarray],
    force: float,
    allowance: np.ndarray,
    drives: Drives,
    qd_max: np.ndarray,
) -> np.ndarray:
    """(k, n) the largest s with a_max = a0 + s r that each state or box allows each joint.

    ``direction`` is (a0, r) [m/s^2, -]: the design's offset and its ratio between the axes.

    ``qd_max`` (k, n) bounds the joint speeds there. -inf where the joint cannot even hold the
    rest of the demand (gravity, velocity terms, contact force) within its budget:
    :func:`room` says by how much.
    """
    offset, ratio = direction
    with np.errstate(divide="ignore", invalid="ignore"):  # B infinite where J^-1 unbounded
        r = room(d, force, allowance, drives, qd_max) - d.B @ offset
        per_unit = d.B @ ratio
        s = np.where(r < 0, -np.inf, np.where(per_unit > 0, r / per_unit, np.inf))
    return np.where(np.isnan(s), -np.inf, s)  # unknown: no room


def room(d: Demand, force: float, allowance: np.ndarray, drives: Drives,
         qd_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """(k, n) the torque [N m] left for the commanded acceleration within each joint's budget."""
    return drives.current_budget(qd_max) * drives.gkm - d.b - force * d.JT - allowance
