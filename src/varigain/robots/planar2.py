"""A two-link planar arm in a vertical plane: the textbook reference with closed-form dynamics.

Point-mass-free links: each link is a uniform slender rod (mass m_i, length l_i) with its centre
of mass at l_i / 2 and inertia m_i l_i^2 / 12 about the COM (Spong, Hutchinson & Vidyasagar,
"Robot Modeling and Control", 2006, section 7.4.1, example 7.4.1 with l_ci = l_i / 2).
The plane is x-y of the base frame and gravity points along -y.

The arm is direct-drive (G = 1) with illustrative DC motors, so that scenarios can simulate it
like any other robot: Km = 1 N m/A, R = 1 ohm, 60 A and 200 V, and illustrative Coulomb joint
friction of 2 N m (joint 1) and 1 N m (joint 2), symmetric, about a tenth of the gravity load
at the shoulder: the controller does not know it, so a scenario on this arm has unmodelled
dynamics as the paper's has (scale it with ``plant.friction.coulomb_scale``; 0 leaves only the
zero-order hold's residual). These numbers are not from a data sheet; they only make the arm
a meaningful test of the controller.
"""

from __future__ import annotations

import numpy as np

from varigain.errors import ConfigError
from varigain.robots.chain import Drives, SerialChain


def planar2(
    lengths: tuple[float, float] = (1.0, 0.8),
    masses: tuple[float, float] = (2.0, 1.5),
    g0: float = 9.81,
) -> SerialChain:
    """The two-link planar arm; lengths [m], masses [kg], gravity g0 [m/s^2] along -y."""
    l1, l2 = lengths
    m1, m2 = masses
    if min(l1, l2) <= 0 or min(m1, m2) <= 0:
        raise ConfigError(f"lengths and masses must be positive; got {lengths}, {masses}")

    def rod(m: float, length: float) -> np.ndarray:
        # slender rod along the link's x axis, about its COM; small 1e-6 kg m^2 about x keeps
        # the tensor positive definite without touching the planar dynamics
        return np.diag([1e-6, m * length**2 / 12.0, m * length**2 / 12.0])

    return SerialChain(
        name="planar2",
        dh=np.array([[0.0, 0.0, l1, 0.0], [0.0, 0.0, l2, 0.0]]),
        mass=np.array([m1, m2]),
        # DH frame i sits at the far end of link i, x along the link: COM at -l_i / 2
        com=np.array([[-l1 / 2, 0.0, 0.0], [-l2 / 2, 0.0, 0.0]]),
        link_inertia=np.array([rod(m1, l1), rod(m2, l2)]),
        motor_inertia=np.zeros(2),
        gear=np.ones(2),
        viscous=np.zeros(2),
        coulomb=np.array([[2.0, -2.0], [1.0, -1.0]]),  # [N m] Tc+, Tc- (illustrative)
        joint_limits=np.array([[-np.pi, np.pi], [-np.pi, np.pi]]),
        gravity_vector=np.array([0.0, -g0, 0.0]),
        tool=np.zeros(3),
        workspace_axes=(0, 1),
        drives=Drives(
            torque_constant=np.ones(2),
            resistance=np.ones(2),
            current_limit=np.full(2, 60.0),
            voltage_limit=np.full(2, 200.0),
        ),
        ik=_planar_ik,
        description="two-link planar arm in a vertical plane (textbook reference)",
    )


def _planar_ik(chain: SerialChain, x: np.ndarray, arm: str, elbow: str) -> np.ndarray:
    """Closed-form IK of ``x`` (2,), or of each row of ``x`` (s, 2) [m].

    ``elbow`` "up" takes q2 < 0, "down" q2 > 0; ``arm`` is ignored. Raises for the first point
    out of reach.
    """
    if elbow not in ("up", "down"):
        raise ConfigError(f"elbow must be 'up' or 'down'; got {elbow!r}")
    l1, l2 = _dh(chain)[0, 2], _dh(chain)[1, 2]
    xs = np.atleast_2d(x)
    c2 = (xs[:, 0] ** 2 + xs[:, 1] ** 2 - l1**2 - l2**2) / (2 * l1 * l2)
    far = np.flatnonzero(~((c2 >= -1.0) & (c2 <= 1.0)))
    if far.size:
        why = "the distance from the base is outside |l1 - l2| .. l1 + l2"
        raise chain.unreachable(xs[int(far[0])], why)
    q2 = np.arccos(c2) * (-1.0 if elbow == "up" else 1.0)
    q1 = np.arctan2(xs[:, 1], xs[:, 0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q = np.stack([q1, q2], axis=1)
    return q[0] if np.ndim(x) == 1 else q


def _dh(chain: SerialChain) -> np.ndarray:
    """The chain's DH rows (its closed-form IK is written in them)."""
    if chain.dh is None:
        raise ConfigError(f"{chain.name}: the closed-form inverse kinematics needs DH rows")
    return chain.dh
