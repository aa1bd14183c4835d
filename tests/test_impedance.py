"""The impedance filter of eq. (5), discretised exactly."""

import numpy as np
import pytest

from varigain.control.impedance import (
    Impedance,
    bounded_update,
    clip_acceleration,
    impedance_output,
    impedance_update,
)
from varigain.errors import ConfigError


def _run(imp, force, dt, steps):
    d = imp.discretise(dt)
    m = imp.dim
    state, scratch = np.zeros(2 * m), np.zeros(5 * m)
    rows = np.zeros((3, m))  # x_a, xd_a, xdd_a
    xa, xda, xdda = rows
    out = []
    for k in range(steps):
        f = force(k * dt) if callable(force) else force
        impedance_output(d.maps, state, f, d.force_target, m, rows, 0)
        if d.bound.size:
            clip_acceleration(d.bound, xdda)
            bounded_update(d.phi, d.gamma, d.maps, d.bound, state, f, scratch)
        else:
            impedance_update(d.phi, d.gamma, state, f, scratch, m)
        out.append((xa.copy(), xda.copy(), xdda.copy()))
    return [np.array(v) for v in zip(*out, strict=True)]


def test_steady_state_is_k_inverse_f():
    K = np.array([[25.0, 5.0, 0.0], [5.0, 30.0, 2.0], [0.0, 2.0, 40.0]])
    imp = Impedance(np.eye(3), 10 * np.eye(3), K)
    f = np.array([1.0, -2.0, 3.0])
    xa, xda, xdda = _run(imp, f, 1e-3, 20000)
    assert np.allclose(xa[-1], np.linalg.solve(K, f), atol=1e-12)
    assert np.abs(xda[-1]).max() < 1e-12 and np.abs(xdda[-1]).max() < 1e-10


@pytest.mark.parametrize("B", [10.0, 2.0, 30.0], ids=["critical", "under", "over"])
def test_step_response_matches_the_analytic_second_order_response(B):
    A, K, f = 1.0, 25.0, 7.0
    imp = Impedance([A], [B], [K])
    dt = 1e-3
    xa, xda, xdda = _run(imp, np.array([f]), dt, 3000)
    t = dt * np.arange(3000)
    wn, zeta = np.sqrt(K / A), B / (2 * np.sqrt(A * K))
    if zeta < 1:
        wd = wn * np.sqrt(1 - zeta**2)
        x = (
            f
            / K
            * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
        )
    elif zeta == 1:
        x = f / K * (1 - (1 + wn * t) * np.exp(-wn * t))
    else:
        r1, r2 = -wn * (zeta - np.sqrt(zeta**2 - 1)), -wn * (zeta + np.sqrt(zeta**2 - 1))
        x = f / K * (1 + (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r1 - r2))
    assert np.abs(xa[:, 0] - x).max() < 1e-12
    # and the reported acceleration is the filter's own: A xdd + B xd + K x = f
    assert np.allclose(A * xdda[:, 0] + B * xda[:, 0] + K * xa[:, 0], f, atol=1e-12)


def test_matrices_must_be_spd():
    with pytest.raises(ConfigError, match="impedance stiffness K must be symmetric"):
        Impedance(np.eye(2), np.eye(2), [[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(
        ConfigError,
        match=r"impedance damping B must be positive definite; got eigenvalues \[-1.0, 1.0\]",
    ):
        Impedance(np.eye(2), [1.0, -1.0], np.eye(2))
    with pytest.raises(ConfigError, match=r"shape \(2, 2\) or \(2,\); got shape \(3,\)"):
        Impedance(np.eye(2), np.eye(2), [1.0, 2.0, 3.0])


def _integral(y, dt):
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * dt)])


def test_a_bound_clips_the_acceleration_and_keeps_the_state_its_integral():
    """A 10 N step, whose A^-1 f = 10 m/s^2 is five times the bound: |xdd_a| <= a_b at every
    sample, and x_a, xd_a stay the integrals of the reported xdd_a, up to the sampling: the
    acceleration is reported at the start of each period, so xd_a departs from its trapezoid
    integral by O(dt) (halving dt halves it) and x_a from xd_a's by O(dt^2).
    """
    bound, imp = 2.0, Impedance([1.0], [10.0], [25.0], max_acceleration=2.0)
    free = _run(Impedance([1.0], [10.0], [25.0]), np.array([10.0]), 1e-3, 6000)
    assert np.abs(free[2]).max() == pytest.approx(10.0)  # unbounded: A^-1 f at once
    gaps = []
    for dt in (1e-3, 5e-4):
        xa, xda, xdda = (v[:, 0] for v in _run(imp, np.array([10.0]), dt, int(6.0 / dt)))
        assert np.abs(xdda).max() == bound  # clipped, never beyond
        assert np.mean(np.abs(xdda) == bound) > 0.04  # the clip was active for a while
        gaps.append(np.abs(_integral(xdda, dt) - xda).max() / np.abs(xda).max())
        assert np.abs(_integral(xda, dt) - xa).max() < 1e-5 * np.abs(xa).max()
        # it settles where the unbounded filter does, K^-1 f
        assert xa[-1] == pytest.approx(10.0 / 25.0, rel=1e-6)
    assert gaps[0] < 0.01 and gaps[1] == pytest.approx(gaps[0] / 2, rel=0.05)


def test_a_bound_that_never_clips_leaves_the_filter_as_it_is():
    f = lambda t: np.array([np.sin(3.0 * t), 0.5 * np.cos(2.0 * t)])  # noqa: E731
    free = _run(Impedance([1.0, 1.0], [10.0, 10.0], [25.0, 25.0]), f, 1e-3, 3000)
    wide = _run(Impedance([1.0, 1.0], [10.0, 10.0], [25.0, 25.0], max_acceleration=100.0),
                f, 1e-3, 3000)  # fmt: skip
    for a, b in zip(free, wide, strict=True):
        assert np.array_equal(a, b)  # f_in = f + A (clip(xdd) - xdd) = f exactly


@pytest.mark.parametrize("bound", [0.0, -1.0, np.inf, [1.0, 2.0, 3.0]])
def test_a_bad_bound_is_refused(bound):
    with pytest.raises(
        ConfigError, match="impedance max_acceleration must be 2 finite numbers > 0"
    ):
        Impedance(np.eye(2), np.eye(2), np.eye(2), max_acceleration=bound)
