"""A URDF's inertial data checked before Pinocchio reads them: numbers, finite, physical.

urdfdom (Pinocchio's URDF parser) reads a ``<mass value="1,5">`` or ``value="nan"`` without
complaint and makes the link massless or non-finite, so a typo would silently become another
robot. Here every ``<inertial>`` is read first and refused, naming the link and the
attribute, unless its mass and six inertia entries are plain decimal numbers, finite, the
mass not negative, and the inertia a physical one: positive semi-definite with principal
moments that satisfy the triangle inequality (each at most the sum of the other two; a rigid
body's always do). Expat, Python's XML parser, refuses entity expansion bombs.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np

from varigain.errors import ConfigError

#: A number as urdfdom reads one: an optional sign, digits with a point, an exponent.
_NUMBER = re.compile(r"^\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*$")
_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
#: Relative slack of the semi-definiteness and triangle tests (rounding in the file's digits).
TOLERANCE = 1e-9


def _number(text: str | None, where: str) -> float:
    if text is None:
        raise ConfigError(f"robot.urdf: {where} is missing; expected a number")
    if not _NUMBER.match(text):
        raise ConfigError(f"robot.urdf: {where} = {text!r} is not a number (expected a decimal "
                          "such as 1.5 or 2e-3, with a point, not a comma)")  # fmt: skip
    return float(text)


def check_inertials(text: str, file: str) -> None:
    """Refuse the URDF ``text`` (of ``file``) if any link's inertial data are not physical."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return  # not XML: Pinocchio's parser names the fault
    for link in root.iter("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_el = inertial.find("mass")
        if mass_el is not None:
            mass = _number(mass_el.get("value"), f"link {name!r}: <mass value>")
            if not np.isfinite(mass) or mass < 0:
                raise ConfigError(f"robot.urdf: link {name!r}: <mass value> must be a finite "
                                  f"number >= 0 kg; got {mass_el.get('value')!r}")  # fmt: skip
        inertia_el = inertial.find("inertia")
        if inertia_el is None:
            continue
        v = {k: _number(inertia_el.get(k), f"link {name!r}: <inertia {k}>") for k in _INERTIA}
        matrix = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                           [v["ixz"], v["iyz"], v["izz"]]])  # fmt: skip
        if not np.isfinite(matrix).all():
            raise ConfigError(f"robot.urdf: link {name!r}: <inertia> has a non-finite entry")
        moments = np.linalg.eigvalsh(matrix)
        slack = TOLERANCE * max(float(np.abs(moments).max()), 1e-300)
        if moments[0] < -slack:
            raise ConfigError(
                f"robot.urdf: link {name!r}: <inertia> is not positive semi-definite (principal "
                f"moments {', '.join(f'{m:.4g}' for m in moments)} kg m^2)"
            )
        if moments[2] > moments[0] + moments[1] + slack:
            raise ConfigError(
                f"robot.urdf: link {name!r}: <inertia> breaks the triangle inequality: its "
                f"largest principal moment {moments[2]:.4g} kg m^2 exceeds the sum of the "
                f"other two ({moments[0]:.4g} + {moments[1]:.4g}), which no rigid body does"
            )
