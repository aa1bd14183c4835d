"""The impedance outer loop, eq. (5): A xdd_a + B xd_a + K x_a = f_m - f_d.

f_d is a desired contact force (``force_target``, zero by default: eq. (5) as printed). With a
target the filter settles where the measured force equals it, x_a = K^-1 (f_m - f_d) = 0, so
the reference bends until the robot presses with f_d: force tracking through the impedance.

The filter is discretised exactly for the control period under a zero-order hold on the
measured force: with state s = (x_a, xd_a), s' = F s + G f, F = [[0, I], [-A^-1 K, -A^-1 B]],
G = [0; A^-1], the update is s_{k+1} = Phi s_k + Gamma f_k with Phi = exp(F dt) and
Gamma = int_0^dt exp(F t) dt G, both from one matrix exponential of the augmented system.
The acceleration at sample k is xdd_a = A^-1 (f_k - B xd_a - K x_a), which feeds the current
force straight through into the reference acceleration xdd_o = xdd_d - xdd_a.

That acceleration is outside the saturating gains, so the bound of eq. (11) does not cover it
(``docs/modelling.md`` §2). With ``max_acceleration`` (a_b per axis) the filter clips it,
|xdd_a,i| <= a_b,i, and keeps its state consistent with what it reported: it is then driven by
the force that gives the clipped acceleration, f_in = A xdd_a + B xd_a + K x_a, instead of
f_m, so that x_a, xd_a and xdd_a stay the state and the derivatives of one filter (the same
exact update, under the held f_in). While no axis clips, f_in is f_m; with no bound (the
default) the filter is the paper's, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import expm

from varigain._numerics import ERROR_MODEL, FASTMATH, rounded
from varigain.errors import ConfigError


def _spd(name: str, value: object, m: int | None) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or (m is not None and arr.shape[0] != m):
        want = f"({m}, {m}) or ({m},)" if m else "(m, m) or (m,)"
        raise ConfigError(
            f"{name} must be a symmetric positive definite matrix of shape {want}; "
            f"got shape {np.shape(np.asarray(value, dtype=object))}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite; got {arr.tolist()}")
    if not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ConfigError(f"{name} must be symmetric; got {arr.tolist()}")
    if np.linalg.eigvalsh(arr).min() <= 0:
        raise ConfigError(
            f"{name} must be positive definite; got eigenvalues {rounded(np.linalg.eigvalsh(arr))}"
        )
    return arr


#: The desired impedance of the paper's Table 1 on every axis: A [kg], B [N s/m], K [N/m];
#: the default of a scenario that does not give its own.
TABLE1 = {"inertia": 1.0, "damping": 10.0, "stiffness": 25.0}


#: Slots of the filter's output maps (:attr:`DiscreteImpedance.maps`, (4, m, m)).
AINV, INERTIA, DAMPING, STIFFNESS = range(4)


@dataclass(frozen=True)
class Impedance:
    """Desired impedance: inertia A [kg], damping B [N s/m], stiffness K [N/m], each (m, m).

    Diagonal entries may be given as vectors. Table 1 of the paper: A = 1, B = 10, K = 25.
    ``max_acceleration``: the bound a_b on |xdd_a| per axis [m/s^2] (module doc), or None
    (the paper's filter, unbounded). ``force_target``: f_d [N] in task coordinates (module
    doc), or None for zero.
    """

    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    max_acceleration: np.ndarray | None = None
    force_target: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Validate: three SPD matrices of one size and a positive bound per axis."""
        a = _spd("impedance inertia A", self.inertia, None)
        m = a.shape[0]
        object.__setattr__(self, "inertia", a)
        object.__setattr__(self, "damping", _spd("impedance damping B", self.damping, m))
        object.__setattr__(self, "stiffness", _spd("impedance stiffness K", self.stiffness, m))
        if self.max_acceleration is not None:
            given = np.array(self.max_acceleration, dtype=float)
            if given.size not in (1, m) or not np.all(np.isfinite(given) & (given > 0)):
                raise ConfigError(
                    f"impedance max_acceleration must be {m} finite numbers > 0 m/s^2 (or one "
                    f"for every axis); got {rounded(given)}"
                )
            bound = np.broadcast_to(given.reshape(-1), (m,)).copy()
            object.__setattr__(self, "max_acceleration", bound)
        target = np.zeros(m) if self.force_target is None else np.array(self.force_target, float)
        if target.shape != (m,) or not np.all(np.isfinite(target)):
            raise ConfigError(f"impedance force_target must be {m} finite numbers [N]; got "
                              f"{rounded(np.asarray(target).reshape(-1))}")  # fmt: skip
        object.__setattr__(self, "force_target", target)

    @property
    def bound(self) -> np.ndarray:
        """a_b per axis [m/s^2] as the kernels read it: (m,), or empty when there is none."""
        if self.max_acceleration is None:
            return np.zeros(0)
        return np.array(self.max_acceleration)

    @property
    def dim(self) -> int:
        """Task dimension m."""
        return int(self.inertia.shape[0])

    def discretise(self, dt: float) -> DiscreteImpedance:
        """Exact zero-order-hold discretisation for the control period ``dt`` [s]."""
        m = self.dim
        ainv = np.linalg.inv(self.inertia)
        F = np.zeros((2 * m, 2 * m))
        F[:m, m:] = np.eye(m)
        F[m:, :m] = -ainv @ self.stiffness
        F[m:, m:] = -ainv @ self.damping
        aug = np.zeros((3 * m, 3 * m))
        aug[: 2 * m, : 2 * m] = F
        aug[m : 2 * m, 2 * m :] = ainv
        E = expm(aug * dt)
        return DiscreteImpedance(
            phi=np.ascontiguousarray(E[: 2 * m, : 2 * m]),
            gamma=np.ascontiguousarray(E[: 2 * m, 2 * m :]),
            maps=np.ascontiguousarray(
                np.stack([ainv, self.inertia, self.damping, self.stiffness])
            ),
            bound=self.bound,
            force_target=np.array(self.force_target, dtype=float),
        )


@dataclass(frozen=True)
class DiscreteImpedance:
    """The filter's update matrices for one control period (see the module doc)."""

    phi: np.ndarray  # (2m, 2m) state transition
    gamma: np.ndarray  # (2m, m) input matrix
    maps: np.ndarray  # (4, m, m): A^-1 [1/kg], A [kg], B [N s/m], K [N/m] (slots AINV ..)
    bound: np.ndarray  # (m,) a_b [m/s^2], or empty: no bound (a loop-invariant test, not a
    # comparison per axis and sample: measured, those cost 10 % of the loop)
    force_target: np.ndarray  # (m,) f_d [N]

    @property
    def ainv(self) -> np.ndarray:
        """A^-1 [1/kg]."""
        return self.maps[AINV]

    @property
    def damping(self) -> np.ndarray:
        """B [N s/m]."""
        return self.maps[DAMPING]

    @property
    def stiffness(self) -> np.ndarray:
        """K [N/m]."""
        return self.maps[STIFFNESS]


@njit(cache=True, inline="always")
def impedance_output(maps, state, f, fd, m, out, row):
    """X_a [m], xd_a [m/s], xdd_a [m/s^2] from the state, the measured force f and f_d [N].

    They go to rows ``row``, ``row + 1`` and ``row + 2`` of ``out`` (m columns): the law's
    record of a sample is one array, and a view of each of its rows would cost the loop
    reference counting. ``maps`` as :class:`DiscreteImpedance` holds them. A bound on xdd_a
    is applied after, by :func:`clip_acceleration`.
    """
    for i in range(m):
        out[row, i] = state[i]
        out[row + 1, i] = state[m + i]
    for j in range(m):  # the force left after damping and stiffness, f - f_d - B xd_a - K x_a
        b, k_ = 0.0, 0.0
        for k in range(m):
            b += maps[DAMPING, j, k] * state[m + k]
            k_ += maps[STIFFNESS, j, k] * state[k]
        out[row + 2, j] = f[j] - fd[j] - b - k_
    for i in range(m):  # A^-1 times it, x_a's row the scratch; x_a is restored below
        v = 0.0
        for j in range(m):
            v += maps[AINV, i, j] * out[row + 2, j]
        out[row, i] = v
    for i in range(m):
        out[row + 2, i] = out[row, i]
        out[row, i] = state[i]


# The bounded filter's kernels are called only when there is a bound, and never inlined: code
# for the bound inside the paper's filter, even where it never runs, cost 9 % of the loop
# (measured; the unbounded path is the paper's, instruction for instruction).
@njit(cache=True, fastmath=FASTMATH, error_model=ERROR_MODEL)
def clip_acceleration(bound, xdda):
    """Clip xdd_a to +-a_b in place (NaN passes through to the loop's guards)."""
    for i in range(xdda.shape[0]):
        if xdda[i] > bound[i]:
            xdda[i] = bound[i]
        elif xdda[i] < -bound[i]:
            xdda[i] = -bound[i]


# the flags of its callers, for a call of its own
@njit(cache=True, inline="always", fastmath=FASTMATH, error_model=ERROR_MODEL)
def impedance_update(phi, gamma, state, f, scratch, m):
    """S <- Phi s + Gamma f, in place, for m task rows (``scratch`` at least 2m long).

    m is given, not read from the arrays: the loop compiled for a robot passes its constant,
    and the 2m-by-3m product unrolls (measured on the Panda: 3 % of its sample).
    """
    for i in range(2 * m):
        acc = 0.0
        for j in range(2 * m):
            acc += phi[i, j] * state[j]
        for j in range(m):
            acc += gamma[i, j] * f[j]
        scratch[i] = acc
    for i in range(2 * m):
        state[i] = scratch[i]


@njit(cache=True, fastmath=FASTMATH, error_model=ERROR_MODEL)
def bounded_update(phi, gamma, maps, bound, state, f, scratch):
    """S <- Phi s + Gamma f_in for a filter with a bound; ``scratch`` of size 5m, no allocation.

    f_in is the force that gives the clipped acceleration (module doc):
    f + A (clip(xdd) - xdd) with xdd = A^-1 (f - B xd_a - K x_a), as :func:`impedance_output`
    and :func:`clip_acceleration` compute it.
    """
    n = state.shape[0]
    m = f.shape[0]
    f_in, xdda, clipped = scratch[n : n + m], scratch[n + m : n + 2 * m], scratch[n + 2 * m :]
    for j in range(m):
        v = f[j]
        for k in range(m):
            v -= maps[DAMPING, j, k] * state[m + k] + maps[STIFFNESS, j, k] * state[k]
        f_in[j] = v
    for i in range(m):
        xdda[i] = 0.0
        for j in range(m):
            xdda[i] += maps[AINV, i, j] * f_in[j]
        clipped[i] = xdda[i]
    clip_acceleration(bound, clipped)
    for j in range(m):
        v = f[j]
        for k in range(m):
            v += maps[INERTIA, j, k] * (clipped[k] - xdda[k])
        f_in[j] = v
    impedance_update(phi, gamma, state, f_in, scratch, m)
