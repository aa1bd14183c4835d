"""The compiled control law against an independent NumPy implementation, sample by sample.

``tests/numpy_loop.py`` writes eqs. (4)-(10) and the impedance filter from the equations;
:class:`varigain.sim.step.ControllerStep` runs the very ``control_sample`` the loop runs. Both are
fed the same states, forces and times, and their torques and filter states must agree.
"""

from dataclasses import replace

import numpy as np
import pytest
from numpy_loop import NumpyLoop

from varigain.dynamics import kernels
from varigain.sim.step import ControllerStep


@pytest.mark.parametrize("index", [0, 1], ids=["constant", "variable"])
def test_control_sample_agrees_with_numpy_at_random_states(paper, index):
    ref = NumpyLoop(paper, index)
    c = paper.controllers[index]
    step = ControllerStep(paper.robot, c, paper.trajectory, paper.settings.control_period)
    rng = np.random.default_rng(11 + index)
    for k in range(200):
        t = 0.05 * k
        q = paper.q0 + rng.normal(0.0, 0.2, 3)
        qd = rng.normal(0.0, 0.5, 3)
        f = np.array([0.0, 0.0, max(0.0, rng.normal(0.0, 5.0))])  # the plane pushes up only
        terms = paper.robot.terms(q, qd)
        tau_ref, e_ref = ref.control(t, terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd,
                                     qd, f)  # fmt: skip
        tau = step.step(t, q, qd, f)
        scale = max(1.0, np.abs(tau_ref).max())
        assert np.allclose(tau, tau_ref, rtol=1e-9, atol=1e-9 * scale), (k, tau, tau_ref)
        assert np.allclose(step.cart[5], e_ref, rtol=1e-12, atol=1e-15)  # row E: x tilde


def test_control_sample_with_large_errors_and_rates_stays_bounded_as_numpy_says(paper):
    """Far from the path the saturating gains matter: the same values as the NumPy law."""
    ref = NumpyLoop(paper, 1)
    step = ControllerStep(paper.robot, paper.controllers[1], paper.trajectory)
    q = paper.q0.copy()
    for qd in (np.array([2.0, -1.5, 1.0]), np.array([-3.0, 0.5, 2.5])):
        terms = paper.robot.terms(q, qd)
        tau_ref, _ = ref.control(0.0, terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd,
                                 qd, np.zeros(3))  # fmt: skip
        assert np.allclose(step.step(0.0, q, qd, np.zeros(3)), tau_ref, rtol=1e-9)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_invert_matches_numpy_and_reports_the_frobenius_condition(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        A = rng.normal(size=(n, n)) + n * np.eye(n)
        out, W = np.zeros((n, n)), np.zeros((n, 2 * n))
        cond = kernels.invert(A, W, out)
        assert np.allclose(out, np.linalg.inv(A), rtol=1e-11, atol=1e-13)
        assert cond == pytest.approx(np.linalg.cond(A, "fro"), rel=1e-10)


@pytest.mark.parametrize("n", [3, 4])
def test_invert_says_a_singular_matrix_is_singular(n):
    A = np.ones((n, n))
    assert kernels.invert(A, np.zeros((n, 2 * n)), np.zeros((n, n))) == np.inf


def test_the_numpy_reference_is_not_the_compiled_law_by_construction(paper):
    """A sanity check of the reference itself: a wrong gain changes its torque."""
    ref, other = NumpyLoop(paper, 0), NumpyLoop(paper, 0)
    g = paper.controllers[0].gains
    other.gp = replace(g, kp=2 * g.kp, kv=2 * g.kv).params
    q, qd = paper.q0, np.zeros(3)
    terms = paper.robot.terms(q, qd)
    a, _ = ref.control(
        0.0, terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd, qd, np.zeros(3)
    )
    b, _ = other.control(
        0.0, terms.M, terms.c, terms.g, terms.p, terms.J, terms.jdqd, qd, np.zeros(3)
    )
    assert not np.allclose(a, b)
