"""The impedance filter of eq. (5), discretised exactly."""

import numpy as np
import pytest

from varigain.control.impedance import Impedance, impedance_output, impedance_update
from varigain.errors import ConfigError


def _run(imp, force, dt, steps):
    d = imp.discretise(dt)
    m = imp.dim
    state, scratch = np.zeros(2 * m), np.zeros(2 * m)
    xa, xda, xdda = np.zeros(m), np.zeros(m), np.zeros(m)
    out = []
    for _ in range(steps):
        impedance_output(d.ainv, d.damping, d.stiffness, state, force, xa, xda, xdda)
        out.append((xa.copy(), xda.copy(), xdda.copy()))
        impedance_update(d.phi, d.gamma, state, force, scratch)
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
