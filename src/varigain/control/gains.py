"""PD gains: constant (Table 1 of the paper) and saturating, eqs. (7)-(11).

Saturating gains per Cartesian axis i, with r_i = k_p,i / k_max,i and a shape function sigma
(Remark 1: continuous, odd, increasing, bounded by 1, unit slope at 0; tanh by default):

    P_i(e)       = sigma(r_i e) / (r_i e),     P_i(0) = 1
    K_p,i(e)     = k_p,i P_i(e)                so K_p,i e = k_max,i sigma(r_i e), |.| < k_max,i
    K_v,i(e, ed) = 2 sqrt(k_p,i P_i(e)) * sigma(ed / v_0) / (ed / v_0)

The last line is the reading of eq. (10) of ``docs/modelling.md`` §2. As printed, eq. (10)
has tanh(ed/e)/ed: dimensionally inconsistent, singular at e = 0, and it does not give the
stated K_v,i(0, 0) = 2 sqrt(k_p,i). This reading gives exactly that value, is positive for
every state (so the Lyapunov argument of eqs. (15)-(21) holds), bounds K_v,i ed by
2 sqrt(k_p,i) v_0, and equals the constant-gain PD (k_p, 2 sqrt(k_p)) for small errors.

The velocity scale v_0 [m/s] of the inner function defaults to sqrt(k_max,i / k_p,i), the one
value that keeps eq. (11) true. Eq. (11) comes from the limit a -> xdd_0 + k_max + 2 sqrt(k_max),
so it assumes |K_v,i ed| <= 2 sqrt(k_max,i); with P_i <= 1 and |sigma| <= 1,

    |a_i - xdd_o,i| = |K_p,i e + K_v,i ed| <= k_max,i + 2 sqrt(k_p,i) v_0,i

which is k_max,i + 2 sqrt(k_max,i) = a_max,i - xdd_0,i exactly when v_0,i = sqrt(k_max,i/k_p,i)
(0.038, 0.170, 0.173 m/s in the paper scenario). A fixed v_0 = 1 m/s (the first reading) lets
the damping term reach 2 sqrt(k_p) = 26.8 m/s^2, far past a_max; an explicit v_0 stays possible,
and :func:`feedback_bound` says what it then guarantees.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from varigain._numerics import linked, log_cosh, tanh_ratio
from varigain.errors import ConfigError

CONSTANT, SATURATING = 0, 1
#: Shape functions of Remark 1, by name; the codes are what the kernels read.
SHAPES = {"tanh": 0, "algebraic": 1, "atan": 2}
_SHAPE_FORMULAS = {
    "tanh": "tanh(u)",
    "algebraic": "u / sqrt(1 + u^2)",
    "atan": "(2/pi) atan(pi u / 2)",
}


@linked
def shape_ratio(shape, u):
    """sigma(u) / u, continuous at u = 0 where it is 1."""
    au = abs(u)
    if shape == 0:
        return tanh_ratio(u)
    if shape == 1:
        return 1.0 / np.sqrt(1.0 + u * u)
    h = 0.5 * np.pi * u
    if au < 1e-4:
        return 1.0 - h * h / 3.0
    return np.arctan(h) / h


@njit(cache=True)
def shape_integral(shape, u):
    """The antiderivative S(u) = int_0^u sigma(s) ds (>= 0, even)."""
    if shape == 0:
        return log_cosh(u)
    if shape == 1:
        return np.sqrt(1.0 + u * u) - 1.0
    au = abs(u)
    h = 0.5 * np.pi * au
    return (2.0 / np.pi) * (au * np.arctan(h) - np.log1p(h * h) / np.pi)


@njit(cache=True, inline="always")
def gain_diagonals(kind, shape, params, e, ed, kp_out, kv_out):
    """Fill the diagonal gains K_p(e) [1/s^2] and K_v(e, ed) [1/s] for each axis.

    Args:
        kind: CONSTANT or SATURATING.
        shape: shape code (SHAPES).
        params: (3, m): rows (k_p, k_v, unused) for CONSTANT, (k_p, k_max, v_0) for SATURATING.
        e, ed: position error [m] and its rate [m/s].
        kp_out, kv_out: outputs, (m,).
    """
    for i in range(e.shape[0]):
        kp_out[i], kv_out[i] = axis_gains(kind, shape, params, i, e[i], ed[i])


@njit(cache=True, inline="always")
def axis_gains(kind, shape, params, i, e, ed):
    """(K_p,i, K_v,i) of :func:`gain_diagonals` for axis i at its error e and rate ed."""
    if kind == CONSTANT:
        return params[0, i], params[1, i]
    kp = params[0, i]
    p = shape_ratio(shape, kp / params[1, i] * e)
    return kp * p, 2.0 * np.sqrt(kp * p) * shape_ratio(shape, ed / params[2, i])


@njit(cache=True)
def potential(kind, shape, params, e):
    """int_0^e mu^T K_p(mu) dmu, the second term of eq. (15) [m^2/s^2].

    For saturating gains mu K_p,i(mu) = k_max,i sigma(r_i mu), whose integral is
    (k_max,i / r_i) S(r_i e_i). (Eq. 18 as printed carries an extra factor mu inside the
    integral; eq. 17 and the definition of K_p give this.)
    """
    total = 0.0
    for i in range(e.shape[0]):
        total += axis_potential(kind, shape, params, i, e[i])
    return total


@njit(cache=True, inline="always")
def axis_potential(kind, shape, params, i, e):
    """Axis i's term of :func:`potential` at its error e [m]; scalars, for the loop."""
    if kind == CONSTANT:
        return 0.5 * params[0, i] * e * e
    return saturating_potential(shape, params[0, i], params[1, i], e)


@njit(cache=True, inline="always")
def saturating_potential(shape, kp, kmax, e):
    """(k_max / r) S(r e), r = k_p / k_max: one axis's potential of saturating gains [m^2/s^2]."""
    r = kp / kmax
    return kmax / r * shape_integral(shape, r * e)


def _positive(name: str, value: object, m: int | None = None) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 0 and m is not None:
        arr = np.full(m, float(arr))
    if arr.ndim != 1 or arr.size == 0 or (m is not None and arr.shape[0] != m):
        raise ConfigError(f"{name} must be a vector of {m or 'm'} numbers; got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ConfigError(f"{name} must be finite and > 0 on every axis; got {arr.tolist()}")
    return arr


def kmax_from_eq11(a_max: object, xdd0: object) -> np.ndarray:
    """Eq. (11): the positive root of k_max + 2 sqrt(k_max) - (a_max - xdd_0) = 0.

    k_max = (sqrt(1 + a_max - xdd_0) - 1)^2 [m/s^2] per axis; there is no positive root when
    a_max <= xdd_0, which is an input error naming the axis and both numbers.
    """
    a = _positive("a_max", a_max)
    x0 = np.array(xdd0, dtype=float)
    if x0.shape != a.shape:
        raise ConfigError(f"xdd_0 must have shape {a.shape}; got shape {x0.shape}")
    for i, (ai, xi) in enumerate(zip(a, x0, strict=True)):
        if ai <= xi:
            raise ConfigError(
                f"eq. (11) has no positive root on axis {'xyz'[i] if i < 3 else i}: a_max = "
                f"{ai:.6g} m/s^2 must exceed xdd_0 = {xi:.6g} m/s^2, the bound on the reference "
                "acceleration (the trajectory's peak, plus impedance.max_acceleration if set)"
            )
    return (np.sqrt(1.0 + a - x0) - 1.0) ** 2


class Gains:
    """Diagonal PD gains: :class:`ConstantGains` or :class:`SaturatingGains`.

    Each kind names its own parameters; :attr:`params` is the (3, m) array the kernels read,
    whose rows mean what :func:`gain_diagonals` says for the kind.
    """

    kind: ClassVar[int]
    kp: np.ndarray
    shape: str
    label: str

    @property
    def params(self) -> np.ndarray:
        """(3, m) rows as the kernels read them (:func:`gain_diagonals`)."""
        raise NotImplementedError

    @property
    def shape_code(self) -> int:
        """The kernel's code for :attr:`shape`."""
        return SHAPES[self.shape]

    def at(self, e: object, ed: object) -> tuple[np.ndarray, np.ndarray]:
        """K_p(e) and K_v(e, ed) diagonals at one state.

        Args:
            e: the position error [m], shape (m,).
            ed: its rate [m/s], shape (m,).
        """
        ev = np.asarray(e, dtype=float)
        edv = np.asarray(ed, dtype=float)
        kp, kv = np.zeros_like(ev), np.zeros_like(ev)
        gain_diagonals(self.kind, self.shape_code, self.params, ev, edv, kp, kv)
        return kp, kv

    def potential(self, e: object) -> float:
        """Second term of the Lyapunov function eq. (15) at error ``e`` [m^2/s^2].

        Args:
            e: the position error [m], shape (m,).
        """
        return float(potential(self.kind, self.shape_code, self.params, np.asarray(e, float)))


@dataclass(frozen=True, eq=False)
class ConstantGains(Gains):
    """Constant diagonal PD (Table 1 of the paper).

    Attributes:
        kp: K_p per axis [1/s^2].
        kv: K_v per axis [1/s].
        label: for reports.
    """

    kp: np.ndarray
    kv: np.ndarray
    label: str = "constant-gain PD"
    kind: ClassVar[int] = CONSTANT
    # unused: the kernels read a shape code for every kind
    shape: str = field(default="tanh", init=False)

    @property
    def params(self) -> np.ndarray:
        """Rows k_p, k_v and an unused one."""
        return np.vstack([self.kp, self.kv, np.zeros_like(self.kp)])


@dataclass(frozen=True, eq=False)
class SaturatingGains(Gains):
    """Saturating gains of eqs. (7)-(10) (module doc).

    Attributes:
        kp: k_p per axis, the gain at zero error [1/s^2].
        kmax: k_max per axis, the bound on |K_p e| [m/s^2].
        velocity_scale: v_0 per axis, the scale of the damping's shape [m/s].
        shape: the shape function's name (:data:`SHAPES`).
        label: for reports.
    """

    kp: np.ndarray
    kmax: np.ndarray
    velocity_scale: np.ndarray
    shape: str = "tanh"
    label: str = "variable-gain PD (tanh)"
    kind: ClassVar[int] = SATURATING

    @property
    def params(self) -> np.ndarray:
        """Rows k_p, k_max and v_0."""
        return np.vstack([self.kp, self.kmax, self.velocity_scale])


def constant_gains(kp: object, kv: object | None = None) -> ConstantGains:
    """Constant diagonal PD: K_p [1/s^2] and K_v [1/s] (default K_v = 2 sqrt(K_p))."""
    kpv = _positive("kp", kp)
    kvv = 2.0 * np.sqrt(kpv) if kv is None else _positive("kv", kv, kpv.shape[0])
    return ConstantGains(kpv, kvv)


def saturating_gains(
    kp: object, kmax: object, shape: str = "tanh", velocity_scale: object | None = None
) -> SaturatingGains:
    """Saturating gains of eqs. (7)-(10) with k_p [1/s^2], k_max [m/s^2], v_0 [m/s].

    ``velocity_scale`` None gives v_0 = sqrt(k_max / k_p), which keeps eq. (11) (module doc).
    """
    kpv = _positive("kp", kp)
    m = kpv.shape[0]
    kmaxv = _positive("kmax", kmax, m)
    v0 = (
        np.sqrt(kmaxv / kpv)
        if velocity_scale is None
        else _positive("velocity_scale", velocity_scale, m)
    )
    if shape not in SHAPES:
        known = ", ".join(f"{k} = {v}" for k, v in _SHAPE_FORMULAS.items())
        raise ConfigError(f"unknown gain shape {shape!r}; expected one of: {known}")
    return SaturatingGains(kpv, kmaxv, v0, shape, f"variable-gain PD ({shape})")


def feedback_bound(gains: Gains) -> np.ndarray | None:
    """Per axis, the bound on |a_i - xdd_o,i| = |K_p,i e + K_v,i ed| over every state [m/s^2].

    k_max + 2 sqrt(k_p) v_0 for saturating gains (module doc; with the default v_0 that is
    k_max + 2 sqrt(k_max) = a_max - xdd_0 of eq. 11); None for constant gains, which have none.
    """
    if not isinstance(gains, SaturatingGains):
        return None
    return gains.kmax + 2.0 * np.sqrt(gains.kp) * gains.velocity_scale


def eq11_bound(gains: Gains) -> np.ndarray | None:
    """k_max + 2 sqrt(k_max) per axis: the bound eq. (11) assumes (None for constant gains)."""
    if not isinstance(gains, SaturatingGains):
        return None
    return gains.kmax + 2.0 * np.sqrt(gains.kmax)
