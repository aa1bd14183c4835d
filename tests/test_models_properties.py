"""Structural identities of the dynamics, checked on random states (hypothesis)."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import pinocchio_arm, slider3

from varigain.robots.registry import MODELS

ROBOTS = {name: factory() for name, factory in MODELS.items()} | {"slider3": slider3()}
angle = st.floats(-np.pi, np.pi, allow_nan=False)
speed = st.floats(-3.0, 3.0, allow_nan=False)


def state(n):
    return st.tuples(
        st.lists(angle, min_size=n, max_size=n), st.lists(speed, min_size=n, max_size=n)
    )


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_inertia_is_symmetric_positive_definite(name, data):
    robot = ROBOTS[name]
    q, _ = map(np.array, data.draw(state(robot.dof)))
    M = robot.inertia(q)
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_mdot_minus_2c_is_skew_symmetric(name, data):
    robot = ROBOTS[name]
    q, qd = map(np.array, data.draw(state(robot.dof)))
    h = 1e-6
    Mdot = (robot.inertia(q + h * qd) - robot.inertia(q - h * qd)) / (2 * h)
    S = Mdot - 2 * robot.coriolis_matrix(q, qd)
    assert np.abs(S + S.T).max() < 1e-7
    # and C qd is the Coriolis vector
    assert np.allclose(robot.coriolis_matrix(q, qd) @ qd, robot.coriolis(q, qd), atol=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_jacobian_and_jdot_qd_against_finite_differences(name, data):
    robot = ROBOTS[name]
    q, qd = map(np.array, data.draw(state(robot.dof)))
    h = 1e-6
    J_fd = np.column_stack(
        [
            (robot.position(q + h * e) - robot.position(q - h * e)) / (2 * h)
            for e in np.eye(robot.dof)
        ]
    )
    assert np.abs(robot.jacobian(q) - J_fd).max() < 1e-8
    jd_fd = (robot.jacobian(q + h * qd) - robot.jacobian(q - h * qd)) / (2 * h) @ qd
    assert np.abs(robot.jacobian_dot_qd(q, qd) - jd_fd).max() < 1e-7


def _rk4_free_swing(robot, q, qd, dt, steps):
    tau = np.zeros(robot.dof)

    def f(x):
        return np.concatenate(
            [x[robot.dof :], robot.forward_dynamics(x[: robot.dof], x[robot.dof :], tau)]
        )

    x = np.concatenate([q, qd])
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[: robot.dof], x[robot.dof :]


def _energy(robot, ref, q, qd):
    kinetic = 0.5 * qd @ robot.inertia(q) @ qd
    return kinetic + pin.computePotentialEnergy(ref.model, ref.data, q)


@pytest.mark.parametrize("name", ROBOTS)
def test_free_swing_conserves_energy(name):
    """tau = 0, no friction: total energy constant to 1e-6 relative over 2 s."""
    robot = ROBOTS[name]
    ref = pinocchio_arm(robot)
    rng = np.random.default_rng(11)
    q0 = rng.uniform(-1.0, 1.0, robot.dof)
    qd0 = rng.uniform(-1.0, 1.0, robot.dof)
    e0 = _energy(robot, ref, q0, qd0)
    q1, qd1 = _rk4_free_swing(robot, q0, qd0, dt=1e-3, steps=2000)
    e1 = _energy(robot, ref, q1, qd1)
    # the swing really moved, and exchanged kinetic and potential energy
    assert np.abs(q1 - q0).max() > 0.1
    assert abs(e1 - e0) <= 1e-6 * (abs(e0) + 0.5 * qd0 @ robot.inertia(q0) @ qd0)
