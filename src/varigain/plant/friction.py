"""Joint friction of the plant (never of the controller: it is the paper's unmodelled dynamics).

Per joint, from motor-side data mapped through the gear (power balance: link torque = G times
motor torque, motor speed = G times joint speed):

    tau_f = G * (viscous_scale * B * G * qd + coulomb_scale * f_c(sigma)),
    sigma = sign(G) * tanh(qd / v_s),
    f_c = Tc+ * max(sigma, 0) - Tc- * min(sigma, 0)   (Tc- < 0 by Corke's convention),

so the viscous part is ``B G^2 qd`` and the Coulomb part tends to ``G Tc+`` or ``G Tc-`` as the
motor turns forward or backward. The sign function is replaced by ``tanh(qd / v_s)``: at
``v_s = 0.01 rad/s`` (default) the friction reaches 76 % of its Coulomb value at 0.01 rad/s and
99.9 % at 0.04 rad/s, far below the task's joint speeds (0.07 to 0.36 rad/s), while the slope
``|G| Tc / v_s`` stays small enough for the fixed-step integrator at the default step (see the
integrator's convergence test). Stiction (break-away above Coulomb) is not modelled.

The direction follows the motor (sign(G qd)), as the motor-side data mean. The Robotics Toolbox
for Python (``Link.friction``) scales Tc by |G| and picks Tc+ or Tc- by the sign of qd instead,
which swaps the two values on joints with a negative gear ratio (PUMA joints 1 and 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from varigain.errors import ConfigError
from varigain.numerics import tanh


@dataclass(frozen=True)
class Friction:
    """Scales and smoothing of the plant friction.

    Attributes:
        coulomb_scale: factor on the data sheet's Coulomb friction [-] (paper scenario: 0.03).
        viscous_scale: factor on the data sheet's viscous friction [-] (paper scenario: 0).
        velocity_scale: v_s of the smooth sign [rad/s].
    """

    coulomb_scale: float = 0.03
    viscous_scale: float = 0.0
    velocity_scale: float = 0.01

    def __post_init__(self) -> None:
        """Validate: scales finite and >= 0, velocity scale > 0."""
        for name in ("coulomb_scale", "viscous_scale"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0; got {value!r}")
        if not np.isfinite(self.velocity_scale) or self.velocity_scale <= 0:
            raise ConfigError(
                f"velocity_scale must be a finite number > 0 rad/s; got {self.velocity_scale!r}"
            )

    def as_array(self) -> np.ndarray:
        """(coulomb_scale, viscous_scale, velocity_scale) for the kernels."""
        return np.array([self.coulomb_scale, self.viscous_scale, self.velocity_scale])


@njit(cache=True, inline="always")
def friction_torque(gear, viscous, coulomb, params, qd, out):
    """Friction torque ``theta(qd)`` [N m] opposing the motion, written into ``out`` (n,).

    ``params`` is :meth:`Friction.as_array`; the other arrays are the chain's motor-side data.
    """
    cs = params[0]
    vs = params[1]
    v0 = params[2]
    for i in range(qd.shape[0]):
        G = gear[i]
        sigma = tanh(qd[i] / v0)
        if G < 0:
            sigma = -sigma
        fc = coulomb[i, 0] * max(sigma, 0.0) - coulomb[i, 1] * min(sigma, 0.0)
        out[i] = G * (vs * viscous[i] * G * qd[i] + cs * fc)
