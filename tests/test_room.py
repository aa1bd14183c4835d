"""The drives' room (varigain.control.room) against a linear programme and the drive model."""

import itertools

import numpy as np
import pytest
from room_lp import lp_room, windows

from varigain.bundles import DriveOutput
from varigain.control.room import kmax_of_room, room_at
from varigain.plant.drives import NONE, drive_output
from varigain.robots import puma560

ROBOT = puma560()


def _states(count, seed):
    rng = np.random.default_rng(seed)
    lim = ROBOT.joint_limits
    for _ in range(count):
        q = rng.uniform(np.maximum(lim[:, 0], -2.5), np.minimum(lim[:, 1], 2.5))
        if np.linalg.cond(ROBOT.jacobian(q)) > 1e3:
            continue
        yield q, rng.uniform(-2.0, 2.0, 3), rng.uniform(-3.0, 3.0, 3), rng.uniform(0.2, 2.0, 3)


def test_the_closed_form_room_equals_a_linear_programme_over_the_boxs_vertices():
    """At 200 and more random states (joints, speeds, feed-forward, shape), the room s* is the
    LP's optimum; where s* < 0 (the feed-forward alone does not fit) the LP is infeasible."""
    u = 0.9
    checked = fitted = 0
    for q, qd, c, w in _states(260, seed=11):
        s, B, h = room_at(ROBOT, q, qd, c, utilisation=u, shape=w)
        lo, hi = windows(ROBOT, qd, u)
        res = lp_room(B, B @ c + h, w, lo, hi)
        if s >= 0:
            assert res.status == 0, (q, qd, c, res.message)
            assert res.x[0] == pytest.approx(s, rel=1e-9, abs=1e-12)
            fitted += 1
        else:
            assert res.status == 2, (q, qd, c, s)  # infeasible
        checked += 1
    assert checked >= 200 and 50 <= fitted < checked  # both cases are exercised


def test_at_the_room_no_drive_saturates_and_just_past_it_one_does():
    """The box at s* through the plant's own drive model (utilisation 1): every vertex's
    torque is delivered unclipped; at 1.001 s* some vertex saturates a drive."""
    drives, gear = ROBOT.drives.as_array(), ROBOT.gear
    n = ROBOT.dof
    seen = 0
    for q, qd, c, w in _states(120, seed=5):
        s, B, h = room_at(ROBOT, q, qd, c, utilisation=1.0, shape=w)
        if not 0 < s < np.inf:
            continue
        seen += 1
        for scale, clipped in ((1 - 1e-9, False), (1.001, True)):
            any_clip = False
            for sigma in itertools.product((-1.0, 1.0), repeat=3):
                tau = B @ (c + w * scale * s * np.array(sigma)) + h
                out = DriveOutput(np.zeros(n), np.zeros(n), np.zeros(n),
                                  np.zeros(n, dtype=np.uint8))  # fmt: skip
                drive_output(drives, gear, True, tau, qd, out)
                any_clip |= bool(np.any(out.saturation != NONE))
            assert any_clip == clipped, (q, qd, scale)
    assert seen >= 20


def test_torque_limited_drives_give_a_constant_window():
    from dataclasses import replace

    from varigain.robots import Drives

    effort = np.array([40.0, 60.0, 20.0])
    robot = replace(ROBOT, drives=Drives.torque_limits(effort))
    q = np.array([0.3, -0.8, 0.5])
    for qd in (np.zeros(3), np.array([3.0, -2.0, 1.0])):
        s, B, h = room_at(robot, q, qd, np.zeros(3), utilisation=1.0)
        window = np.abs(robot.gear) * effort  # the drive's torque, times the gear
        assert s == pytest.approx(np.min((window - np.abs(h)) / np.abs(B).sum(axis=1)))


@pytest.mark.parametrize("s", [0.0, 1e-6, 0.049, 2.0, 50.0])
def test_kmax_of_the_room_solves_eq_11(s):
    k = kmax_of_room(s)
    assert k >= 0 and k + 2 * np.sqrt(k) == pytest.approx(s, rel=1e-12, abs=1e-15)
    assert kmax_of_room(-1.0) == 0.0
