"""Robots as data, and their compiled kinematics and dynamics."""

from varigain.robots.chain import Drives, DynamicsTerms, SerialChain
from varigain.robots.planar2 import planar2
from varigain.robots.puma560 import puma560
from varigain.robots.registry import MODELS, model

__all__ = [
    "MODELS",
    "Drives",
    "DynamicsTerms",
    "SerialChain",
    "model",
    "planar2",
    "puma560",
]
