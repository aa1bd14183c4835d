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
from varigain.models import SerialChain, model, planar2, puma560

__version__ = "0.1.0"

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
