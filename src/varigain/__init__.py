"""varigain: Cartesian inverse-dynamics control with saturating (tanh-shaped) PD gains.

The controller of "Robot control with inverse dynamics and non-linear gains": an inner loop of
inverse dynamics in Cartesian space (eq. 4) whose PD gains saturate with the error (eqs. 7-10),
and an outer impedance loop (eq. 5) that bends the reference with the measured contact force.
"""

from typing import TYPE_CHECKING

from varigain.errors import (
    ConfigError,
    SimulationError,
    SingularityError,
    UnreachableError,
    VarigainError,
)

__version__ = "0.1.0"

if TYPE_CHECKING:  # the same names as _API, for type checkers and the API pages
    from varigain.analysis.metrics import streamed_summary as streamed_summary
    from varigain.analysis.metrics import summary as summary
    from varigain.control.controller import Controller as Controller
    from varigain.design import DesignSpec as DesignSpec
    from varigain.plant.plant import Plant as Plant
    from varigain.robots import SerialChain as SerialChain
    from varigain.robots import model as model
    from varigain.robots.planar2 import planar2 as planar2
    from varigain.robots.puma560 import puma560 as puma560
    from varigain.scenario import Experiment as Experiment
    from varigain.scenario import apply_overrides as apply_overrides
    from varigain.scenario import load_document as load_document
    from varigain.scenario.build import build as build
    from varigain.sim.external import simulate_external as simulate_external
    from varigain.sim.result import Result as Result
    from varigain.sim.settings import Settings as Settings
    from varigain.sim.simulate import simulate as simulate
    from varigain.sim.step import ControllerStep as ControllerStep
    from varigain.systems import ActuatorLimits as ActuatorLimits
    from varigain.systems import System as System
    from varigain.tasks import PoseTask as PoseTask
    from varigain.tasks import PositionTask as PositionTask

#: The public API: each name and the module it lives in, imported on first use (PEP 562),
#: so that importing the package (the command's entry point does) loads neither NumPy nor
#: numba. Everything else is reachable by its module path, with no promise of stability;
#: the design and the sweep are their packages' functions (``varigain.design.design``,
#: ``varigain.sweep.sweep``), since a package's name cannot also be a function's.
_API = {
    "SerialChain": "varigain.robots",
    "model": "varigain.robots",
    "planar2": "varigain.robots",
    "puma560": "varigain.robots",
    "PositionTask": "varigain.tasks",
    "PoseTask": "varigain.tasks",
    "Experiment": "varigain.scenario",
    "build": "varigain.scenario",
    "load_document": "varigain.scenario",
    "apply_overrides": "varigain.scenario",
    "Controller": "varigain.control.controller",
    "Plant": "varigain.plant.plant",
    "Settings": "varigain.sim.settings",
    "Result": "varigain.sim.result",
    "simulate": "varigain.sim.simulate",
    "ControllerStep": "varigain.sim.step",
    "simulate_external": "varigain.sim.external",
    "summary": "varigain.analysis.metrics",
    "streamed_summary": "varigain.analysis.metrics",
    "DesignSpec": "varigain.design",
    "System": "varigain.systems",
    "ActuatorLimits": "varigain.systems",
}


def __getattr__(name: str) -> object:
    """The API's names on first use (PEP 562)."""
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'varigain' has no attribute {name!r}")


__all__ = [
    "ConfigError",
    "SimulationError",
    "SingularityError",
    "UnreachableError",
    "VarigainError",
    "__version__",
    *_API,
]
