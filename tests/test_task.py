"""The task: its coordinates, error and Jacobian, on the full and on a partial position task."""

from dataclasses import replace

import numpy as np
import pytest

from varigain.errors import ConfigError
from varigain.robots import planar2, puma560
from varigain.tasks.position import PositionTask, task_on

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


def test_a_task_takes_the_robot_and_the_robot_its_workspace_only():
    """The robot's own terms are its tool point's along its workspace axes; a task picks rows."""
    q = np.array([0.3, -0.4, 0.9])
    task = PositionTask((0, 1))
    assert task.labels == ("x", "y")
    assert np.array_equal(task.terms(ROBOT, q).J, ROBOT.terms(q).J[:2])
    assert np.array_equal(PositionTask((2,)).terms(ROBOT, q).p, ROBOT.terms(q).p[2:])
    assert np.array_equal(ROBOT.position(q), PositionTask().compute_position(ROBOT, q))


def test_a_task_the_robot_cannot_follow_is_refused_by_name():
    planar = planar2()
    with pytest.raises(ConfigError, match=r"include z, along which the tool point of planar2 "
                                          r"does not move \(it moves along x, y\)"):  # fmt: skip
        PositionTask((0, 2)).check(planar)
    with pytest.raises(ConfigError, match="has 3 rows; planar2 has 2 joints"):
        PositionTask().check(replace(planar, workspace_axes=(0, 1, 2)))
    assert task_on(planar) == PositionTask((0, 1))


def test_the_error_is_target_minus_position():
    task = PositionTask((0, 2))
    assert np.array_equal(task.compute_error([1.0, 2.0], [0.25, 3.0]), [0.75, -1.0])
    with pytest.raises(ConfigError, match=r"target and x must have shape \(2,\); got \(3,\)"):
        task.compute_error([1.0, 2.0, 3.0], [0.0, 0.0])


@pytest.mark.parametrize("axes", [(), (0, 0), (0, 3), (0, 1, 2, 0), ("x",)])
def test_bad_axes_are_refused_with_what_was_given(axes):
    with pytest.raises(ConfigError, match="task axes must be"):
        PositionTask(axes)
