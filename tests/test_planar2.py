"""The planar arm against its textbook closed form (Spong et al. 2006, section 7.4.1)."""

import numpy as np
import pytest

from varigain.errors import UnreachableError
from varigain.robots import planar2
from varigain.tasks import task_on

L1, L2, M1, M2, G0 = 1.0, 0.8, 2.0, 1.5, 9.81


def closed_form(q, qd):
    lc1, lc2 = L1 / 2, L2 / 2
    I1, I2 = M1 * L1**2 / 12, M2 * L2**2 / 12
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M = np.array(
        [
            [
                M1 * lc1**2 + M2 * (L1**2 + lc2**2 + 2 * L1 * lc2 * c2) + I1 + I2,
                M2 * (lc2**2 + L1 * lc2 * c2) + I2,
            ],
            [M2 * (lc2**2 + L1 * lc2 * c2) + I2, M2 * lc2**2 + I2],
        ]
    )
    h = -M2 * L1 * lc2 * s2
    C = np.array([[h * qd[1], h * qd[1] + h * qd[0]], [-h * qd[0], 0.0]])
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    g = np.array([(M1 * lc1 + M2 * L1) * G0 * c1 + M2 * lc2 * G0 * c12, M2 * lc2 * G0 * c12])
    x = np.array([L1 * c1 + L2 * c12, L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1])])
    return M, C, g, x


def test_against_closed_form():
    robot = planar2((L1, L2), (M1, M2), G0)
    rng = np.random.default_rng(2)
    for _ in range(500):
        q = rng.uniform(-np.pi, np.pi, 2)
        qd = rng.uniform(-4, 4, 2)
        M, C, g, x = closed_form(q, qd)
        assert np.abs(robot.inertia(q) - M).max() < 1e-12
        assert np.abs(robot.coriolis_matrix(q, qd) - C).max() < 1e-12
        assert np.abs(robot.coriolis(q, qd) - C @ qd).max() < 1e-12
        assert np.abs(robot.gravity(q) - g).max() < 1e-12
        assert np.abs(robot.position(q) - x).max() < 1e-12


def test_ik_round_trip():
    robot = planar2()
    for elbow in ("up", "down"):
        q = task_on(robot).inverse_kinematics(robot, (1.1, 0.5), elbow=elbow)
        assert np.allclose(robot.position(q), (1.1, 0.5), atol=1e-12)


def test_rows_of_points_solve_as_each_point_does():
    robot = planar2()
    task = task_on(robot)
    x = np.array([1.1, 0.5]) + np.random.default_rng(2).uniform(-0.3, 0.3, (100, 2))
    for elbow in ("up", "down"):
        rows = task.inverse_kinematics_rows(robot, x, elbow=elbow)
        each = np.array([task.inverse_kinematics(robot, p, elbow=elbow) for p in x])
        assert rows.shape == (100, 2) and np.array_equal(rows, each)
    with pytest.raises(UnreachableError, match=r"point \[0\.1, 0\.0\] m is out of reach"):
        task.inverse_kinematics_rows(robot, np.array([[1.1, 0.5], [0.1, 0.0]]))
