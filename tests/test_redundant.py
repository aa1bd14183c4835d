"""More joints than task rows: the dynamically consistent inverse and the null-space damping.

The PUMA's three joints on a task of two rows (x and y of the wrist centre): one joint of
self-motion. The law must realise the commanded task acceleration exactly, whatever the
null-space term does, and the closed loop must track.
"""

from dataclasses import replace

import numpy as np
import pytest

from varigain.control import law
from varigain.control.gains import saturating_gains
from varigain.control.impedance import Impedance
from varigain.models import kernels, puma560
from varigain.plant import PlaneContact
from varigain.simulate import Controller, Plant, Settings, simulate
from varigain.step import ControllerStep
from varigain.trajectories import enveloped_sine, hold

ROBOT = replace(puma560(), task_axes=(0, 1))
Q0 = np.array([2.3213, 0.4597, 0.1377])  # the paper's start pose [rad]


def _controller():
    return Controller("variable", saturating_gains([180.0, 180.0], [2.0, 2.0]),
                      Impedance([1.0, 1.0], [10.0, 10.0], [25.0, 25.0]))  # fmt: skip


def test_task_inverse_is_a_right_inverse_weighted_by_the_inertia():
    rng = np.random.default_rng(4)
    for _ in range(50):
        t = ROBOT.terms(Q0 + rng.normal(0, 0.3, 3))
        out = np.zeros((3, 2))
        cond = kernels.task_inverse(t.J, t.M, out)
        assert np.allclose(t.J @ out, np.eye(2), atol=1e-12)
        Minv = np.linalg.inv(t.M)
        expected = Minv @ t.J.T @ np.linalg.inv(t.J @ Minv @ t.J.T)
        assert np.allclose(out, expected, rtol=1e-10, atol=1e-14)
        assert cond == pytest.approx(np.linalg.norm(t.J) * np.linalg.norm(out), rel=1e-12)


def test_the_task_acceleration_is_the_commanded_one_whatever_the_null_space_does():
    x0 = ROBOT.terms(Q0).p
    step = ControllerStep(ROBOT, _controller(), hold(x0 + [0.02, -0.01]))
    rng = np.random.default_rng(9)
    for k in range(100):
        q, qd = Q0 + rng.normal(0, 0.2, 3), rng.normal(0, 0.5, 3)
        tau = step.step(0.001 * k, q, qd, np.zeros(2))
        t = ROBOT.terms(q, qd)
        qdd = np.linalg.solve(t.M, tau - t.c - t.g)
        a = step.cart[law.ACC]
        assert np.allclose(t.J @ qdd + t.jdqd, a, rtol=1e-9, atol=1e-9 * max(1, np.abs(a).max()))
        # and in the null space the law asks exactly for the damping of the self-motion
        Jsharp = np.zeros((3, 2))
        kernels.task_inverse(t.J, t.M, Jsharp)
        N = np.eye(3) - Jsharp @ t.J
        scale = max(1.0, np.abs(qdd).max())  # near-singular states ask for large qdd
        assert np.allclose(N @ qdd, -law.NULL_SPACE_DAMPING * N @ qd, atol=1e-9 * scale)


def test_a_redundant_arm_tracks_in_closed_loop():
    x0 = ROBOT.terms(Q0).p
    traj = enveloped_sine(x0 + [0.03, 0.0], [0.02, -0.02])
    plant = Plant(ROBOT, contact=PlaneContact(normal=np.array([0.0, 1.0])))
    res = simulate(plant, _controller(), traj, Q0, Settings(horizon=6.0))
    assert res.complete
    late = res.t >= 4.0
    assert np.abs(res.error[late]).max() < 2e-3  # a few mm against friction it does not know
    assert np.abs(res.qd[late]).max() < 1.0  # no runaway self-motion
