"""What the controller does not model: friction, drives with limits, and the environment."""

from varigain.plant.contact import PlaneContact
from varigain.plant.drives import drive_output
from varigain.plant.friction import Friction, friction_torque

__all__ = ["Friction", "PlaneContact", "drive_output", "friction_torque"]
