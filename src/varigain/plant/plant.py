"""What the robot really is (:class:`Plant`), and its bundle as the kernels read it."""

from __future__ import annotations

from dataclasses import dataclass, field

from varigain.bundles import ChainData, PlantData, TaskData
from varigain.plant.contact import PlaneContact
from varigain.plant.friction import Friction
from varigain.plant.sensor import Sensor
from varigain.robots import SerialChain


@dataclass(frozen=True)
class Plant:
    """What the robot really is: the model plus friction, drives and the environment.

    Attributes:
        robot: the rigid-body robot as it really is (the controller inverts
            ``Controller.model``, by default this same one).
        friction: joint friction (unknown to the controller).
        contact: the environment; ``enabled=False`` for free motion.
        drive_limits: clip currents and voltages at the drives' limits.
        sensor: what the controller reads of the contact force (ideal by default).
    """

    robot: SerialChain
    friction: Friction = field(default_factory=Friction)
    contact: PlaneContact = field(default_factory=PlaneContact)
    drive_limits: bool = True
    sensor: Sensor = field(default_factory=Sensor)


def plant_data(plant: Plant, chain: ChainData, task: TaskData, control_period: float) -> PlantData:
    """The plant's bundle as the kernels read it.

    ``chain``: the robot's, ``task``: the controller's, whose coordinates the contact force is
    given in.
    """
    robot = plant.robot
    assert robot.drives is not None  # the callers refuse a robot without drives first
    m = task.rows.shape[0]
    return PlantData(chain, task, robot.gear, robot.viscous, robot.coulomb,
                     plant.friction.as_array(), plant.friction.acts(robot.viscous, robot.coulomb),
                     robot.drives.as_array(), plant.drive_limits, plant.contact.as_array(),
                     plant.sensor.as_array(m, control_period))  # fmt: skip
