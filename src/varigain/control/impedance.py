"""The impedance outer loop, eq. (5): A xdd_a + B xd_a + K x_a = f_m.

The filter is discretised exactly for the control period under a zero-order hold on the
measured force: with state s = (x_a, xd_a), s' = F s + G f, F = [[0, I], [-A^-1 K, -A^-1 B]],
G = [0; A^-1], the update is s_{k+1} = Phi s_k + Gamma f_k with Phi = exp(F dt) and
Gamma = int_0^dt exp(F t) dt G, both from one matrix exponential of the augmented system.
The acceleration at sample k is xdd_a = A^-1 (f_k - B xd_a - K x_a), which feeds the current
force straight through into the reference acceleration xdd_o = xdd_d - xdd_a.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import expm

from varigain.errors import ConfigError
from varigain.numerics import rounded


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


@dataclass(frozen=True)
class Impedance:
    """Desired impedance: inertia A [kg], damping B [N s/m], stiffness K [N/m], each (m, m).

    Diagonal entries may be given as vectors. Table 1 of the paper: A = 1, B = 10, K = 25.
    """

    inertia: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray

    def __post_init__(self) -> None:
        """Validate: three SPD matrices of one size."""
        a = _spd("impedance inertia A", self.inertia, None)
        m = a.shape[0]
        object.__setattr__(self, "inertia", a)
        object.__setattr__(self, "damping", _spd("impedance damping B", self.damping, m))
        object.__setattr__(self, "stiffness", _spd("impedance stiffness K", self.stiffness, m))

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
            ainv=ainv,
            damping=self.damping.copy(),
            stiffness=self.stiffness.copy(),
        )


@dataclass(frozen=True)
class DiscreteImpedance:
    """The filter's update matrices for one control period (see the module doc)."""

    phi: np.ndarray
    gamma: np.ndarray
    ainv: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray


@njit(cache=True, inline="always")
def impedance_output(ainv, damping, stiffness, state, f, xa, xda, xdda):
    """Current x_a [m], xd_a [m/s], xdd_a [m/s^2] from the state and the measured force [N]."""
    m = f.shape[0]
    for i in range(m):
        xa[i] = state[i]
        xda[i] = state[m + i]
    for j in range(m):  # the force left after damping and stiffness, f - B xd_a - K x_a
        xdda[j] = f[j] - sum_row(damping, j, xda) - sum_row(stiffness, j, xa)
    for i in range(m):
        xa[i] = 0.0  # scratch for A^-1 (f - B xd_a - K x_a); x_a is restored below
        for j in range(m):
            xa[i] += ainv[i, j] * xdda[j]
    for i in range(m):
        xdda[i] = xa[i]
        xa[i] = state[i]


@njit(cache=True, inline="always")
def sum_row(A, j, v):
    """(A v)_j."""
    s = 0.0
    for k in range(v.shape[0]):
        s += A[j, k] * v[k]
    return s


@njit(cache=True)
def impedance_update(phi, gamma, state, f, scratch):
    """S <- Phi s + Gamma f, in place (``scratch`` has the size of ``state``)."""
    n = state.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += phi[i, j] * state[j]
        for j in range(f.shape[0]):
            acc += gamma[i, j] * f[j]
        scratch[i] = acc
    for i in range(n):
        state[i] = scratch[i]
