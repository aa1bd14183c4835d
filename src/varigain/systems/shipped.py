"""The systems varigain ships beyond arms (:mod:`varigain.systems.examples`), by name.

Each is made the way a user's would be: its functions loaded from its file
(:func:`varigain.systems.functions.load_file`), then checked (:class:`System`). Their numbers
are illustrative, chosen for these examples; none is a product's data sheet.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from varigain.systems.functions import load_file
from varigain.systems.model import ActuatorLimits, System

_HERE = Path(__file__).resolve().parent / "examples"


#: The shipped systems' coordinates and one line each, so that a listing need not build them
#: (building one checks and compiles its functions: seconds).
SUMMARIES: dict[str, tuple[int, str]] = {
    "spacecraft": (3, "rigid spacecraft attitude, modified Rodrigues parameters, 3 torques"),
    "maglev": (1, "magnetic levitation of a ball, force k i^2 / z^2, 0 <= i <= 2 A"),
    "fivebar": (2, "planar five-bar parallel linkage, its end point the output, 2 motors"),
}


def spacecraft() -> System:
    """A small spacecraft's attitude (MRPs) with three body torques of at most 0.1 N m.

    Inertia about the body axes (kg m^2): 4.0, 5.0, 3.0 on the diagonal, products 0.1, 0.05
    and -0.08 (illustrative: a microsatellite of some 50 kg).
    """
    return System(
        name="spacecraft",
        functions=load_file(_HERE / "spacecraft.py"),
        params=np.array([4.0, 5.0, 3.0, 0.1, 0.05, -0.08]),
        coordinates=("sigma1", "sigma2", "sigma3"),
        outputs=("sigma1", "sigma2", "sigma3"),
        limits=ActuatorLimits.symmetric([0.1, 0.1, 0.1]),
        # MRPs: |sigma| < 1 is less than half a turn either way; the checks sample inside it
        joint_limits=np.tile([-0.9, 0.9], (3, 1)),
        home=np.zeros(3),
        units={"coordinate": "-", "output": "-", "input": "N m"},
        description=SUMMARIES["spacecraft"][1],
    )


def maglev() -> System:
    """A 50 g steel ball held 10 mm below a magnet at 1 A, the coil limited to 2 A.

    k = m g z0^2 / i0^2 = 0.05 kg * 9.81 m/s^2 * (0.01 m)^2 / (1 A)^2 = 4.905e-5 N m^2/A^2, so
    that 1 A holds the ball at z0 = 10 mm (illustrative numbers).
    """
    m, g, z0, i0, i_max = 0.05, 9.81, 0.01, 1.0, 2.0
    return System(
        name="maglev",
        functions=load_file(_HERE / "maglev.py"),
        params=np.array([m, g, m * g * z0**2 / i0**2]),
        coordinates=("z",),
        outputs=("z",),
        limits=ActuatorLimits(np.array([0.0]), np.array([i_max**2])),
        joint_limits=np.array([[0.002, 0.025]]),  # the magnet's face, and where it lets go
        home=np.array([z0]),
        units={"coordinate": "m", "output": "m", "input": "A^2"},
        description=SUMMARIES["maglev"][1],
    )


def fivebar() -> System:
    """A planar five-bar linkage in a horizontal plane, its motors limited to 2 N m.

    Base joints 0.2 m apart, proximal links 0.2 m, distal links 0.25 m; each proximal link
    and its motor 0.01 kg m^2 about its joint, the end effector and distal links a 0.5 kg
    point at P; no gravity (illustrative numbers, of the size of a desktop five-bar). The
    region: q1 in [1.4, 2.4] rad and q2 in [0.74, 1.74] rad, its mirror, where the branch
    above E1 E2 exists and has neither singularity (J's condition number at most 7.2 on a
    grid of 81 x 81 states; a box 0.1 rad wider reaches 1600, or leaves the branch).
    """
    return System(
        name="fivebar",
        functions=load_file(_HERE / "fivebar.py"),
        params=np.array([0.2, 0.2, 0.25, 0.01, 0.5, 0.0]),
        coordinates=("q1", "q2"),
        outputs=("x", "y"),
        limits=ActuatorLimits.symmetric([2.0, 2.0]),
        joint_limits=np.array([[1.4, 2.4], [0.74, 1.74]]),
        home=np.array([2.0, np.pi - 2.0]),
        units={"coordinate": "rad", "output": "m", "input": "N m"},
        description=SUMMARIES["fivebar"][1],
    )


#: The shipped systems by name.
SYSTEMS: dict[str, Callable[[], System]] = {
    "spacecraft": spacecraft,
    "maglev": maglev,
    "fivebar": fivebar,
}
