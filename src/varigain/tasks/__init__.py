"""What the controller tracks: tasks that take the robot (position, pose), and their IK."""

from varigain.tasks.error import AXES, ORIENTATION, POSE, POSITION
from varigain.tasks.pose import PoseTask, task_for
from varigain.tasks.position import OperationalSpaceTerms, PositionTask, task_on

__all__ = [
    "AXES",
    "ORIENTATION",
    "POSE",
    "POSITION",
    "OperationalSpaceTerms",
    "PoseTask",
    "PositionTask",
    "task_for",
    "task_on",
]
