"""The drives' room at one state: the largest box of feedback acceleration they can give.

The law's torque is affine in the commanded task acceleration a (eq. 4 in joint form):

    tau = B a + h,   B = M J^-1,   h = C qd + g - B Jdot qd + J^T f_m      (the model's terms)

Drive j (:mod:`varigain.plant.drives`) delivers tau_j = G_j Km_j i_j with |i_j| <= u i_max,j
(the amplifier) and |R_j i_j + Km_j G_j qd_j| <= u V_max,j (the supply less the back-EMF at
the present joint speed), u the utilisation: a window [T_lo,j, T_hi,j] of torque at this
speed, not symmetric about zero when qd_j != 0. The box |a_i - c_i| <= w_i s around the
feed-forward c (xdd_o: the reference's acceleration less the impedance term) fits every
window if and only if, for every joint j,

    T_lo,j <= t_j - sum_i |B_ji| w_i s   and   t_j + sum_i |B_ji| w_i s <= T_hi,j,   t = B c + h

(a box's image under a row of B spans t_j +- sum_i |B_ji| w_i s). So the largest s is

    s* = min_j min(T_hi,j - t_j, t_j - T_lo,j) / sum_i |B_ji| w_i

exactly, in O(n m) with no allocation and no LP. s* < 0 says the feed-forward alone does not
fit (the reference asks more than the drives give). A joint with no B (a row of zeros) limits
nothing unless its own torque t_j already lies outside its window (then s* = -inf).
Torque-limited drives (a URDF's effort limits, :meth:`varigain.robots.Drives.torque_limits`)
are the same with Km = R = 1 and no voltage limit: a constant window.

A system beyond arms (:mod:`varigain.systems`) bounds its inputs u = G(q)^-1 tau to a box
[lower, upper], not necessarily symmetric: its rows are those of a torque-limited drive with
the current limits [lower - z, upper - z] about the OFFSET z, the box's point nearest zero
(zero itself when the box holds it), so that the utilisation u leaves the window
[z + u (lower - z), z + u (upper - z)]: a fraction u of each bound's distance from zero
input. With an actuation map G the rows of the box's image are those of G^-1 B, about
G^-1 t (:func:`mapped_room`); the same formula then gives s* on the inputs exactly.

The tests compare s* with a linear programme over the box's vertices
(``scipy.optimize.linprog``) and with the drive model itself at random states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from varigain.errors import ConfigError
from varigain.robots import SerialChain

#: Rows of :attr:`varigain.bundles.LawData.room_drives`, the controller's own drive data:
#: Km [N m/A], R [ohm], i_max [A], V_max [V] (:meth:`varigain.robots.Drives.as_array`), gear,
#: the lower current limit [A] (-i_max for a drive) and the window's offset [N m] (0 for a
#: drive; a system's, :meth:`varigain.systems.ActuatorLimits.room_rows`).
GEAR, I_MIN, OFFSET = 4, 5, 6
DRIVE_ROWS = 7
#: Rows of :attr:`varigain.bundles.LawData.room_axes`, per task axis: the box's shape w [-],
#: the cap on k_max and its floor [m/s^2], and the bound on the disturbance estimate [m/s^2].
SHAPE, CAP, FLOOR, DMAX = range(4)
AXIS_ROWS = 4
#: Rows of the law's state (:attr:`varigain.bundles.LoopState.law`), per task axis: the gain
#: parameters the law reads this sample (k_p, k_max(t), v_0(t) = sqrt(k_max/k_p), laid out as
#: :func:`varigain.control.gains.axis_gains` reads them), the dwell counter [samples], the
#: logarithmic rise of k_max used so far [-], and the disturbance observer's: the last
#: sample's task velocity [m/s] (NaN before the first), commanded acceleration [m/s^2] and
#: room [m/s^2], and the estimate d^ [m/s^2]; then the reference governor's (column 0 of
#: each row): the time the reference's clock has lost [s], its rate sigma this sample and
#: the last [-] (:func:`advance_clock`).
KP, KMAX, V0, DWELL, USED, XD_PREV, A_PREV, ROOM_PREV, DHAT, LAG, RATE, RATE_PREV = range(12)
STATE_ROWS = 12


@njit(cache=True, inline="always")
def torque_window(drives, utilisation, qd, j):
    """(T_lo, T_hi) [N m]: the torque drive j can deliver at joint speed ``qd`` [rad/s].

    ``drives`` (DRIVE_ROWS, n): rows Km [N m/A], R [ohm], i_max [A], V_max [V], the gear
    ratio, the lower current limit (-i_max for a drive) and the window's offset (zero for a
    drive). Past the speed at which the back-EMF leaves the supply less than R i_max, the
    window is empty (T_lo > T_hi): no torque of either sign is in reach, and the room is
    negative.
    """
    km, res, imax, vmax = drives[0, j], drives[1, j], drives[2, j], drives[3, j]
    gk = drives[GEAR, j] * km
    emf = gk * qd
    i_lo = max(utilisation * drives[I_MIN, j], (-utilisation * vmax - emf) / res)
    i_hi = min(utilisation * imax, (utilisation * vmax - emf) / res)
    centre = drives[OFFSET, j]
    if gk >= 0.0:
        return centre + gk * i_lo, centre + gk * i_hi
    return centre + gk * i_hi, centre + gk * i_lo


@njit(cache=True, inline="always")
def drive_room(B, t, drives, utilisation, qd, shape):
    """s* of the module doc: the largest s with the box |a_i - c_i| <= shape_i s in reach.

    Args:
        B: (n, m) torque per unit of task acceleration [N m / (m/s^2)], M J^-1.
        t: (n,) the torque at the box's centre c [N m], B c + h.
        drives: (DRIVE_ROWS, n) the drives' rows (Km, R, i_max, V_max, gear).
        utilisation: the fraction of each limit the law may use.
        qd: (n,) joint speeds [rad/s].
        shape: (m,) the box's shape w (all ones: balanced) [-].

    Returns:
        s* [m/s^2 per unit of shape]: +inf when nothing binds, -inf when a joint's torque at the
        centre is outside its window with no acceleration to move it, negative when the
        centre alone does not fit.
    """
    n, m = B.shape[0], B.shape[1]
    best = np.inf
    for j in range(n):
        lo, hi = torque_window(drives, utilisation, qd[j], j)
        spread = 0.0
        for i in range(m):
            spread += abs(B[j, i]) * shape[i]
        best = _with_row(best, lo, hi, t[j], spread)
    return best


@njit(cache=True, inline="always")
def _with_row(best, lo, hi, centre, spread):
    """s* so far, bounded by one row of the box's image.

    The row's window [lo, hi], its value at the box's centre and its spread per unit of s; a
    row with no spread limits nothing unless its centre is outside its window.
    """
    left = min(hi - centre, centre - lo)
    if spread > 0.0:
        return min(best, left / spread)
    if left < 0.0:
        return -np.inf
    return best


@njit(cache=True, inline="always")
def mapped_room(Ginv, B, t, drives, utilisation, qd, shape):
    """s* of :func:`drive_room` for windows on u = G^-1 tau: the rows of G^-1 B about G^-1 t.

    ``Ginv`` (n, n): a system's G(q)^-1 (:mod:`varigain.systems`); the other arguments as
    :func:`drive_room`'s, ``drives`` a system's rows (:func:`drive_rows`). O(n^2 m), no
    allocation.
    """
    n, m = B.shape[0], B.shape[1]
    best = np.inf
    for k in range(n):
        lo, hi = torque_window(drives, utilisation, qd[k], k)
        centre = 0.0
        for j in range(n):
            centre += Ginv[k, j] * t[j]
        spread = 0.0
        for i in range(m):
            v = 0.0
            for j in range(n):
                v += Ginv[k, j] * B[j, i]
            spread += abs(v) * shape[i]
        best = _with_row(best, lo, hi, centre, spread)
    return best


@njit(cache=True, inline="always")
def kmax_of_room(s):
    """k_max [m/s^2] with k + 2 sqrt(k) = s (eq. 11 with v_0 = sqrt(k_max/k_p)); 0 for s <= 0."""
    if s <= 0.0:
        return 0.0
    r = np.sqrt(1.0 + s) - 1.0
    return r * r


@njit(cache=True, inline="always")
def follow_room(axes, state, s, dwell, rise, budget, i):
    """k_max,i(t) of the drives law from this sample's room s* (``docs/modelling.md`` §9.2).

    The target is k* = kmax_of_room(w_i s*), capped at CAP and held at least at FLOOR; where
    s* < 0 (the reference alone does not fit) k_max holds (the floor at a run's first sample).
    k_max follows a fall of k* at once; it rises only after k* has stayed above (1 + delta) k_max
    (``rise``) for ``dwell`` samples, and then by no more than the axis's rise budget left
    (its total logarithmic rise stays below ``budget``), so that V of eq. (15) stays below
    V(0) exp(2 m budget). Writes KMAX and V0 of ``state``; returns k_max,i.
    """
    k = state[KMAX, i]
    if s < 0.0:
        # the reference alone asks more than the drives give: no k_max keeps them in, and a
        # fall to the floor would spend the rise budget on the way back up, so k_max holds
        target = axes[FLOOR, i] if k == np.inf else k
    else:
        target = max(min(axes[CAP, i], kmax_of_room(axes[SHAPE, i] * s)), axes[FLOOR, i])
    if target <= k:
        k = target
        state[DWELL, i] = 0.0
    elif target > rise * k:
        state[DWELL, i] += 1.0
        if state[DWELL, i] >= dwell:
            left = budget - state[USED, i]
            if left > 0.0:
                new = min(target, k * np.exp(left))
                state[USED, i] += np.log(new / k)
                k = new
            state[DWELL, i] = 0.0
    else:
        state[DWELL, i] = 0.0
    state[KMAX, i] = k
    state[V0, i] = np.sqrt(k / state[KP, i])
    return k


@njit(cache=True, inline="always")
def advance_clock(state, s, rate, floor, margin, dt):
    """The reference governor (``docs/modelling.md`` §9.2): the clock's rate for the next sample.

    The reference runs on a clock tau with d tau/dt = sigma in [floor, 1]; tau = t - LAG. Where
    this sample's room s* is below ``margin`` [m/s^2] (the reference's own torque leaves the
    feedback little or no room), sigma falls by ``rate`` dt, down to ``floor``; where s* is
    above twice the margin it rises back by as much, up to 1; between the two it holds. The
    lag grows by (1 - sigma) dt, the time the reference loses. ``rate`` 0: no governor.
    """
    sigma = state[RATE, 0]
    state[RATE_PREV, 0] = sigma
    state[LAG, 0] += (1.0 - sigma) * dt
    if rate > 0.0:
        if s < margin:
            sigma = max(floor, sigma - rate * dt)
        elif s > 2.0 * margin:
            sigma = min(1.0, sigma + rate * dt)
    state[RATE, 0] = sigma


def room_at(
    robot: SerialChain,
    q: np.ndarray,
    qd: np.ndarray,
    center: np.ndarray,
    force: np.ndarray | None = None,
    utilisation: float = 0.9,
    shape: np.ndarray | None = None,
) -> tuple[float, np.ndarray, np.ndarray]:
    """s* at one state of ``robot`` (a square task), with B and h: :func:`drive_room` in Python.

    ``force``: the measured contact force f_m [N] the law feeds forward (default none).
    """
    t = robot.terms(q, qd)
    m = t.J.shape[0]
    Jinv = np.linalg.inv(t.J)
    B = t.M @ Jinv
    h = t.c + t.g - B @ t.jdqd + (t.J.T @ force if force is not None else 0.0)
    w = np.ones(m) if shape is None else np.asarray(shape, float)
    t_c = B @ np.asarray(center, float) + h
    s = drive_room(B, t_c, drive_rows(robot), float(utilisation), np.asarray(qd, float), w)
    return float(s), B, h


@dataclass(frozen=True)
class DriveRoom:
    """The drives law (``controllers.NAME.a_max = "drives"``, ``docs/modelling.md`` §9.2).

    At every sample k_max,i(t) comes from eq. (11) with the room w_i s* the drives leave around
    the feed-forward (:func:`drive_room`), with v_0 = sqrt(k_max / k_p), so that the feedback
    never asks more than the drives give at that state (in the controller's own model).

    Attributes:
        shape: the box's shape w per axis [-]: ones ("balanced") or a_max's proportions.
        cap: the largest k_max per axis [m/s^2] (inf: the room alone decides).
        floor: the smallest [m/s^2]; where the room asks for less, the drives may saturate.
        utilisation: the fraction of each drive's current and voltage limits the law may use.
        dwell: how long [s] k* must stay above (1 + rise) k_max before k_max rises.
        rise: delta of that rule [-].
        rise_budget: the total logarithmic rise of k_max over a run, per axis [-]; V of
            eq. (15) stays below V(0) exp(2 m rise_budget).
        observer: the bandwidth L [rad/s] of the disturbance observer (0: none). It estimates
            the task acceleration the model misses (payload, friction) and takes it off the
            feed-forward, inside the same room (:func:`observe`).
        disturbance_bound: the bound on each axis's estimate [m/s^2] (anti-windup).
        governor: slow the reference's clock where the room runs out (:func:`advance_clock`).
        governor_rate: how fast its rate sigma may change [1/s].
        governor_floor: the slowest rate [-].
        governor_margin: the room [m/s^2] below which it slows (above twice which it recovers).
    """

    shape: np.ndarray
    cap: np.ndarray
    floor: float = 1e-3
    utilisation: float = 0.9
    dwell: float = 0.05
    rise: float = 0.05
    rise_budget: float = 10.0
    observer: float = 0.0
    disturbance_bound: float = 3.0
    governor: bool = True
    governor_rate: float = 1.0
    governor_floor: float = 0.05
    governor_margin: float = 1.0

    def __post_init__(self) -> None:
        """Validate: positive finite numbers, the shape and the cap one per axis."""
        shape = np.array(self.shape, dtype=float).reshape(-1)
        cap = np.array(self.cap, dtype=float).reshape(-1)
        if shape.size == 0 or not np.all(np.isfinite(shape)) or np.any(shape <= 0):
            raise ConfigError(f"the drives law's shape must be finite numbers > 0; got {shape}")
        if cap.shape != shape.shape or np.any(np.isnan(cap)) or np.any(cap <= 0):
            raise ConfigError(f"the drives law's cap must be {shape.size} numbers > 0 (inf: "
                              f"none); got {cap}")  # fmt: skip
        if not (isinstance(self.observer, int | float) and 0 <= self.observer < np.inf):
            raise ConfigError(f"the drives law's observer must be a bandwidth >= 0 rad/s; got "
                              f"{self.observer!r}")  # fmt: skip
        if not isinstance(self.governor, bool | np.bool_):
            raise ConfigError(f"the drives law's governor must be true or false; got "
                              f"{self.governor!r}")  # fmt: skip
        if not (isinstance(self.governor_floor, int | float) and 0 < self.governor_floor <= 1):
            raise ConfigError(f"the drives law's governor_floor must be in (0, 1]; got "
                              f"{self.governor_floor!r}")  # fmt: skip
        for name in ("floor", "dwell", "rise", "rise_budget", "disturbance_bound",
                     "governor_rate", "governor_margin"):  # fmt: skip
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ConfigError(f"the drives law's {name} must be a finite number > 0; "
                                  f"got {value!r}")  # fmt: skip
        if not 0.0 < self.utilisation <= 1.0:
            raise ConfigError(f"the drives law's utilisation must be in (0, 1]; "
                              f"got {self.utilisation!r}")  # fmt: skip
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "cap", cap)

    def law_fields(self, robot: SerialChain, dt: float) -> tuple:
        """The LawData fields from ``follows_drives`` on, for ``robot``'s own drive data."""
        m = self.shape.shape[0]
        axes = np.vstack([self.shape, self.cap, np.full(m, self.floor),
                          np.full(m, self.disturbance_bound)])  # fmt: skip
        rows = drive_rows(robot)
        dwell = float(max(1, round(self.dwell / dt)))
        gain = -float(np.expm1(-self.observer * dt))  # 1 - exp(-L dt)
        rate = float(self.governor_rate) if self.governor else 0.0
        return (True, axes, rows, float(self.utilisation), dwell, 1.0 + self.rise,
                float(self.rise_budget), gain, 1.0 / dt, rate, float(self.governor_floor),
                float(self.governor_margin))  # fmt: skip


def drive_rows(robot: SerialChain) -> np.ndarray:
    """``robot``'s drive data as the kernels read them, (DRIVE_ROWS, n).

    Rows Km, R, i_max, V_max, the gear ratio, -i_max and a zero offset; a ConfigError for a
    robot without drives. A system's input limits (:class:`varigain.systems.ActuatorLimits`) give
    their own rows (:meth:`~varigain.systems.ActuatorLimits.room_rows`).
    """
    if robot.drives is None:
        raise ConfigError(f"the drives law needs drive data; robot {robot.name!r} has none")
    own = getattr(robot.drives, "room_rows", None)
    if own is not None:
        return own()
    rows = robot.drives.as_array()
    return np.vstack([rows, np.asarray(robot.gear, float), -rows[2], np.zeros(robot.dof)])


@njit(cache=True, inline="always")
def observe(axes, state, gain, inv_dt, xdot, i):
    """The disturbance estimate d^_i [m/s^2] at this sample (``docs/modelling.md`` §9.2).

    With the model exact the task acceleration is the commanded one, xdd = a; what the
    model misses adds d: xdd = a + d. The observer low-passes the residual of the last
    period, d^ <- d^ + gain ((xd_k - xd_{k-1}) / dt - a_{k-1} - d^), gain = 1 - exp(-L dt),
    and clips d^ at DMAX. Anti-windup: where the last sample's room was negative (the
    drives may have clipped, so a was not what the plant got) d^ holds.
    """
    prev = state[XD_PREV, i]
    d = state[DHAT, i]
    if prev == prev and state[ROOM_PREV, i] >= 0.0:  # not the first sample (NaN)
        d += gain * ((xdot - prev) * inv_dt - state[A_PREV, i] - d)
        bound = axes[DMAX, i]
        d = min(max(d, -bound), bound)
        state[DHAT, i] = d
    state[XD_PREV, i] = xdot
    return d


def no_room(n: int, m: int) -> tuple:
    """The LawData fields of a law that does not follow the drives."""
    return (False, np.zeros((AXIS_ROWS, m)), np.zeros((DRIVE_ROWS, n)), 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 1.0, 0.0)  # fmt: skip


def initial_state(kp: np.ndarray) -> np.ndarray:
    """The law's state at a run's start: k_max = inf, so the first sample takes k* at once."""
    state = np.zeros((STATE_ROWS, kp.shape[0]))
    state[KP] = kp
    state[KMAX] = np.inf
    state[XD_PREV] = np.nan
    state[RATE] = state[RATE_PREV] = 1.0
    return state
