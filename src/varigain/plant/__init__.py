"""What the controller does not model: friction, drives, the environment and the sensor."""

from varigain.plant.contact import PlaneContact
from varigain.plant.drives import drive_output
from varigain.plant.friction import Friction, friction_torque
from varigain.plant.sensor import Sensor, sense

__all__ = ["Friction", "PlaneContact", "Sensor", "drive_output", "friction_torque", "sense"]
