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
from varigain.design.interval import Dual, Interval, inverse, matrix, product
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


def _parts(robot: SerialChain, q: np.ndarray, k: int) -> dict[str, list[Any]]:
    """The demand's parts as numbers of q's type (intervals or duals) for k boxes.

    B_ir = (M J^-1)_ir, g_i, J_ri, det J, and the velocity coefficients: C qd = qd^T G_i qd per
    joint and Jdot qd = qd^T L_r qd per task row are quadratic forms, so the torque's velocity
    part is qd^T W_i qd with W_i = G_i - sum_r B_ir L_r, whose entries come from the kernel
    at the point velocities e_a and e_a + e_c (polarisation): "W" holds (i, a, c, W_i,ac) for
    c >= a, the off-diagonal ones doubled (2 W_i,ac: they appear twice in the form).
    """
    n, m = robot.dof, len(robot.task_axes)

    def at(v: np.ndarray) -> ModelTerms:
        qd = np.empty(n, dtype=object)
        for j in range(n):
            qd[j] = Interval(np.full(k, v[j]))
        return _run_twin(robot, q, qd)

    rest = at(np.zeros(n))
    J = matrix([[rest.J[r, j] for j in range(n)] for r in range(m)])
    Jinv, det = inverse(J)
    Bi = product(matrix([[rest.M[i, j] for j in range(n)] for i in range(n)]), Jinv)

    def w(t: ModelTerms, i: int) -> Any:
        acc = t.c[i]
        for r in range(m):
            acc = acc - Bi[i, r] * t.jdqd[r]
        return acc

    eye = np.eye(n)
    single = [at(eye[a]) for a in range(n)]
    W = []
    for a in range(n):
        W += [(i, a, a, w(single[a], i)) for i in range(n)]
        for c in range(a + 1, n):
            both = at(eye[a] + eye[c])
            W += [(i, a, c, w(both, i) - w(single[a], i) - w(single[c], i)) for i in range(n)]
    return {"B": [(i, r, Bi[i, r]) for i in range(n) for r in range(m)],
            "g": [(i, rest.g[i]) for i in range(n)],
            "J": [(r, i, rest.J[r, i]) for r in range(m) for i in range(n)],
            "det": [det], "W": W}  # fmt: skip


def _magnitude(box_value: Dual, centre: Interval, radius: list[np.ndarray]) -> np.ndarray:
    """Max |f| over a box: the smaller of the plain and the mean-value enclosure's."""
    mean_value = centre.magnitude() + sum(
        g.magnitude() * r for g, r in zip(box_value.grad, radius, strict=True) if g is not None
    )
    return np.minimum(box_value.value.magnitude(), mean_value)


def enclosed(robot: SerialChain, boxes: np.ndarray, qd_max: np.ndarray) -> Demand:
    """Bounds on the demand over each box of joint positions (k, n, 2), for |qd| <= qd_max (k, n).

    Every part (:func:`_parts`) is enclosed twice, by the kernel's code on intervals with
    derivatives over the box (:class:`.interval.Dual`) and on the box's centre, and bounded by
    the mean-value form |f(c)| + sum_j |df/dq_j| r_j where that is tighter than the plain
    enclosure. Then |b_i| <= |g_i| + sum_{a <= c} |W_i,ac| qd_max,a qd_max,c. The velocities
    stay points in the kernel (an interval velocity would not shrink with the boxes: the
    bisection is over positions only).
    """
    n, m, k = robot.dof, len(robot.task_axes), len(boxes)
    centre, radius = boxes.mean(axis=2), 0.5 * (boxes[:, :, 1] - boxes[:, :, 0])
    qb = np.empty(n, dtype=object)
    qc = np.empty(n, dtype=object)
    for j in range(n):
        seed = tuple(Interval(np.ones(k)) if a == j else None for a in range(n))
        qb[j] = Dual(Interval(boxes[:, j, 0], boxes[:, j, 1]), seed)
        qc[j] = Interval(centre[:, j])
    over, at_c = _parts(robot, qb, k), _parts(robot, qc, k)
    rad = list(radius.T)
    B = np.zeros((k, n, m))
    b = np.zeros((k, n))
    JT = np.zeros((k, n))
    for (i, r, v), (_, _, c) in zip(over["B"], at_c["B"], strict=True):
        B[:, i, r] = _magnitude(v, c, rad)
    for (i, v), (_, c) in zip(over["g"], at_c["g"], strict=True):
        b[:, i] += _magnitude(v, c, rad)
    for (_, i, v), (_, _, c) in zip(over["J"], at_c["J"], strict=True):
        JT[:, i] += _magnitude(v, c, rad)
    for (i, a, c_, v), (_, _, _, c) in zip(over["W"], at_c["W"], strict=True):
        b[:, i] += _magnitude(v, c, rad) * qd_max[:, a] * qd_max[:, c_]
    det_v, det_c = over["det"][0], at_c["det"][0]
    spread = sum(g.magnitude() * r for g, r in zip(det_v.grad, rad, strict=True) if g is not None)
    singular = (det_v.value.contains_zero()
                & ((det_c.lo - spread <= 0.0) & (det_c.hi + spread >= 0.0)))  # fmt: skip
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


def scale_limits(d: Demand, ratio: np.ndarray, force: float, allowance: np.ndarray,
                 drives: Drives, qd_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """(k, n) the largest s with a_max = s ratio that each state or box allows each joint.

    ``qd_max`` (k, n) bounds the joint speeds there. -inf where the joint cannot even hold the
    rest of the demand (gravity, velocity terms, contact force) within its budget:
    :func:`room` says by how much.
    """
    r = room(d, force, allowance, drives, qd_max)
    per_unit = d.B @ ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r < 0, -np.inf, np.where(per_unit > 0, r / per_unit, np.inf))


def room(d: Demand, force: float, allowance: np.ndarray, drives: Drives,
         qd_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """(k, n) the torque [N m] left for the commanded acceleration within each joint's budget."""
    return drives.current_budget(qd_max) * drives.gkm - d.b - force * d.JT - allowance
