"""Friction, drives and the contact plane: the plant's unmodelled parts."""

import numpy as np
import pytest

from varigain.bundles import DriveOutput
from varigain.errors import ConfigError
from varigain.plant import Friction, PlaneContact, drive_output, friction_torque
from varigain.plant.drives import CURRENT, VOLTAGE
from varigain.robots import puma560

ROBOT = puma560()


def _friction(qd, **kw):
    out = np.zeros(3)
    friction_torque(ROBOT.gear, ROBOT.viscous, ROBOT.coulomb, Friction(**kw).as_array(), qd, out)
    return out


def test_coulomb_friction_reaches_the_link_side_data_sheet_values():
    # |G| Tc of S1 (puma560.py): j1 24.73 / 27.24 N m, j2 13.58 / 7.65,
    # j3 7.09 / 5.64; which value applies depends on the motor's direction, sign(G qd)
    fwd = _friction(np.full(3, 1.0), coulomb_scale=1.0)
    bwd = _friction(np.full(3, -1.0), coulomb_scale=1.0)
    assert np.allclose(fwd, [27.236, 13.585, 5.639], atol=2e-3)
    assert np.allclose(bwd, [-24.731, -7.655, -7.089], atol=2e-3)
    # friction opposes the motion and vanishes at rest
    assert np.all(fwd > 0) and np.all(bwd < 0)
    assert np.array_equal(_friction(np.zeros(3), coulomb_scale=1.0), np.zeros(3))


def test_viscous_friction_is_b_g_squared():
    qd = np.array([0.3, -0.2, 0.1])
    tau = _friction(qd, coulomb_scale=0.0, viscous_scale=1.0)
    assert np.allclose(tau, ROBOT.viscous * ROBOT.gear**2 * qd, rtol=1e-14)


def test_the_joint_direction_is_the_robotics_toolboxs_convention():
    """RTB's Link.friction: |G| Tc, Tc+ or Tc- by the sign of qd (not of the motor's G qd)."""
    for sign in (1.0, -1.0):
        qd = np.full(3, sign)
        tau = _friction(qd, coulomb_scale=1.0, direction="joint", velocity_scale=1e-6)
        tc = ROBOT.coulomb[:, 0] if sign > 0 else ROBOT.coulomb[:, 1]
        assert np.allclose(tau, np.abs(ROBOT.gear) * tc, rtol=1e-12)
    # on joints with a negative gear ratio (1 and 3) the two conventions swap Tc+ and Tc-
    motor = _friction(np.ones(3), coulomb_scale=1.0, velocity_scale=1e-6)
    joint = _friction(np.ones(3), coulomb_scale=1.0, direction="joint", velocity_scale=1e-6)
    differs = ~np.isclose(motor, joint)
    assert np.array_equal(differs, ROBOT.gear < 0)


def test_the_default_smoothing_is_coulomb_friction_at_the_shoulders_steady_speed():
    """At 0.003 rad/s (the shoulder's slowest steady speed) the friction is its Coulomb value."""
    full = _friction(np.full(3, 1.0), coulomb_scale=1.0)
    slow = _friction(np.full(3, 0.003), coulomb_scale=1.0)
    assert np.allclose(slow, full, rtol=1e-9)
    old = _friction(np.full(3, 0.003), coulomb_scale=1.0, velocity_scale=0.01)
    assert np.all(np.abs(old) < 0.3 * np.abs(full))  # the first default: a damper there


def test_friction_parameters_are_validated():
    with pytest.raises(ConfigError, match="coulomb_scale must be a finite number >= 0; got -1"):
        Friction(coulomb_scale=-1)
    with pytest.raises(ConfigError, match="velocity_scale must be a finite number > 0"):
        Friction(velocity_scale=0.0)
    with pytest.raises(ConfigError, match="direction must be one of motor, joint; got 'link'"):
        Friction(direction="link")


def _drive(tau_cmd, qd, limits_on=True):
    outs = DriveOutput(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3, dtype=np.uint8))
    drive_output(
        ROBOT.drives.as_array(),
        ROBOT.gear,
        limits_on,
        np.asarray(tau_cmd, float),
        np.asarray(qd, float),
        outs,
    )
    return outs


def test_drive_inside_limits_delivers_the_command():
    tau, volts, amps, sat = _drive([10.0, -20.0, 5.0], [0.1, 0.0, -0.1])
    assert np.allclose(tau, [10.0, -20.0, 5.0], rtol=1e-14)
    km, res = 0.228, 2.0
    assert np.allclose(amps, np.array([10.0, -20.0, 5.0]) / (ROBOT.gear * km))
    assert np.allclose(volts, res * amps + km * ROBOT.gear * np.array([0.1, 0.0, -0.1]))
    assert not sat.any()


def test_current_limit_caps_the_torque_at_0_9_nm_motor_side():
    tau, _, amps, sat = _drive([500.0, 500.0, -500.0], np.zeros(3))
    assert np.allclose(np.abs(amps), 0.9 / 0.228)
    assert np.allclose(np.abs(tau), 0.9 * np.abs(ROBOT.gear))
    assert np.array_equal(sat, [CURRENT] * 3)  # the current limit, not the voltage


def test_voltage_limit_binds_at_high_speed():
    # joint 1 at 2.5 rad/s: back-EMF 0.228 * -62.6 * 2.5 = -35.7 V; braking current adds -7 V
    tau, volts, amps, sat = _drive([50.0, 0.0, 0.0], [2.5, 0.0, 0.0])
    assert sat[0] & VOLTAGE and abs(volts[0]) == pytest.approx(40.0)
    assert abs(tau[0]) < 50.0


def test_ideal_drive_reports_but_does_not_clip():
    tau, volts, amps, sat = _drive([500.0, 0.0, 0.0], [0.0, 0.0, 0.0], limits_on=False)
    assert tau[0] == 500.0 and abs(amps[0]) > 3.95 and not sat.any()


def test_plane_pushes_only_while_penetrated():
    plane = PlaneContact(height=0.56, stiffness=1e4, enabled=True)
    assert np.array_equal(plane.force([0.3, 0.2, 0.57], [0, 0, 0]), np.zeros(3))
    f = plane.force([0.3, 0.2, 0.559], [0.0, 0.0, 0.0])
    assert np.allclose(f, [0.0, 0.0, -10.0])  # f_m = K_m (x - x_e) along the normal, eq. (3)


def test_plane_friction_drags_along_the_tangential_velocity():
    plane = PlaneContact(friction=0.5, slip_velocity=1e-6, enabled=True)
    f = plane.force([0.3, 0.2, 0.559], [0.1, 0.0, 0.0])
    assert f[0] == pytest.approx(0.5 * 10.0, rel=1e-6)
    assert f[2] == pytest.approx(-10.0)


def test_damped_plane_never_pulls():
    plane = PlaneContact(damping=1e4, enabled=True)
    # leaving the surface fast: the spring pushes, the damper would pull; the sum is clipped
    assert np.array_equal(plane.force([0.3, 0.2, 0.5599], [0.0, 0.0, 1.0]), np.zeros(3))


def test_plane_validation():
    with pytest.raises(ConfigError, match="stiffness must be >= 0; got -1.0"):
        PlaneContact(stiffness=-1.0)
    with pytest.raises(ConfigError, match="normal must be a finite non-zero vector"):
        PlaneContact(normal=np.zeros(3))
