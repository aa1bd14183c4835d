"""Joint friction of the plant (never of the controller: it is the paper's unmodelled dynamics).

Per joint, from motor-side data mapped through the gear (power balance: link torque = G times
motor torque, motor speed = G times joint speed):

    tau_f = G * (viscous_scale * B * G * qd + coulomb_scale * f_c(sigma)),
    sigma = sign(G) * tanh(qd / v_s),
    f_c = Tc+ * max(sigma, 0) - Tc- * min(sigma, 0)   (Tc- < 0 by Corke's convention),

so the viscous part is ``B G^2 qd`` and the Coulomb part tends to ``G Tc+`` or ``G Tc-`` as the
motor turns forward or backward. Stiction (break-away above Coulomb) is not modelled.

The sign is smoothed as ``tanh(qd / v_s)`` with ``v_s = 1e-4 rad/s`` by default, so that the
friction is Coulomb friction at the speeds the joints really have: in the paper's steady
window the shoulder turns at only 0.003-0.008 rad/s and the elbow mostly below 0.02 rad/s, and
a scale of 0.01 rad/s (the first default) made them feel a viscous damper of tens of N m s/rad
instead. Measured on the paper scenario (``docs/modelling.md``): from 1e-3 to 1e-4 rad/s the
steady errors still move by up to 26 %, from 1e-4 to 1e-5 by at most 6 %, and the report's
convergence table checks this on every run. The integrator needs nothing more: at 1e-4 rad/s
the steepest slope ``|G| Tc / v_s`` over the joint inertia keeps RK4's step h lambda well
inside its stability region at the 1 ms control period, and one Runge-Kutta step per period
gives the same steady errors as sixteen to four digits.

``direction`` says which way picks Tc+ or Tc-. "motor" (default) follows the motor
(sign(G qd)), as the motor-side data mean. "joint" is the Robotics Toolbox for Python's
``Link.friction``: Tc scaled by |G| and picked by the sign of qd, which swaps the two values on
joints with a negative gear ratio (PUMA joints 1 and 3); the report measures what the choice
moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from varigain._numerics import tanh
from varigain.errors import ConfigError

#: Which way picks Tc+ or Tc- (module doc); the index is the kernels' code.
DIRECTIONS = ("motor", "joint")


@dataclass(frozen=True)
class Friction:
    """Scales and smoothing of the plant friction.

    Attributes:
        coulomb_scale: factor on the data sheet's Coulomb friction [-] (paper scenario: 0.03).
        viscous_scale: factor on the data sheet's viscous friction [-] (paper scenario: 0).
        velocity_scale: v_s of the smooth sign [rad/s].
        direction: "motor" (Tc+ or Tc- by the motor's direction) or "joint" (by the joint's,
            as the Robotics Toolbox does).
    """

    coulomb_scale: float = 0.03
    viscous_scale: float = 0.0
    velocity_scale: float = 1e-4
    direction: str = "motor"

    def __post_init__(self) -> None:
        """Validate: scales finite and >= 0, velocity scale > 0."""
        for name in ("coulomb_scale", "viscous_scale"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0; got {value!r}")
        if self.direction not in DIRECTIONS:
            raise ConfigError(
                f"direction must be one of {', '.join(DIRECTIONS)}; got {self.direction!r}"
            )
        if not np.isfinite(self.velocity_scale) or self.velocity_scale <= 0:
            raise ConfigError(
                f"velocity_scale must be a finite number > 0 rad/s; got {self.velocity_scale!r}"
            )

    def acts(self, viscous: np.ndarray, coulomb: np.ndarray) -> bool:
        """Whether the torque can be non-zero on a robot with these motor-side coefficients.

        The loop skips the friction where it cannot (a URDF without friction data, or zero
        scales): 28 smooth signs per sample, which cost the Panda's loop 4 % for nothing.
        """
        return bool(np.any(self.coulomb_scale * np.asarray(coulomb) != 0.0)
                    or np.any(self.viscous_scale * np.asarray(viscous) != 0.0))  # fmt: skip

    def as_array(self) -> np.ndarray:
        """(coulomb_scale, viscous_scale, velocity_scale, direction code) for the kernels."""
        return np.array([self.coulomb_scale, self.viscous_scale, self.velocity_scale,
                         DIRECTIONS.index(self.direction)])  # fmt: skip


@njit(cache=True, inline="always")
def friction_torque(gear, viscous, coulomb, params, qd, out):
    """Friction torque ``theta(qd)`` [N m] opposing the motion, written into ``out`` (n,).

    ``params`` is :meth:`Friction.as_array`; the other arrays are the chain's motor-side data.
    """
    cs = params[0]
    vs = params[1]
    v0 = params[2]
    by_joint = params[3] != 0.0
    for i in range(qd.shape[0]):
        G = gear[i]
        sigma = tanh(qd[i] / v0)
        if G < 0 and not by_joint:
            sigma = -sigma
        fc = coulomb[i, 0] * max(sigma, 0.0) - coulomb[i, 1] * min(sigma, 0.0)
        out[i] = G * vs * viscous[i] * G * qd[i] + (abs(G) if by_joint else G) * cs * fc
