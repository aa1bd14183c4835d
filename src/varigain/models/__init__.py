"""Robots as data, and their compiled kinematics and dynamics."""

from varigain.models.chain import Drives, DynamicsTerms, OperationalSpaceTerms, SerialChain
from varigain.models.planar2 import planar2
from varigain.models.puma560 import puma560
from varigain.models.registry import MODELS, model

__all__ = [
    "MODELS",
    "Drives",
    "DynamicsTerms",
    "OperationalSpaceTerms",
    "SerialChain",
    "model",
    "planar2",
    "puma560",
]
