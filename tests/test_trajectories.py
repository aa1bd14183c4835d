"""Reference trajectories: analytic derivatives against finite differences, eq. (22)."""

import numpy as np
import pytest

from varigain.errors import ConfigError
from varigain.trajectories import circle, hold, min_jerk, paper_eq22

TRAJECTORIES = {
    "eq22": paper_eq22(),
    "hold": hold([0.3, 0.2, 0.56]),
    "min_jerk": min_jerk([0.0, 0.22, 0.56], [0.3, 0.2, 0.56], 2.0, t0=0.5),
    "circle": circle([0.3, 0.2, 0.56], 0.05, 1.5, phase=0.3),
}


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_derivatives_are_consistent(name):
    traj = TRAJECTORIES[name]
    h = 1e-6
    for t in np.linspace(0.01, 6.0, 37):
        x, xd, xdd = traj.at(t)
        xp, xdp, _ = traj.at(t + h)
        xm, xdm, _ = traj.at(t - h)
        assert np.allclose((xp - xm) / (2 * h), xd, atol=1e-8)
        assert np.allclose((xdp - xdm) / (2 * h), xdd, atol=1e-7)


def test_eq22_as_printed():
    traj = paper_eq22()
    for t in (0.0, 0.7, 3.0, 11.0):
        s = 0.05 * (1 - np.exp(-2 * t**4)) * np.sin(t)
        x, _, _ = traj.at(t)
        assert np.allclose(x, [0.3 + s, 0.2 - s, 0.56], atol=1e-15)
    # starts at rest at the centre
    x0, xd0, xdd0 = traj.at(0.0)
    assert np.allclose(x0, [0.3, 0.2, 0.56]) and not xd0.any() and not xdd0.any()


def test_peak_acceleration_is_computed_from_the_trajectory():
    peak = paper_eq22().peak_acceleration(20.0)
    t = np.linspace(0, 20, 200001)
    dense = max(abs(paper_eq22().at(s)[2][0]) for s in t[::10])
    assert peak[0] == pytest.approx(dense, rel=1e-4)
    assert peak[0] == peak[1] and peak[2] == 0.0


def test_min_jerk_ends_at_rest_on_the_goal():
    traj = TRAJECTORIES["min_jerk"]
    x, xd, xdd = traj.at(2.5)
    assert np.allclose(x, [0.3, 0.2, 0.56]) and not xd.any() and not xdd.any()


def test_validation():
    with pytest.raises(ConfigError, match="u and v must be orthonormal"):
        circle([0, 0, 0], 0.1, 1.0, u=(1, 0, 0), v=(1, 0, 0))
    with pytest.raises(ConfigError, match="duration must be a finite number > 0 s; got 0"):
        min_jerk([0, 0, 0], [1, 0, 0], 0)
