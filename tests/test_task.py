"""The task: its coordinates, error and Jacobian, on the full and on a partial position task."""

from dataclasses import replace

import numpy as np
import pytest

from varigain.errors import ConfigError
from varigain.robots import puma560
from varigain.robots.task import PositionTask

ROBOT = puma560()


@pytest.mark.parametrize("axes", [(0, 1, 2), (0, 2), (2,), (1, 0)])
def test_a_position_task_picks_its_rows_of_the_full_position_and_jacobian(axes):
    task = PositionTask(axes)
    full = PositionTask()
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-2.0, 2.0, 3)
        assert np.array_equal(
            task.compute_position(ROBOT, q), full.compute_position(ROBOT, q)[list(axes)]
        )
        J = task.compute_jacobian(ROBOT, q)
        # the Jacobian is the derivative of the position (central differences, h = 1e-6 rad)
        h = 1e-6
        fd = np.column_stack([(task.compute_position(ROBOT, q + h * e) -
                               task.compute_position(ROBOT, q - h * e)) / (2 * h)
                              for e in np.eye(3)])  # fmt: skip
        assert J.shape == (len(axes), 3) and np.allclose(J, fd, atol=1e-8)


def test_the_robot_task_is_its_task_axes_and_drives_the_terms():
    robot = replace(ROBOT, task_axes=(0, 1))
    assert robot.task == PositionTask((0, 1)) and robot.task.labels == ("x", "y")
    q = np.array([0.3, -0.4, 0.9])
    assert np.array_equal(robot.terms(q).J, ROBOT.terms(q).J[:2])
    assert np.array_equal(robot.terms(q, task=PositionTask((2,))).p, ROBOT.terms(q).p[2:])


def test_the_error_is_target_minus_position():
    task = PositionTask((0, 2))
    assert np.array_equal(task.compute_error([1.0, 2.0], [0.25, 3.0]), [0.75, -1.0])
    with pytest.raises(ConfigError, match=r"target and x must have shape \(2,\); got \(3,\)"):
        task.compute_error([1.0, 2.0, 3.0], [0.0, 0.0])


@pytest.mark.parametrize("axes", [(), (0, 0), (0, 3), (0, 1, 2, 0), ("x",)])
def test_bad_axes_are_refused_with_what_was_given(axes):
    with pytest.raises(ConfigError, match="task axes must be"):
        PositionTask(axes)
