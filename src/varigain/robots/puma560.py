"""The 3-dof PUMA 560 of the paper: waist, shoulder, elbow; wrist locked and lumped into link 3.

Data sources (``docs/modelling.md`` §4):

* S1: petercorke/robotics-toolbox-python ``roboticstoolbox/models/DH/Puma560.py``
  ("params of 8/95", Corke & Armstrong-Helouvry, ICRA 1994);
* S2: petercorke/robotics-toolbox-matlab ``models/mdl_puma560.m`` (base on the shoulder axis,
  d1 = 0, and the joint limits used here);
* S3: petercorke/RVC3-python ``RVC3/models/vloop.py`` (joint-2 motor: Km = 0.228 N m/A,
  peak motor torque 0.9 N m).

The armature resistance R = 2.0 ohm and the 40 V supply are assumptions of
``docs/modelling.md`` §5 (R 1.6 to 2.1 ohm is recalled from the literature, unverified).
"""

from __future__ import annotations

import numpy as np

from varigain.errors import ConfigError
from varigain.robots.chain import Drives, SerialChain

_DEG = np.pi / 180.0

# Standard DH rows (theta_offset, d, a, alpha) of joints 1..6 [rad, m, m, rad]; S1 = S2 except
# d1, which is 0 here (S2: base frame on the shoulder axis).
DH6 = np.array(
    [
        [0.0, 0.0, 0.0, np.pi / 2],
        [0.0, 0.0, 0.4318, 0.0],
        [0.0, 0.15005, 0.0203, -np.pi / 2],
        [0.0, 0.4318, 0.0, np.pi / 2],
        [0.0, 0.0, 0.0, -np.pi / 2],
        [0.0, 0.0, 0.0, 0.0],
    ]
)
# Link masses [kg], COMs in link frames [m], principal inertias about the COM [kg m^2] (S1).
MASS6 = np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09])
COM6 = np.array(
    [
        [0.0, 0.0, 0.0],
        [-0.3638, 0.006, 0.2275],
        [-0.0203, -0.0141, 0.070],
        [0.0, 0.019, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.032],
    ]
)
INERTIA_DIAG6 = np.array(
    [
        [0.0, 0.35, 0.0],
        [0.13, 0.524, 0.539],
        [0.066, 0.086, 0.0125],
        [1.8e-3, 1.3e-3, 1.8e-3],
        [0.3e-3, 0.4e-3, 0.3e-3],
        [0.15e-3, 0.15e-3, 0.04e-3],
    ]
)
# Motor side drive data of joints 1..3 (S1): rotor inertia Jm [kg m^2], gear ratio G [-],
# viscous friction B [N m s/rad], Coulomb friction (Tc+, Tc-) [N m].
JM3 = np.array([200e-6, 200e-6, 200e-6])
GEAR3 = np.array([-62.6111, 107.815, -53.7063])
VISCOUS3 = np.array([1.48e-3, 0.817e-3, 1.38e-3])
COULOMB3 = np.array([[0.395, -0.435], [0.126, -0.071], [0.132, -0.105]])
# Joint limits [rad] (S2).
LIMITS3 = np.array([[-160.0, 160.0], [-45.0, 225.0], [-225.0, 45.0]]) * _DEG
# The wrist's motor side data, joints 4..6 (S1), as JM3 .. COULOMB3 above.
JM_WRIST = np.array([33e-6, 33e-6, 33e-6])
GEAR_WRIST = np.array([76.0364, 71.923, 76.686])
VISCOUS_WRIST = np.array([71.2e-6, 82.6e-6, 36.7e-6])
COULOMB_WRIST = np.array([[11.2e-3, -16.9e-3], [9.26e-3, -14.5e-3], [3.96e-3, -10.5e-3]])
# Wrist joint limits [rad] (S1 qlim).
LIMITS_WRIST = np.array([[-110.0, 170.0], [-100.0, 100.0], [-266.0, 266.0]]) * _DEG
# Drives: Km (S3, assumed equal for joints 1..3), R (assumed), i_max = 0.9 N m / Km (S3),
# V_max (assumed 40 V supply; S3 back-EMF at the 165 rad/s motor speed limit is 37.6 V).
KM = 0.228
RESISTANCE = 2.0
CURRENT_LIMIT = 0.9 / KM
VOLTAGE_LIMIT = 40.0


def _dh_transform(row: np.ndarray, q: float) -> np.ndarray:
    th, d, a, al = q + row[0], row[1], row[2], row[3]
    ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def lumped_link3() -> tuple[float, np.ndarray, np.ndarray]:
    """Links 3..6 with q4 = q5 = q6 = 0 as one rigid body in frame 3.

    Returns:
        mass [kg], COM in frame 3 [m], inertia about the COM with frame-3 axes [kg m^2].
    """
    T = np.eye(4)
    masses, coms, tensors = [MASS6[2]], [COM6[2]], [np.diag(INERTIA_DIAG6[2])]
    for j in (3, 4, 5):
        T = T @ _dh_transform(DH6[j], 0.0)
        masses.append(MASS6[j])
        coms.append(T[:3, :3] @ COM6[j] + T[:3, 3])
        tensors.append(T[:3, :3] @ np.diag(INERTIA_DIAG6[j]) @ T[:3, :3].T)
    m = float(np.sum(masses))
    c = np.sum([mj * cj for mj, cj in zip(masses, coms, strict=True)], axis=0) / m
    inertia = np.zeros((3, 3))
    for mj, cj, Ij in zip(masses, coms, tensors, strict=True):
        d = cj - c
        inertia += Ij + mj * (d @ d * np.eye(3) - np.outer(d, d))
    return m, c, inertia


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def wrist_centre_ik(chain: SerialChain, x: np.ndarray, arm: str, elbow: str) -> np.ndarray:
    """Closed-form wrist-centre IK (Paul & Zhang 1986, as coded in S1 ``ikine_a``).

    Args:
        chain: the PUMA chain (its DH data are read, d1 is subtracted from z).
        x: wrist-centre position in the base frame [m], (3,); or (s, 3), a point a row.
        arm: "right" or "left".
        elbow: "up" or "down".

    Returns:
        (q1, q2, q3) [rad], wrapped to [-pi, pi), of the shape of ``x``. Raises for the first
        point out of reach.
    """
    if arm not in ("right", "left"):
        raise ConfigError(f"arm must be 'right' or 'left'; got {arm!r}")
    if elbow not in ("up", "down"):
        raise ConfigError(f"elbow must be 'up' or 'down'; got {elbow!r}")
    d1, a2 = _dh(chain)[0, 1], _dh(chain)[1, 2]
    d3, a3 = _dh(chain)[2, 1], _dh(chain)[2, 2]
    d4 = chain.tool[2]
    xs = np.atleast_2d(x)
    px, py, pz = xs[:, 0], xs[:, 1], xs[:, 2] - d1
    r = np.hypot(px, py)
    near = np.flatnonzero(~(r >= abs(d3)))
    if near.size:
        k = int(near[0])
        raise chain.unreachable(
            xs[k],
            f"its distance {r[k]:.4f} m from the waist axis is less than the shoulder offset"
            f" d3 = {abs(d3):.4f} m",
        )
    n1 = 1.0 if arm == "right" else -1.0
    if n1 > 0:
        q1 = np.arctan2(py, px) + np.arcsin(d3 / r)
    else:
        q1 = np.arctan2(py, px) + np.pi - np.arcsin(d3 / r)
    v = px * np.cos(q1) + py * np.sin(q1)
    rho = np.hypot(v, pz)
    with np.errstate(divide="ignore", invalid="ignore"):  # rho = 0: cos_psi inf, refused below
        cos_psi = np.where(rho > 0, (a2**2 - d4**2 - a3**2 + v**2 + pz**2) / (2.0 * a2 * rho),
                           np.inf)  # fmt: skip
    far = np.flatnonzero(~((cos_psi >= -1.0) & (cos_psi <= 1.0)))
    if far.size:
        why = "the elbow cannot span the shoulder-to-wrist distance"
        raise chain.unreachable(xs[int(far[0])], why)
    n2 = -n1 if elbow == "up" else n1
    q2 = np.arctan2(pz, v) + n2 * np.arccos(cos_psi)
    num = np.cos(q2) * v + np.sin(q2) * pz - a2
    den = np.cos(q2) * pz - np.sin(q2) * v
    q3 = np.arctan2(a3, d4) - np.arctan2(num, den)
    q = _wrap(np.stack([q1, q2, q3], axis=1))
    return q[0] if np.ndim(x) == 1 else q


def _drives(n: int) -> Drives:
    """``n`` of the arm's DC drives (KM, RESISTANCE, CURRENT_LIMIT, VOLTAGE_LIMIT above)."""
    return Drives(torque_constant=np.full(n, KM), resistance=np.full(n, RESISTANCE),
                  current_limit=np.full(n, CURRENT_LIMIT),
                  voltage_limit=np.full(n, VOLTAGE_LIMIT))  # fmt: skip


def puma560() -> SerialChain:
    """The 3-dof PUMA 560 of ``docs/modelling.md`` §4 (links 4-6 lumped into link 3)."""
    m3, c3, inertia3 = lumped_link3()
    inertia = np.array([np.diag(INERTIA_DIAG6[0]), np.diag(INERTIA_DIAG6[1]), inertia3])
    return SerialChain(
        name="puma560",
        dh=DH6[:3],
        mass=np.array([MASS6[0], MASS6[1], m3]),
        com=np.array([COM6[0], COM6[1], c3]),
        link_inertia=inertia,
        motor_inertia=JM3,
        gear=GEAR3,
        viscous=VISCOUS3,
        coulomb=COULOMB3,
        joint_limits=LIMITS3,
        gravity_vector=np.array([0.0, 0.0, -9.81]),
        # wrist centre: origin of frame 4 = frame 3 shifted by d4 along z3 (S1 DH row 4)
        tool=np.array([0.0, 0.0, DH6[3, 1]]),
        drives=_drives(3),
        ik=wrist_centre_ik,
        description="PUMA 560, waist/shoulder/elbow, wrist locked and lumped into link 3, "
        "base frame on the shoulder axis",
    )


def _dh(chain: SerialChain) -> np.ndarray:
    """The chain's DH rows (its closed-form IK is written in them)."""
    if chain.dh is None:
        raise ConfigError(f"{chain.name}: the closed-form inverse kinematics needs DH rows")
    return chain.dh


def puma560_6() -> SerialChain:
    """The PUMA 560 with all six joints, its wrist included (``docs/modelling.md`` §4).

    Links, motors and limits of joints 4..6 from S1; the tool point is the wrist centre's
    flange offset, the origin of frame 6. The wrist motors' electrical data are not in
    S1..S3: their drives are assumed to be the arm's (K_m, R, i_max, V_max), an assumption
    that matters little (the wrist carries 1.25 kg and its gears are about 75:1).
    """
    return SerialChain(
        name="puma560-6",
        dh=DH6,
        mass=MASS6,
        com=COM6,
        link_inertia=np.array([np.diag(d) for d in INERTIA_DIAG6]),
        motor_inertia=np.concatenate([JM3, JM_WRIST]),
        gear=np.concatenate([GEAR3, GEAR_WRIST]),
        viscous=np.concatenate([VISCOUS3, VISCOUS_WRIST]),
        coulomb=np.concatenate([COULOMB3, COULOMB_WRIST]),
        joint_limits=np.concatenate([LIMITS3, LIMITS_WRIST]),
        gravity_vector=np.array([0.0, 0.0, -9.81]),
        tool=np.zeros(3),
        drives=_drives(6),  # the wrist's assumed the arm's (docstring)
        description="PUMA 560, all six joints (wrist active), base frame on the shoulder axis",
    )
