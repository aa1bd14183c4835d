"""Beyond arms: the paper's controller for any fully actuated second-order system.

A user writes the model as plain Python functions (:data:`SIGNATURES`), in a file of their own
or in a session; :class:`System` checks them and the loop compiled for it runs the same law,
gains, impedance and plant integration as the arms' (:mod:`varigain.sim.loop`).
"""

from varigain.systems.functions import SIGNATURES, Functions, functions_of, load_file
from varigain.systems.model import ActuatorLimits, OutputTask, System, check_model

__all__ = [
    "SIGNATURES",
    "ActuatorLimits",
    "Functions",
    "OutputTask",
    "System",
    "check_model",
    "functions_of",
    "load_file",
]
