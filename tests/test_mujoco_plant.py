"""MuJoCo as a second plant: the paper's claims on both, the contact's sign, a clear message."""

from dataclasses import replace

import numpy as np
import pytest

from varigain import scenario
from varigain.errors import ConfigError
from varigain.scenario import build
from varigain.simulate import simulate

mujoco_plant = pytest.importorskip("varigain.mujoco_plant")
pytest.importorskip("mujoco")


def test_the_paper_on_mujoco_agrees_with_the_builtin_plant_on_what_its_claims_rest_on(paper):
    """Both plants on the balanced robot: the steady x, y errors of each law within 3 %, the
    saturated fraction within 0.1 % of the samples, the paths within 5 mm. (MuJoCo's dry
    friction is a constraint, not varigain's smoothed sign, and its contact is another model:
    the z error, set by the 0.003 N contact, is not compared.)"""
    robot, changed = mujoco_plant.balanced(paper.plant.robot)
    assert changed  # the data sheet's link 3 breaks MuJoCo's triangle inequality
    builtin = replace(paper.plant, robot=robot)
    for c in paper.controllers:
        a = simulate(builtin, c, paper.trajectory, paper.q0, paper.settings)
        b = mujoco_plant.simulate_mujoco(paper.plant, c, paper.trajectory, paper.q0,
                                         paper.settings)  # fmt: skip
        sa, sb = paper.summary(a, c), paper.summary(b, c)
        assert np.allclose(sb["steady_rms_error_m"][:2], sa["steady_rms_error_m"][:2],
                           rtol=0.03), (c.name, sa["steady_rms_error_m"], sb["steady_rms_error_m"])  # fmt: skip
        assert abs(sb["saturated_fraction"] - sa["saturated_fraction"]) < 1e-3, c.name
        assert np.abs(a.x - b.x).max() < 5e-3, c.name


def test_the_mujoco_contact_force_is_what_the_tool_exerts_on_the_plane():
    """Pressing with a 10 N target, the mean pressing force read from MuJoCo's contacts is the
    target (the impedance filter integrates the force error), so its sign and frame are right."""
    doc, _ = scenario.load_document("polish")
    exp = build(scenario.apply_overrides(doc, ["controllers.variable.a_max=[1.5, 10.0, 10.0]",
                                               "sensor.noise=0.0"]), only=["constant"])  # fmt: skip
    (c,) = exp.controllers
    res = mujoco_plant.simulate_mujoco(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    steady = res.t >= exp.steady_start
    pressing = -(res.force[steady] @ exp.plant.contact.normal)
    assert abs(pressing.mean() - 10.0) < 0.5, pressing.mean()


def test_without_mujoco_the_message_says_what_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ConfigError, match=r"pip install 'varigain\[mujoco\]'"):
        mujoco_plant.need_mujoco()
