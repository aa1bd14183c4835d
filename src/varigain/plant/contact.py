"""The environment of eq. (3): an elastic plane, force only while the tool penetrates it.

``f_m`` is the force the robot exerts on the environment (eq. 1 has ``+ J^T f_m`` on the load
side). With outward unit normal ``n`` and the plane through ``n . x = h``, the penetration is
``delta = n . x - h`` (negative inside the material) and

    f_m = (K_m delta + D_m d(delta)/dt) n + f_t      while delta < 0 and the bracket is < 0,
    f_t = mu |K_m delta + D_m d(delta)/dt| v_t / sqrt(|v_t|^2 + v_s^2),

where ``v_t`` is the tangential tool velocity (the robot drags the surface along), so the plane
pushes only and never pulls. The paper's plane is frictionless and undamped (mu = D_m = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from varigain.errors import ConfigError


@dataclass(frozen=True)
class PlaneContact:
    """An elastic plane in task coordinates.

    Attributes:
        normal: outward normal (normalised here), shape (m,).
        height: plane offset h along the normal [m] (``n . x = h`` on the surface).
        stiffness: K_m [N/m].
        damping: D_m [N s/m].
        friction: tangential friction coefficient mu [-].
        slip_velocity: v_s of the smooth tangential direction [m/s].
        enabled: True for contact; False (the default) is free motion, as in a scenario
            that does not enable its environment.
        linear_rows: how many of the task rows are positions (the first ones); None: all.
            A pose task's orientation rows feel no force from the plane (it pushes on the
            tool point, so it has no moment about it) and do not drag it: the normal is
            zero there and the drag's tangential velocity leaves them out.
    """

    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    height: float = 0.56
    stiffness: float = 1.0e4
    damping: float = 0.0
    friction: float = 0.0
    slip_velocity: float = 1e-3
    enabled: bool = False
    linear_rows: int | None = None

    def __post_init__(self) -> None:
        """Validate and normalise the normal."""
        n = np.array(self.normal, dtype=float)
        if n.ndim != 1 or not np.all(np.isfinite(n)) or not np.any(n):
            raise ConfigError(
                f"normal must be a finite non-zero vector; got {np.asarray(self.normal).tolist()}"
            )
        n = n / np.abs(n).max()  # first to order one, so that the norm cannot overflow
        n = n / np.linalg.norm(n)
        if self.linear_rows is not None:
            k = int(self.linear_rows)
            if not 1 <= k <= n.shape[0] or np.any(n[k:]):
                raise ConfigError(
                    f"linear_rows must be 1 to {n.shape[0]} with the normal zero beyond them; "
                    f"got {self.linear_rows!r} and normal {n.tolist()}"
                )
            object.__setattr__(self, "linear_rows", k)
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)
        for name in ("height", "stiffness", "damping", "friction", "slip_velocity"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ConfigError(f"{name} must be finite; got {value!r}")
            object.__setattr__(self, name, value)
        for name in ("stiffness", "damping", "friction"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0; got {getattr(self, name)!r}")
        if self.slip_velocity <= 0:
            raise ConfigError(f"slip_velocity must be > 0 m/s; got {self.slip_velocity!r}")

    def as_array(self) -> np.ndarray:
        """(enabled, height, K_m, D_m, mu, v_s, n..., linear rows) for the kernels."""
        head = [float(self.enabled), self.height, self.stiffness, self.damping, self.friction]
        rows = self.normal.shape[0] if self.linear_rows is None else self.linear_rows
        return np.concatenate([np.array(head + [self.slip_velocity]), self.normal, [rows]])

    def force(self, x: object, xd: object) -> np.ndarray:
        """Contact force f_m [N] at tool position x [m] and velocity xd [m/s]."""
        xv = np.asarray(x, dtype=float)
        out = np.zeros_like(xv)
        plane_force(self.as_array(), xv, np.asarray(xd, dtype=float), out)
        return out


@njit(cache=True, inline="always")
def plane_force(env, x, xd, out):
    """Contact force [N] of the plane described by ``env`` (:meth:`PlaneContact.as_array`)."""
    m = x.shape[0]
    for r in range(m):
        out[r] = 0.0
    if env[0] == 0.0:
        return
    # the normal is env[6:6 + m], read in place: a slice would cost the loop reference counting
    delta = -env[1]
    ddelta = 0.0
    for r in range(m):
        delta += env[6 + r] * x[r]
        ddelta += env[6 + r] * xd[r]
    if delta >= 0.0:
        return
    fn = env[2] * delta + env[3] * ddelta
    if fn >= 0.0:
        return
    for r in range(m):
        out[r] = fn * env[6 + r]
    if env[4] == 0.0:  # frictionless: skip the square root, on the loop's critical path
        return
    linear = int(env[6 + m])  # the position rows; a pose's orientation rows do not drag
    vt2 = 0.0
    for r in range(linear):
        vt2 += (xd[r] - ddelta * env[6 + r]) ** 2
    scale = env[4] * abs(fn) / np.sqrt(vt2 + env[5] ** 2)
    for r in range(linear):
        out[r] += scale * (xd[r] - ddelta * env[6 + r])
