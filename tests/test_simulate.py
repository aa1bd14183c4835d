"""The closed loop: integrator order, guards, results."""

from dataclasses import replace

import numpy as np
import pytest

from varigain.errors import SimulationError
from varigain.result import Result
from varigain.simulate import simulate


def test_rk4_converges_at_fourth_order(paper):
    """Error of the joint trajectory against 64 steps per period, for 1, 2, 4, 8 steps."""
    settings = replace(paper.settings, horizon=1.0)
    c = paper.controllers[1]
    ref = simulate(
        paper.plant, c, paper.trajectory, paper.q0, replace(settings, plant_substeps=64)
    )
    subs = np.array([1, 2, 4, 8])
    errs = [np.abs(simulate(paper.plant, c, paper.trajectory, paper.q0,
                            replace(settings, plant_substeps=int(s))).q - ref.q).max()
            for s in subs]  # fmt: skip
    slope = np.polyfit(np.log(1.0 / subs), np.log(errs), 1)[0]
    assert 3.5 < slope < 6.0, (errs, slope)
    assert errs[0] < 1e-6  # the default (1 step per ms) is accurate to below a micro-radian


def test_joint_limit_guard_stops_and_keeps_the_partial_result(paper):
    plant = replace(paper.plant, friction=replace(paper.plant.friction, coulomb_scale=1.0))
    with pytest.raises(
        SimulationError, match=r"variable: a joint left its limits at t = 0\.\d+ s, q = \["
    ) as err:
        simulate(plant, paper.controllers[1], paper.trajectory, paper.q0, paper.settings)
    partial = err.value.result
    assert isinstance(partial, Result) and not partial.complete
    assert 0 < len(partial.t) < paper.settings.steps + 1
    assert (
        partial.q[-1, 0] > plant.robot.joint_limits[0, 1]
        or partial.q[-1, 0] < plant.robot.joint_limits[0, 0]
    )


def test_singularity_guard(paper):
    settings = replace(paper.settings, max_condition=2.0)
    with pytest.raises(SimulationError, match="near-singular at t = 0.0000 s"):
        simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, settings)


def test_result_round_trips_through_npz_and_csv(paper_runs, tmp_path):
    res = paper_runs["variable"]
    res.save(tmp_path / "v.npz")
    back = Result.load(tmp_path / "v.npz")
    assert back.equal(res) and back.controller == "variable" and back.complete
    res.to_csv(tmp_path / "v.csv")
    header = (tmp_path / "v.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t [s]" and "error_1 [m]" in header and "voltage_3 [V]" in header
    data = np.loadtxt(tmp_path / "v.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(res.t), len(header))
    assert np.allclose(
        data[:, header.index("error_1 [m]")], res.error[:, 0], rtol=1e-9, atol=1e-15
    )


def test_a_run_is_deterministic(paper, paper_runs):
    again = simulate(paper.plant, paper.controllers[1], paper.trajectory, paper.q0, paper.settings)
    assert again.equal(paper_runs["variable"])
