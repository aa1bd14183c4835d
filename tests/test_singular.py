"""Near a singularity the law's inverse is damped (varigain.control.singular) and bounded.

The PUMA 560's elbow is singular where the forearm lines up with the upper arm (det J = 0 at
q3 = 1.620 rad for the paper's q1, q2, where det J touches zero; found here by minimising the
least singular value, not copied).
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from varigain.control import singular
from varigain.dynamics import kernels
from varigain.errors import SimulationError
from varigain.robots import puma560
from varigain.sim.simulate import simulate
from varigain.sim.step import ControllerStep
from varigain.trajectories import hold

ROBOT = puma560()
Q12 = (2.3213, 0.4597)  # the paper's start pose's q1, q2 [rad]


def _elbow_singular_q3():
    def least(q3):
        return np.linalg.svd(ROBOT.terms(np.array([*Q12, q3])).J)[1][-1]

    found = minimize_scalar(least, bounds=(1.5, 1.7), method="bounded",
                            options={"xatol": 1e-12})  # fmt: skip
    assert found.fun < 1e-6  # [m/rad]
    return found.x


def _s(J):
    return 1.0 / np.linalg.norm(np.linalg.inv(J))


def test_the_damped_inverse_is_damped_least_squares():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.array([*Q12, 1.5]) + rng.normal(0, 0.2, 3)
        t = ROBOT.terms(q)
        lam2 = 1e-3 * rng.random()
        out = np.zeros((3, 3))
        singular.damped_inverse(t.J, t.M, False, lam2, out)
        expected = t.J.T @ np.linalg.inv(t.J @ t.J.T + lam2 * np.eye(3))
        assert np.allclose(out, expected, rtol=1e-10, atol=1e-12)
    # in M's metric for a wide J: M^-1 J^T (J M^-1 J^T + lam2 mu I)^-1
    J, M = t.J[:2], t.M
    Minv = np.linalg.inv(M)
    mu = np.trace(J @ Minv @ J.T) / np.sum(J * J)
    out = np.zeros((3, 2))
    singular.damped_inverse(J, M, True, 1e-3, out)
    expected = Minv @ J.T @ np.linalg.inv(J @ Minv @ J.T + 1e-3 * mu * np.eye(2))
    assert np.allclose(out, expected, rtol=1e-10, atol=1e-12)


def test_the_schedule_is_off_away_from_singularities_and_continuous_at_its_onset():
    J = np.diag([1.0, 1.0, 1.0])
    for s, expected in ((1.0, 0.0), (singular.ONSET, 0.0), (0.0, singular.MAX_DAMPING**2)):
        cond = np.sqrt(3.0) / s if s > 0 else np.inf
        assert singular.damping_squared(J, cond) == pytest.approx(expected, abs=1e-18)
    below = np.sqrt(3.0) / (singular.ONSET * (1 - 1e-9))
    assert singular.damping_squared(J, below) < 3e-9 * singular.MAX_DAMPING**2  # 1 - r^2 = 2e-9


@pytest.mark.parametrize("offset", [0.0, 1e-5, 1e-3])
def test_the_law_stays_bounded_at_and_near_the_elbow_singularity(paper, offset):
    """|J* (a - Jdot qd)| <= |a - Jdot qd| / (2 lambda), where J^-1 would give ~ |a| / s."""
    q = np.array([*Q12, _elbow_singular_q3() + offset])
    t = ROBOT.terms(q)
    step = ControllerStep(ROBOT, paper.controllers[1], hold(t.p + [0.01, -0.01, 0.01]),
                          max_condition=np.inf)  # fmt: skip
    qd = np.zeros(3)
    tau = step.step(0.0, q, qd, np.zeros(3))
    assert np.all(np.isfinite(tau))
    y = np.linalg.solve(t.M, tau - t.c - t.g)  # the joint acceleration the law asked for
    rhs = step.cart[12] - t.jdqd  # row ACC: the task acceleration a
    cond = np.linalg.norm(t.J) * np.linalg.norm(np.linalg.inv(t.J)) if offset else np.inf
    lam = np.sqrt(singular.damping_squared(t.J, cond))
    assert lam > 0.5 * singular.MAX_DAMPING  # deep in the damped zone
    assert np.linalg.norm(y) <= np.linalg.norm(rhs) / (2 * lam) * (1 + 1e-9)
    if offset:  # the undamped inverse would have asked for orders of magnitude more
        assert np.linalg.norm(np.linalg.solve(t.J, rhs)) > 10 * np.linalg.norm(y)


def test_away_from_singularities_the_law_inverts_exactly(paper):
    q = paper.q0
    t = ROBOT.terms(q)
    assert _s(t.J) > 10 * singular.ONSET
    step = ControllerStep(ROBOT, paper.controllers[1], paper.trajectory)
    tau = step.step(0.0, q, np.zeros(3), np.zeros(3))
    y = np.linalg.solve(t.M, tau - t.c - t.g)
    assert np.allclose(t.J @ y + t.jdqd, step.cart[12], rtol=1e-12, atol=1e-12)


def test_the_guard_names_the_condition_number_it_stopped_at(paper):
    settings = replace(paper.settings, horizon=0.1, max_condition=5.0)
    with pytest.raises(SimulationError) as info:
        simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, settings)
    message = str(info.value)
    assert "near-singular" in message and "max_condition = 5" in message
    res = info.value.result
    t = ROBOT.terms(res.q[-1])
    cond = np.linalg.norm(t.J) * np.linalg.norm(np.linalg.inv(t.J))
    assert f"cond_F(J) = {cond:.3g}" in message
    assert kernels.invert(t.J, np.zeros((3, 6)), np.zeros((3, 3))) == pytest.approx(cond)
