"""The built-in plant one period at a time (varigain.plant.stepped) is the compiled loop's plant.

A peer controller runs behind it through simulate_external; the comparison with varigain's own
laws is fair only if this plant is the one they run against. Behind ControllerStep it must give
the compiled loop's run: free motion with friction (the paper) and pressing a plane through the
sensor model (polish).
"""

from dataclasses import replace

import numpy as np
import pytest

from varigain import scenario
from varigain.sim.external import SteppedPlant, simulate_external
from varigain.sim.simulate import simulate


@pytest.mark.parametrize(
    ("name", "horizon", "only"), [("paper", 2.0, None), ("polish", 1.0, ["constant", "drives"])]
)
def test_the_stepped_plant_reproduces_the_compiled_loop(name, horizon, only):
    doc, _ = scenario.load_document(name)
    exp = scenario.build(doc, only=only)
    settings = replace(exp.settings, horizon=horizon)
    for c in exp.controllers:
        loop = simulate(exp.plant, c, exp.trajectory, exp.q0, settings)
        stepped = simulate_external(SteppedPlant(exp.plant, settings.plant_substeps),
                                    exp.plant.robot, c, exp.trajectory, exp.q0, settings,
                                    drive_limits=exp.plant.drive_limits,
                                    sensor=exp.plant.sensor)  # fmt: skip
        assert stepped.complete and len(stepped.t) == len(loop.t)
        assert np.abs(stepped.x - loop.x).max() <= 1e-12, c.name
        assert np.abs(stepped.force - loop.force).max() <= 1e-8 * max(
            1.0, np.abs(loop.force).max()
        )
        assert np.abs(stepped.tau - loop.tau).max() <= 1e-8, c.name
        assert np.array_equal(stepped.saturation, loop.saturation), c.name
