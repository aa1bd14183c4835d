"""The plant step follows the stiffness (varigain.plant.stiffness, issue 27 item 3)."""

from dataclasses import replace

import numpy as np
import pytest

from varigain import scenario
from varigain.analysis.metrics import summary
from varigain.plant import PlaneContact
from varigain.plant.stiffness import HL_TARGET, rates, substeps_for
from varigain.sim.simulate import simulate

NO_CONTACT = PlaneContact()  # disabled: free motion


def test_the_rates_of_a_mass_are_the_textbook_ones():
    """One mass m: friction slope d gives the real rate d / m; a spring k under the tool gives
    an undamped pair +-i sqrt(k / m); both together the larger root of m s^2 + d s + k."""
    m, d, k = 2.0, 3000.0, 1.0e4
    M, J = np.array([[m]]), np.array([[1.0]])
    f, c, total = rates(M, J, np.array([d]), NO_CONTACT, 0.0)
    assert f == pytest.approx(d / m) and c == 0.0 and total == pytest.approx(d / m)
    plane = PlaneContact(normal=np.array([1.0]), stiffness=k, enabled=True)
    f, c, total = rates(M, J, np.array([0.0]), plane, 0.0)
    assert c == pytest.approx(np.sqrt(k / m))
    f, c, total = rates(M, J, np.array([d]), plane, 0.0)
    assert total == pytest.approx(np.abs(np.roots([m, d, k])).max())


def test_the_steps_per_period_are_the_fewest_that_keep_h_lambda_at_the_target():
    assert substeps_for(0.0, 1e-3, 100) == 1
    assert substeps_for(HL_TARGET / 1e-3, 1e-3, 100) == 1  # exactly at the target
    assert substeps_for(2550.0, 1e-3, 100) == 2
    assert substeps_for(1e9, 1e-3, 100) == 100  # capped


def _paper(coulomb_scale=None, **simulation):
    doc, _ = scenario.load_document("paper")
    if coulomb_scale is not None:
        friction = {**doc["plant"]["friction"], "coulomb_scale": coulomb_scale}
        doc = {**doc, "plant": {**doc["plant"], "friction": friction}}
    doc = {**doc, "simulation": {**doc["simulation"], **simulation}}
    return scenario.build(doc, only=["variable"])


def test_a_scenario_gets_the_steps_its_plant_needs_unless_it_fixes_them():
    """The paper's friction at 0.03 of the data sheet has h |lambda| = 2.55 at one step: two
    steps. A scenario's own plant_substeps or plant_step stays as given."""
    assert _paper().settings.plant_substeps == 2
    assert _paper(0.2).settings.plant_substeps == 9
    assert _paper(plant_substeps=1).settings.plant_substeps == 1
    assert _paper(plant_step=2.5e-4).settings.plant_substeps == 4


def test_the_coulomb_sweeps_rows_are_within_1_percent_of_a_tenth_of_the_step():
    """At 0.1 and 0.2 of the data sheet's friction, the steady RMS error at the automatic step
    is within 1 % of the run at a tenth of it, on every axis; one step per period (the old
    default) is not, on z at 0.2: the test can tell."""
    for scale in (0.1, 0.2):
        exp = _paper(scale)
        c, k = exp.controllers[0], exp.settings.plant_substeps

        def rms(steps: int, exp=exp, c=c) -> np.ndarray:
            res = simulate(exp.plant, c, exp.trajectory, exp.q0,
                           replace(exp.settings, plant_substeps=steps))  # fmt: skip
            return np.array(
                summary(res, exp.steady_start, exp.settling_band)["steady_rms_error_m"]
            )

        fine = rms(10 * k)
        assert np.all(np.abs(rms(k) / fine - 1.0) <= 0.01), (scale, k)
        if scale == 0.2:
            assert np.abs(rms(1) / fine - 1.0).max() > 0.01
