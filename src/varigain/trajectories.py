"""Reference trajectories with analytic position, velocity and acceleration.

One small interface: a frozen parameter holder with a ``kind`` code and a flat parameter array
that the compiled :func:`reference_at` reads, so the Python API and the simulation loop share the
one implementation of each formula.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from varigain import _numba_setup
from varigain.errors import ConfigError

_numba_setup.install()  # before any kernel compiles

HOLD, ENVELOPED_SINE, MIN_JERK, CIRCLE = 0, 1, 2, 3
#: Added to a position kind for a pose's trajectory: the position rows follow the kind, the
#: three orientation rows a slerp (:func:`oriented`), whose 5 parameters end ``params``.
ORIENTED = 16
#: Added to a kind for a planned approach from the start onto it (:func:`approach`), whose
#: m + 1 parameters (the offset, then the duration) end ``params``.
APPROACH = 64


@njit(cache=True)
def reference_at(kind, params, m, t, x, xd, xdd):
    """Fill desired position [m], velocity [m/s] and acceleration [m/s^2] at time ``t`` [s].

    An approach (kind >= APPROACH) is the inner trajectory plus the offset of its start from
    the robot's, faded out by the minimum-jerk time law over its duration T:
    x = x_in + (1 - s(t / T)) (x_start - x_in(0)), so it starts at the start and is the inner
    trajectory from T on.
    """
    # one call site of each inlined part, so that numba copies and compiles it once
    approach = kind >= APPROACH
    o = params.shape[0] - (m + 1) if approach else params.shape[0]
    _reference(kind - APPROACH if approach else kind, params[:o], m, t, x, xd, xdd)
    if approach:
        s, sd, sdd = _quintic(t, 0.0, params[o + m])
        for i in range(m):
            off = params[o + i]
            x[i] += (1.0 - s) * off
            xd[i] -= sd * off
            xdd[i] -= sdd * off


@njit(cache=True, inline="always")
def _reference(kind, params, m, t, x, xd, xdd):
    """:func:`reference_at` without an approach.

    A pose's orientation rows (kind >= ORIENTED, the last three) get the rotation vector r
    [rad] of the slerp R_f exp(s(t) w) in the task frame, and its rates w s' [rad/s] and
    w s'' [rad/s^2]: along one axis w these are exactly the angular velocity and
    acceleration in the task frame (d/dt exp(s w) = exp(s w) [w] s', and w is its own
    image under exp(s w)).
    """
    oriented = kind >= ORIENTED
    k = m - 3 if oriented else m
    _position_at(kind - ORIENTED if oriented else kind, params, k, t, x, xd, xdd)
    if oriented:
        o = params.shape[0] - 5
        s, sd, sdd = _quintic(t, params[o + 3], params[o + 4])
        for a in range(3):
            w = params[o + a]
            x[k + a] = w * s
            xd[k + a] = w * sd
            xdd[k + a] = w * sdd


@njit(cache=True, inline="always")
def _quintic(t, t0, T):
    """The minimum-jerk time law s(t) from 0 at t0 to 1 at t0 + T, and its two rates."""
    tau = min(max((t - t0) / T, 0.0), 1.0)
    inside = 1.0 if 0.0 < (t - t0) < T else 0.0
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    sd = inside * 30.0 * tau * tau * (1.0 - tau) ** 2 / T
    sdd = inside * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
    return s, sd, sdd


@njit(cache=True, inline="always")
def _position_at(kind, params, m, t, x, xd, xdd):
    """The position rows of :func:`reference_at` (the first m)."""
    if kind == HOLD:
        for i in range(m):
            x[i] = params[i]
            xd[i] = 0.0
            xdd[i] = 0.0
    elif kind == ENVELOPED_SINE:
        # x = c + A (1 - exp(-a t^p)) sin(w t)   (eq. 22: a = 2, p = 4, w = 1 rad/s)
        a = params[2 * m]
        p = params[2 * m + 1]
        w = params[2 * m + 2]
        # one pow per sample (p >= 2 is validated): t^(p-2), then t^(p-1) and t^p from it
        tp2 = t ** (p - 2.0) if t > 0.0 else (1.0 if p == 2.0 else 0.0)
        tp1 = tp2 * t
        ex = np.exp(-a * (tp1 * t))
        env = 1.0 - ex
        d_env = a * p * tp1 * ex
        dd_env = a * p * ex * ((p - 1.0) * tp2 - a * p * tp1 * tp1)
        s = np.sin(w * t)
        c = np.cos(w * t)
        f = env * s
        fd = d_env * s + env * w * c
        fdd = dd_env * s + 2.0 * d_env * w * c - env * w * w * s
        for i in range(m):
            x[i] = params[i] + params[m + i] * f
            xd[i] = params[m + i] * fd
            xdd[i] = params[m + i] * fdd
    elif kind == MIN_JERK:
        # quintic from x0 to x1 between t0 and t0 + T, at rest at both ends
        s, sd, sdd = _quintic(t, params[2 * m], params[2 * m + 1])
        for i in range(m):
            dx = params[m + i] - params[i]
            x[i] = params[i] + dx * s
            xd[i] = dx * sd
            xdd[i] = dx * sdd
    else:
        # circle: c + r (cos(w t + phi) u + sin(w t + phi) v)
        r = params[3 * m]
        w = params[3 * m + 1]
        phi = params[3 * m + 2]
        ct = np.cos(w * t + phi)
        st = np.sin(w * t + phi)
        for i in range(m):
            u = params[m + i]
            v = params[2 * m + i]
            x[i] = params[i] + r * (ct * u + st * v)
            xd[i] = r * w * (-st * u + ct * v)
            xdd[i] = -r * w * w * (ct * u + st * v)


@njit(cache=True)
def _sample(kind, params, m, times, out):
    """:func:`reference_at` at each of ``times`` into ``out`` (3, len(times), m)."""
    for k in range(times.shape[0]):
        reference_at(kind, params, m, times[k], out[0, k], out[1, k], out[2, k])


def _vec(name: str, value: object, m: int | None = None) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim != 1 or (m is not None and arr.shape[0] != m):
        want = f"({m},)" if m is not None else "(m,)"
        raise ConfigError(f"{name} must be a vector of shape {want}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite; got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Trajectory:
    """A reference trajectory: ``kind`` code, flat ``params`` and task dimension ``m``."""

    kind: int
    params: np.ndarray
    dim: int
    label: str = field(default="")

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (x [m], xd [m/s], xdd [m/s^2]) at time ``t`` [s]."""
        x, xd, xdd = np.zeros(self.dim), np.zeros(self.dim), np.zeros(self.dim)
        reference_at(self.kind, self.params, self.dim, float(t), x, xd, xdd)
        return x, xd, xdd

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at each of ``times``, shape (len(times), m) each."""
        ts = np.ascontiguousarray(times, dtype=float).reshape(-1)
        out = np.zeros((3, ts.shape[0], self.dim))
        _sample(self.kind, self.params, self.dim, ts, out)
        return out[0], out[1], out[2]

    def bandwidth(self) -> float:
        """The fastest angular rate in the trajectory [rad/s]: how densely to sample it.

        A sine or circle's frequency; for the envelope of eq. (22), 1 - exp(-a t^p), its rise
        rate a^(1/p) times p; for a minimum-jerk move, 2 pi over its duration; 0 for a hold.
        """
        m, p = self.dim, self.params
        if self.kind >= APPROACH:
            base = Trajectory(self.kind - APPROACH, p[: -(m + 1)], m).bandwidth()
            return max(base, float(2.0 * np.pi / p[-1]))
        if self.kind >= ORIENTED:
            base = Trajectory(self.kind - ORIENTED, p[:-5], m - 3).bandwidth()
            return max(base, float(2.0 * np.pi / p[-1]) if np.any(p[-5:-2]) else 0.0)
        if self.kind == ENVELOPED_SINE:
            a, power, w = p[2 * m], p[2 * m + 1], p[2 * m + 2]
            return float(abs(w) + power * a ** (1.0 / power))
        if self.kind == MIN_JERK:
            return float(2.0 * np.pi / p[2 * m + 1])
        if self.kind == CIRCLE:
            return float(abs(p[3 * m + 1]))
        return 0.0

    def peak_acceleration(self, horizon: float, step: float = 1e-3) -> np.ndarray:
        """Peak |xdd_i| over [0, horizon], sampled every ``step`` [s]: the xdd_0 of eq. (11)."""
        key = (self.kind, self.params.tobytes(), self.dim, float(horizon), float(step))
        return np.array(_peak_acceleration(*key))


@functools.lru_cache(maxsize=64)
def _peak_acceleration(kind: int, params: bytes, dim: int, horizon: float,
                       step: float) -> tuple[float, ...]:  # fmt: skip
    """Remembered: every point of a sweep builds the same trajectory (3 of a build's 5 ms).

    The parameters are copied out of the bytes: a read-only array is another type to numba,
    and compiled :func:`_sample` and :func:`reference_at` once more (6.5 s on a cold start).
    """
    traj = Trajectory(kind, np.frombuffer(params).copy(), dim)
    times = np.linspace(0.0, horizon, int(round(horizon / step)) + 1)
    return tuple(np.abs(traj.sample(times)[2]).max(axis=0).tolist())


def hold(point: object) -> Trajectory:
    """Stay at ``point`` [m]."""
    p = _vec("point", point)
    return Trajectory(HOLD, p, p.shape[0], "hold")


def enveloped_sine(
    centre: object,
    amplitude: object,
    rate: float = 2.0,
    power: float = 4.0,
    frequency: float = 1.0,
) -> Trajectory:
    """``x = c + A (1 - exp(-rate t^power)) sin(frequency t)``; eq. (22) with the defaults.

    Args:
        centre: c [m].
        amplitude: A [m] per axis (eq. 22: (0.05, -0.05, 0)).
        rate: envelope rate [s^-power] (eq. 22: 2).
        power: envelope power [-] (eq. 22: 4), at least 2 so that xdd(0) is finite.
        frequency: angular frequency [rad/s] (eq. 22: 1).
    """
    c = _vec("centre", centre)
    a = _vec("amplitude", amplitude, c.shape[0])
    if not (np.isfinite(rate) and rate > 0):
        raise ConfigError(f"rate must be a finite number > 0; got {rate!r}")
    if not (np.isfinite(power) and power >= 2):
        raise ConfigError(f"power must be a finite number >= 2; got {power!r}")
    if not np.isfinite(frequency):
        raise ConfigError(f"frequency must be finite; got {frequency!r}")
    params = np.concatenate([c, a, [rate, power, frequency]])
    return Trajectory(ENVELOPED_SINE, params, c.shape[0], "enveloped sine (eq. 22)")


def paper_eq22(z0: float = 0.56) -> Trajectory:
    """Eq. (22) exactly as printed: both coordinates use sin t (a straight segment)."""
    return enveloped_sine([0.3, 0.2, z0], [0.05, -0.05, 0.0], 2.0, 4.0, 1.0)


def min_jerk(start: object, goal: object, duration: float, t0: float = 0.0) -> Trajectory:
    """Minimum-jerk (quintic) point-to-point move of ``duration`` [s] starting at ``t0`` [s]."""
    s = _vec("start", start)
    g = _vec("goal", goal, s.shape[0])
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration must be a finite number > 0 s; got {duration!r}")
    params = np.concatenate([s, g, [t0, duration]])
    return Trajectory(MIN_JERK, params, s.shape[0], "minimum jerk")


def circle(
    centre: object,
    radius: float,
    frequency: float,
    u: object | None = None,
    v: object | None = None,
    phase: float = 0.0,
) -> Trajectory:
    """Circle of ``radius`` [m] in the plane spanned by unit vectors ``u``, ``v``; [rad/s].

    ``u`` and ``v`` default to the first two task axes.
    """
    c = _vec("centre", centre)
    axes = np.eye(c.shape[0])
    uu = _vec("u", axes[0] if u is None else u, c.shape[0])
    vv = _vec("v", axes[1] if v is None else v, c.shape[0])
    if (
        abs(np.linalg.norm(uu) - 1) > 1e-9
        or abs(np.linalg.norm(vv) - 1) > 1e-9
        or abs(uu @ vv) > 1e-9
    ):
        raise ConfigError(f"u and v must be orthonormal; got u = {uu.tolist()}, v = {vv.tolist()}")
    if not (np.isfinite(radius) and radius > 0):
        raise ConfigError(f"radius must be a finite number > 0 m; got {radius!r}")
    params = np.concatenate([c, uu, vv, [radius, frequency, phase]])
    return Trajectory(CIRCLE, params, c.shape[0], "circle")


def oriented(
    position: Trajectory,
    rotation: object = (0.0, 0.0, 0.0),
    t0: float = 0.0,
    duration: float = 1.0,
) -> Trajectory:
    """A pose's trajectory: ``position`` for the position rows, then the orientation's.

    The orientation holds the task frame (``rotation`` zero, the default), or slerps from it
    to R_f exp([rotation]) with the minimum-jerk time law between ``t0`` and ``t0 +
    duration`` [s]; ``rotation`` is a rotation vector [rad] in the task frame, below pi.
    """
    w = _vec("rotation", rotation, 3)
    if not np.linalg.norm(w) < np.pi:
        raise ConfigError(
            f"rotation must turn by less than pi rad (the rotation vector's norm); got "
            f"{float(np.linalg.norm(w)):.6g} rad"
        )
    if not (np.isfinite(t0) and t0 >= 0):
        raise ConfigError(f"t0 must be a finite number >= 0 s; got {t0!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration must be a finite number > 0 s; got {duration!r}")
    if position.kind >= ORIENTED:
        raise ConfigError("the position trajectory is already a pose's")
    params = np.concatenate([position.params, w, [float(t0), float(duration)]])
    label = f"{position.label}, orientation {'held' if not np.any(w) else 'slerped'}"
    return Trajectory(position.kind + ORIENTED, params, position.dim + 3, label)


def approach(inner: Trajectory, start: object, duration: float) -> Trajectory:
    """``inner`` reached from ``start`` [m] along a planned approach of ``duration`` [s].

    Instead of a step from the start onto the path (the paper's 0.3 m), the offset between
    them fades out with the minimum-jerk time law (:func:`reference_at`): zero velocity and
    acceleration added at both ends, the inner trajectory itself from ``duration`` on.
    """
    if inner.kind >= APPROACH:
        raise ConfigError("the trajectory already has an approach")
    x0 = _vec("start", start, inner.dim)
    if not (np.isfinite(duration) and duration > 0):
        raise ConfigError(f"the approach's duration must be a finite number > 0 s; got "
                          f"{duration!r}")  # fmt: skip
    offset = x0 - inner.at(0.0)[0]
    params = np.concatenate([inner.params, offset, [float(duration)]])
    return Trajectory(inner.kind + APPROACH, params, inner.dim,
                      f"{inner.label}, approached over {duration:g} s")  # fmt: skip
