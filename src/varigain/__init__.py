"""varigain: Cartesian inverse-dynamics control with saturating (tanh-shaped) PD gains.

The controller of "Robot control with inverse dynamics and non-linear gains": an inner loop of
inverse dynamics in Cartesian space (eq. 4) whose PD gains saturate with the error (eqs. 7-10),
and an outer impedance loop (eq. 5) that bends the reference with the measured contact force.
"""

from varigain.errors import (
    ConfigError,
    SimulationError,
    SingularityError,
    UnreachableError,
    VarigainError,
)

__version__ = "0.1.0"

#: Names served from :mod:`varigain.robots` on first use, so that importing the package (the
#: command's entry point does) loads neither NumPy nor numba.
_FROM_ROBOTS = ("SerialChain", "model", "planar2", "puma560")


def __getattr__(name: str) -> object:
    """The robots' API on first use (PEP 562)."""
    if name in _FROM_ROBOTS:
        from varigain import robots

        return getattr(robots, name)
    raise AttributeError(f"module 'varigain' has no attribute {name!r}")


__all__ = [
    "ConfigError",
    "SerialChain",
    "SimulationError",
    "SingularityError",
    "UnreachableError",
    "VarigainError",
    "__version__",
    "model",
    "planar2",
    "puma560",
]
