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


def test_an_approach_starts_at_the_start_and_is_the_path_from_its_duration_on():
    """trajectory.approach: the offset to the start fades out with the min-jerk law."""
    from varigain.trajectories import approach, enveloped_sine

    path = enveloped_sine([0.3, 0.2, 0.56], [0.05, -0.05, 0.0])
    start = np.array([0.0, 0.22, 0.56])
    a = approach(path, start, 3.0)
    x, xd, xdd = a.at(0.0)
    assert np.allclose(x, start, atol=1e-15) and np.allclose(xd, path.at(0.0)[1])
    for t in (3.0, 3.5, 10.0):
        assert all(np.array_equal(u, v) for u, v in zip(a.at(t), path.at(t), strict=True))
    ts = np.linspace(0.0, 3.0, 3001)
    X, XD, XDD = a.sample(ts)
    assert np.allclose(np.gradient(X, ts, axis=0)[1:-1], XD[1:-1], atol=1e-5)
    assert np.allclose(np.gradient(XD, ts, axis=0)[1:-1], XDD[1:-1], atol=1e-4)
    assert a.bandwidth() >= 2 * np.pi / 3.0


def test_a_scenario_may_approach_its_path_instead_of_stepping_onto_it():
    from varigain import scenario
    from varigain.errors import ConfigError

    doc, _ = scenario.load_document("paper")
    doc["trajectory"]["approach"] = 3.0
    exp = scenario.build(doc, only=["constant"])
    assert np.allclose(exp.trajectory.at(0.0)[0], doc["robot"]["start"], atol=1e-15)
    assert exp.xdd0.max() < 1.0  # the step's transient is planned, not commanded at once
    doc["trajectory"]["approach"] = -1.0
    with pytest.raises(ConfigError, match=r"trajectory\.approach: expected a finite number > 0"):
        scenario.build(doc, only=["constant"])
