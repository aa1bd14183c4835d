"""More joints than task rows: the dynamically consistent inverse and the null-space posture.

The PUMA's three joints on a task of two rows (x and y of the wrist centre): one joint of
self-motion. The law must realise the commanded task acceleration exactly, whatever the
null-space term does, and the closed loop must track.
"""

from dataclasses import replace

import numpy as np
import pytest

from varigain.control import law, posture, singular
from varigain.control.controller import Controller
from varigain.control.gains import saturating_gains
from varigain.control.impedance import Impedance
from varigain.dynamics import kernels
from varigain.plant import PlaneContact
from varigain.plant.plant import Plant
from varigain.robots import puma560
from varigain.sim.settings import Settings
from varigain.sim.simulate import simulate
from varigain.sim.step import ControllerStep
from varigain.tasks import PositionTask
from varigain.trajectories import enveloped_sine, hold

ROBOT = puma560()
TASK = PositionTask((0, 1))  # x and y: one joint of self-motion
Q0 = np.array([2.3213, 0.4597, 0.1377])  # the paper's start pose [rad]


def _controller():
    return Controller("variable", saturating_gains([180.0, 180.0], [2.0, 2.0]),
                      Impedance([1.0, 1.0], [10.0, 10.0], [25.0, 25.0]), task=TASK)  # fmt: skip


def test_task_inverse_is_a_right_inverse_weighted_by_the_inertia():
    rng = np.random.default_rng(4)
    for _ in range(50):
        t = TASK.terms(ROBOT, Q0 + rng.normal(0, 0.3, 3))
        out = np.zeros((3, 2))
        cond = kernels.task_inverse(t.J, t.M, out)
        assert np.allclose(t.J @ out, np.eye(2), atol=1e-12)
        Minv = np.linalg.inv(t.M)
        expected = Minv @ t.J.T @ np.linalg.inv(t.J @ Minv @ t.J.T)
        assert np.allclose(out, expected, rtol=1e-10, atol=1e-14)
        assert cond == pytest.approx(np.linalg.norm(t.J) * np.linalg.norm(out), rel=1e-12)


def test_the_task_acceleration_is_the_commanded_one_whatever_the_null_space_does():
    x0 = TASK.terms(ROBOT, Q0).p
    step = ControllerStep(ROBOT, _controller(), hold(x0 + [0.02, -0.01]))
    rng = np.random.default_rng(9)
    damped = 0
    for k in range(100):
        q, qd = Q0 + rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3)
        tau = step.step(0.001 * k, q, qd, np.zeros(2))
        t = TASK.terms(ROBOT, q, qd)
        qdd = np.linalg.solve(t.M, tau - t.c - t.g)
        a = step.cart[law.ACC]
        Jsharp = np.zeros((3, 2))
        kernels.task_inverse(t.J, t.M, Jsharp)
        if 1.0 / np.linalg.norm(Jsharp) < singular.ONSET:
            damped += 1  # near a singularity the inverse is damped: a is not met exactly
            continue
        assert np.allclose(t.J @ qdd + t.jdqd, a, rtol=1e-9, atol=1e-9 * max(1, np.abs(a).max()))
        # and in the null space the law asks exactly for the posture's projected PD
        N = np.eye(3) - Jsharp @ t.J
        z = _posture_pd(q, qd, ROBOT.home)
        scale = max(1.0, np.abs(qdd).max())  # near-singular states ask for large qdd
        assert np.allclose(N @ qdd, N @ z, atol=1e-9 * scale)
    assert damped < 10  # the states are mostly regular ones


def _posture_pd(q, qd, target, kp=posture.DEFAULT_KP, kmax=posture.DEFAULT_KMAX):
    """Eqs. (7)-(10) per joint, written out: the posture's joint acceleration [rad/s^2]."""
    e, v0 = target - q, np.sqrt(kmax / kp)
    u, w = kp / kmax * e, -qd / v0
    P = np.where(u == 0, 1.0, np.tanh(u) / np.where(u == 0, 1, u))
    Q = np.where(w == 0, 1.0, np.tanh(w) / np.where(w == 0, 1, w))
    return kp * P * e - 2 * np.sqrt(kp * P) * Q * qd


def test_the_posture_term_changes_no_task_acceleration_and_is_bounded():
    """Against the same sample without a posture: J y differs by < 1e-9 of its size."""
    x0 = TASK.terms(ROBOT, Q0).p
    far = np.array([3.0, -1.0, 2.5])  # a posture far away: the saturated gains act
    held = ControllerStep(ROBOT, replace(_controller(), posture=posture.Posture(target=far)),
                          hold(x0 + [0.02, -0.01]))  # fmt: skip
    free = ControllerStep(ROBOT, replace(_controller(), posture=posture.Posture(kp=1e-9,
                          kmax=1e-12, target=far)), hold(x0 + [0.02, -0.01]))  # fmt: skip
    rng = np.random.default_rng(5)
    bound = posture.DEFAULT_KMAX + 2 * np.sqrt(posture.DEFAULT_KMAX)
    moved = 0.0
    for k in range(200):
        q, qd = Q0 + rng.normal(0, 0.3, 3), rng.normal(0, 2.0, 3)
        t = TASK.terms(ROBOT, q, qd)
        qdd = [np.linalg.solve(t.M, s.step(0.001 * k, q, qd, np.zeros(2)).copy() - t.c - t.g)
               for s in (held, free)]  # fmt: skip
        task = [t.J @ a for a in qdd]
        assert np.allclose(task[0], task[1], rtol=0, atol=1e-9 * max(1, np.abs(task[1]).max()))
        z = _posture_pd(q, qd, far)
        assert np.all(np.abs(z) <= bound)
        moved = max(moved, np.abs(qdd[0] - qdd[1]).max())
    assert moved > 1.0  # the posture did act, in the null space [rad/s^2]


def test_a_redundant_arm_settles_in_its_posture():
    """Started off its posture on the self-motion, the arm holds the point and returns to it."""
    x0 = TASK.terms(ROBOT, Q0).p
    t = TASK.terms(ROBOT, Q0)
    null = np.linalg.svd(t.J)[2][-1]  # J's null direction at Q0
    start = Q0 + 0.2 * null
    ctrl = replace(_controller(), posture=posture.Posture(target=Q0))
    plant = Plant(ROBOT, contact=PlaneContact(enabled=False, normal=np.array([0.0, 1.0])))
    res = simulate(plant, ctrl, hold(x0), start, Settings(horizon=4.0))
    assert res.complete
    assert np.abs(res.error[res.t >= 3.0]).max() < 1e-3
    assert np.abs(res.q[-1] - Q0).max() < 0.01  # 0.2 rad off at the start


def test_a_redundant_arm_tracks_in_closed_loop():
    x0 = TASK.terms(ROBOT, Q0).p
    traj = enveloped_sine(x0 + [0.03, 0.0], [0.02, -0.02])
    plant = Plant(ROBOT, contact=PlaneContact(normal=np.array([0.0, 1.0])))
    res = simulate(plant, _controller(), traj, Q0, Settings(horizon=6.0))
    assert res.complete
    late = res.t >= 4.0
    assert np.abs(res.error[late]).max() < 2e-3  # a few mm against friction it does not know
    assert np.abs(res.qd[late]).max() < 1.0  # no runaway self-motion
