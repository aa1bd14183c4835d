"""The PUMA 560 data, its lumped wrist and its closed-form inverse kinematics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from varigain.errors import ConfigError, UnreachableError
from varigain.robots import puma560
from varigain.robots.puma560 import lumped_link3
from varigain.tasks import PositionTask

ROBOT = puma560()
TASK = PositionTask()  # the tool point in x, y, z: what the closed form solves
BRANCHES = [(a, e) for a in ("right", "left") for e in ("up", "down")]


def test_lumped_link3_matches_the_data_sheet_cross_check():
    # the lumped link 3 derived from S1 (puma560.py) by RNE with roboticstoolbox-python 1.5.0,
    # rounded to 5 significant figures
    m, c, inertia = lumped_link3()
    assert m == pytest.approx(6.0500, abs=5e-5)
    assert np.allclose(c, [-0.01611, -0.01119, 0.14780], atol=5e-6)
    expected = [
        [0.20919, -0.00028, -0.00758],
        [-0.00028, 0.22951, -0.00527],
        [-0.00758, -0.00527, 0.01475],
    ]
    assert np.allclose(inertia, expected, atol=5e-6)


def test_inertia_and_gravity_match_the_data_sheet_closed_form():
    # the closed form fitted to S1 (puma560.py) by least squares, rounded to 5 significant figures
    rng = np.random.default_rng(5)
    for _ in range(50):
        q1, q2, q3 = rng.uniform(-np.pi, np.pi, 3)
        c, s = np.cos, np.sin
        M11 = (
            3.3015
            + 0.80093 * c(2 * q2)
            - 0.0070992 * s(2 * q2)
            - 0.16325 * c(2 * q2 + 2 * q3)
            - 0.011332 * s(2 * q2 + 2 * q3)
            + 0.010957 * c(q3)
            - 0.38612 * s(q3)
            + 0.010957 * c(2 * q2 + q3)
            - 0.38612 * s(2 * q2 + q3)
        )
        M22 = 4.4347 + 0.021914 * c(q3) - 0.77224 * s(q3)
        M33 = 0.93865
        g2 = 37.235 * c(q2) - 1.0242 * s(q2) + 0.24893 * c(q2 + q3) - 8.7722 * s(q2 + q3)
        M = ROBOT.inertia([q1, q2, q3])
        g = ROBOT.gravity([q1, q2, q3])
        assert M[0, 0] == pytest.approx(M11, abs=5e-4)
        assert M[1, 1] == pytest.approx(M22, abs=5e-4)
        assert M[2, 2] == pytest.approx(M33, abs=5e-5)
        assert g[1] == pytest.approx(g2, abs=5e-3)
        assert g[0] == 0.0


def test_start_pose_of_the_paper():
    q = np.rad2deg(TASK.inverse_kinematics(ROBOT, (0.0, 0.22, 0.56)))
    assert np.allclose(q, [133.0, 26.3, 7.9], atol=0.06)
    task_centre = np.rad2deg(TASK.inverse_kinematics(ROBOT, (0.3, 0.2, 0.56)))
    assert np.allclose(task_centre, [58.28, 18.30, -4.66], atol=0.01)


@pytest.mark.parametrize("arm,elbow", BRANCHES)
@settings(max_examples=100, deadline=None)
@given(q=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)))
def test_ik_of_fk_is_identity_on_every_branch(arm, elbow, q):
    x = ROBOT.position(np.array(q))
    # stay clear of the shoulder and elbow singularities where branches merge
    if np.hypot(x[0], x[1]) < 0.16 or np.linalg.cond(ROBOT.jacobian(np.array(q))) > 1e3:
        return
    qi = TASK.inverse_kinematics(ROBOT, x, arm, elbow)
    assert np.abs(ROBOT.position(qi) - x).max() < 1e-9


def test_the_four_branches_are_distinct():
    sols = np.array([TASK.inverse_kinematics(ROBOT, (0.3, 0.2, 0.56), a, e) for a, e in BRANCHES])
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.abs(sols[i] - sols[j]).max() > 0.1


def test_unreachable_point_names_the_point_and_the_reach():
    with pytest.raises(
        UnreachableError, match=r"point \[2\.0, 0\.0, 0\.0\] m is out of reach .*reach about"
    ):
        TASK.inverse_kinematics(ROBOT, (2.0, 0.0, 0.0))
    with pytest.raises(UnreachableError, match="shoulder offset"):
        TASK.inverse_kinematics(ROBOT, (0.01, 0.0, 0.3))


def test_bad_branch_name_is_a_config_error():
    with pytest.raises(ConfigError, match="arm must be 'right' or 'left'; got 'middle'"):
        TASK.inverse_kinematics(ROBOT, (0.3, 0.2, 0.56), arm="middle")
    with pytest.raises(ConfigError, match=r"x must have shape \(3,\); got shape \(2,\)"):
        TASK.inverse_kinematics(ROBOT, (0.3, 0.2))


@pytest.mark.parametrize("arm,elbow", BRANCHES)
def test_rows_of_points_solve_as_each_point_does(arm, elbow):
    """The design maps thousands of points at once: row by row the same angles, bit for bit,
    and the first row out of reach is the one named."""
    rng = np.random.default_rng(3)
    x = np.array([0.3, 0.2, 0.56]) + rng.uniform(-0.1, 0.1, (200, 3))
    rows = TASK.inverse_kinematics_rows(ROBOT, x, arm, elbow)
    each = np.array([TASK.inverse_kinematics(ROBOT, p, arm, elbow) for p in x])
    assert rows.shape == (200, 3) and np.array_equal(rows, each)
    assert TASK.inverse_kinematics_rows(ROBOT, np.zeros((0, 3))).shape == (0, 3)
    bad = np.concatenate([x[:5], [[0.01, 0.0, 0.3], [2.0, 0.0, 0.0]]])
    with pytest.raises(UnreachableError, match=r"point \[0\.01, 0\.0, 0\.3\] m .*shoulder offset"):
        TASK.inverse_kinematics_rows(ROBOT, bad, arm, elbow)
    with pytest.raises(UnreachableError, match=r"point \[2\.0, 0\.0, 0\.0\] m .*beyond"):
        TASK.inverse_kinematics_rows(ROBOT, bad[[0, 6]], arm, elbow)
    with pytest.raises(ConfigError, match=r"x must have shape \(s, 3\); got shape \(3,\)"):
        TASK.inverse_kinematics_rows(ROBOT, x[0], arm, elbow)
