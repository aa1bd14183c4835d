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

from dataclasses import dataclass
from typing import Any

import numpy as np

from varigain.bundles import ModelTerms
from varigain.design.interval import Dual, Interval, inverse, product
from varigain.models import SerialChain, codegen, kernels


@dataclass(frozen=True)
class Demand:
    """Magnitudes of the torque's parts, per state or per box (k of them).

    Attributes:
        B: (k, n, m) |M J^-1| [kg m], the torque per unit commanded acceleration.
        b: (k, n) |-M J^-1 Jdot qd + C qd + g| [N m], the torque at a = 0 and f_m = 0.
        JT: (k, n) sum_r |J_ri| [m], the torque per newton of contact force on every axis.
        singular: (k,) True where det J may vanish (boxes only).
    """

    B: np.ndarray
    b: np.ndarray
    JT: np.ndarray
    singular: np.ndarray


def sampled(robot: SerialChain, q: np.ndarray, qd: np.ndarray) -> Demand:
    """The demand at each state (q[k], qd[k]), from the compiled model."""
    B, b, JT = [], [], []
    for qk, qdk in zip(q, qd, strict=True):
        t = robot.terms(qk, qdk)
        Bk = t.M @ np.linalg.inv(t.J)
        B.append(np.abs(Bk))
        b.append(np.abs(t.c + t.g - Bk @ t.jdqd))
        JT.append(np.abs(t.J).sum(axis=0))
    return Demand(np.array(B), np.array(b), np.array(JT), np.zeros(len(q), dtype=bool))


def _run_twin(robot: SerialChain, q: np.ndarray, qd: np.ndarray) -> ModelTerms:
    n, m = robot.dof, len(robot.task_axes)
    out = ModelTerms(*(np.empty(shape, dtype=object) for shape in
                       ((n, n), n, n, m, (m, n), m)))  # fmt: skip
    ws = np.empty(kernels.STRIDE * n, dtype=object)
    codegen.chain_terms_twin()(robot.kernel_data(), robot.task.data(), q, qd, ws, out)
    return out


def _patterns(n: int) -> list[np.ndarray]:
    """The point velocities the kernel runs at: 0, e_a, and e_a + e_c for a < c."""
    eye = np.eye(n)
    pairs = [eye[a] + eye[c] for a in range(n) for c in range(a + 1, n)]
    return [np.zeros(n), *eye, *pairs]


def _tight(over: Any, centre: Interval, radius: np.ndarray) -> Interval:
    """An output over a box: its plain enclosure cut by the mean-value form f(c) ± sum |f'| r."""
    spread = np.zeros_like(radius[:, 0])
    for j, g in enumerate(over.grad):
        if g is not None:
            spread = spread + g.magnitude() * radius[:, j]
    spread = np.nextafter(spread, np.inf)
    lo = np.maximum(over.value.lo, np.nextafter(centre.lo - spread, -np.inf))
    hi = np.minimum(over.value.hi, np.nextafter(centre.hi + spread, np.inf))
    return Interval(lo, hi)


def _outputs(robot: SerialChain, boxes: np.ndarray) -> list[ModelTerms]:
    """The kernel's outputs over each box, one ModelTerms of Intervals per velocity pattern.

    Each is the kernel's code on intervals with derivatives over the box
    (:class:`.interval.Dual`) and on the box's centre, cut by the mean-value form: its excess
    shrinks with the square of the box, the plain enclosure's only with the box.
    """
    n, k = robot.dof, len(boxes)
    centre, radius = boxes.mean(axis=2), 0.5 * (boxes[:, :, 1] - boxes[:, :, 0])
    qb = np.empty(n, dtype=object)
    qc = np.empty(n, dtype=object)
    for j in range(n):
        seed = tuple(Interval(np.ones(k)) if a == j else None for a in range(n))
        qb[j] = Dual(Interval(boxes[:, j, 0], boxes[:, j, 1]), seed)
        qc[j] = Interval(centre[:, j])
    out = []
    for v in _patterns(n):
        qd = np.empty(n, dtype=object)
        for j in range(n):
            qd[j] = Interval(np.full(k, v[j]))
        over, at_c = _run_twin(robot, qb, qd), _run_twin(robot, qc, qd)
        fields = []
        for a, c in zip(over, at_c, strict=True):
            t = np.empty(a.shape, dtype=object)
            for idx in np.ndindex(a.shape):
                t[idx] = _tight(a[idx], Interval._of(c[idx]), radius)
            fields.append(t)
        out.append(ModelTerms(*fields))
    return out


def _inverse(J: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """An enclosure of J^-1 over each box, preconditioned at the midpoint, and where it fails.

    With C = mid(J)^-1 and E = I - C J (small on a small box), J^-1 = (I - E)^-1 C
    = C + E C + E^2 (I - E)^-1 C, whose last term is at most rho^2 / (1 - rho) max_l |C_lj|
    per entry (rho = ||E||_inf < 1). Far tighter than the adjugate over det, whose
    enclosures lose the cancellations of J's entries, except near a singularity, where the
    adjugate's is kept where tighter. A box is flagged where neither excludes a singularity
    (rho >= 1 and det J's enclosure holds 0): it may hold one, or is too wide to tell.
    """
    m = J.shape[0]
    mid = np.array([[0.5 * (J[r, c].lo + J[r, c].hi) for c in range(m)] for r in range(m)])
    mid = np.moveaxis(np.broadcast_to(mid, (m, m, k)), 2, 0)  # (k, m, m)
    ok = np.abs(np.linalg.det(mid)) > 1e-12 * np.abs(mid).max(axis=(1, 2)) ** m
    C = np.linalg.inv(np.where(ok[:, None, None], mid, np.eye(m)))
    E = np.empty((m, m), dtype=object)
    for r in range(m):
        for c in range(m):
            acc = Interval(np.full(k, 1.0 if r == c else 0.0))
            for l_ in range(m):
                acc = acc - J[l_, c] * C[:, r, l_]
            E[r, c] = acc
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
    # near a singularity rho nears 1 and the tail grows: the adjugate's enclosure, also
    # rigorous, is then the tighter, so keep what both allow
    adj, det = inverse(J)
    for r in range(m):
        for c in range(m):
            a, p = inv[r, c], adj[r, c]
            inv[r, c] = Interval(np.maximum(a.lo, p.lo), np.minimum(a.hi, p.hi))
    return inv, ~good & det.contains_zero()


def enclosed(robot: SerialChain, boxes: np.ndarray, qd_max: np.ndarray) -> Demand:
    """Bounds on the demand over each box of joint positions (k, n, 2), for |qd| <= qd_max (k, n).

    The kernel's outputs over the box (:func:`_outputs`), J^-1 preconditioned
    (:func:`_inverse`), B = M J^-1 in interval arithmetic. The velocity terms are quadratic
    forms, C qd = qd^T G_i qd per joint and Jdot qd = qd^T L_r qd per task row, so the
    torque's velocity part is qd^T W_i qd with W_i = G_i - sum_r B_ir L_r; its entries come
    from the kernel at the point velocities e_a and e_a + e_c (polarisation), and
    |b_i| <= |g_i| + sum_{a <= c} |W_i,ac| qd_max,a qd_max,c. The velocities stay points in
    the kernel (an interval velocity would not shrink with the boxes: the bisection is over
    positions only).
    """
    n, m, k = robot.dof, len(robot.task_axes), len(boxes)
    outs = _outputs(robot, boxes)
    rest = outs[0]
    Jinv, singular = _inverse(rest.J, k)
    Bi = product(rest.M, Jinv)
    B = np.zeros((k, n, m))
    b = np.zeros((k, n))
    JT = np.zeros((k, n))
    for i in range(n):
        for r in range(m):
            B[:, i, r] = Bi[i, r].magnitude()
            JT[:, i] += rest.J[r, i].magnitude()
        b[:, i] = rest.g[i].magnitude()

    def w(t: ModelTerms, i: int) -> Interval:
        acc = t.c[i]
        for r in range(m):
            acc = acc - Bi[i, r] * t.jdqd[r]
        return acc

    single = outs[1 : 1 + n]
    pairs = iter(outs[1 + n :])
    for a in range(n):
        for i in range(n):  # W_i,aa
            b[:, i] += w(single[a], i).magnitude() * qd_max[:, a] ** 2
        for c in range(a + 1, n):
            both = next(pairs)
            for i in range(n):  # 2 W_i,ac = w(e_a + e_c) - w(e_a) - w(e_c)
                two_w = w(both, i) - w(single[a], i) - w(single[c], i)
                b[:, i] += two_w.magnitude() * qd_max[:, a] * qd_max[:, c]
    return Demand(B, b, JT, singular | ~np.isfinite(B).all(axis=(1, 2)))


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
    r = room(d, force, allowance, drives, qd_max) - d.B @ offset
    per_unit = d.B @ ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r < 0, -np.inf, np.where(per_unit > 0, r / per_unit, np.inf))


def room(d: Demand, force: float, allowance: np.ndarray, drives: Drives,
         qd_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """(k, n) the torque [N m] left for the commanded acceleration within each joint's budget."""
    return drives.current_budget(qd_max) * drives.gkm - d.b - force * d.JT - allowance
