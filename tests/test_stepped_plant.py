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


@pytest.mark.parametrize(
    ("guard", "value"),
    [("max_joint_speed", 0.05), ("max_condition", 5.0), ("joint_limit_guard", True)],
)
def test_both_loops_stop_at_the_same_guard_with_the_same_words(guard, value):
    """The guards and stop messages exist once (varigain.sim.guards): the compiled loop and
    the loop around any plant stop on the same sample and say the same thing."""
    from varigain.errors import SimulationError

    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["variable"])
    (c,) = exp.controllers
    settings = replace(exp.settings, horizon=1.0, **{guard: value})
    plant = exp.plant
    if guard == "joint_limit_guard":  # limits 1 mrad either side of the start: the path leaves
        limits = plant.robot.joint_limits.copy()
        limits[:] = np.column_stack([exp.q0 - 1e-3, exp.q0 + 1e-3])
        robot = replace(plant.robot, joint_limits=limits)
        plant = replace(plant, robot=robot)
    with pytest.raises(SimulationError) as loop:
        simulate(plant, c, exp.trajectory, exp.q0, settings)
    with pytest.raises(SimulationError) as stepped:
        simulate_external(SteppedPlant(plant, settings.plant_substeps), plant.robot, c,
                          exp.trajectory, exp.q0, settings, drive_limits=plant.drive_limits,
                          sensor=plant.sensor)  # fmt: skip
    assert str(loop.value) == str(stepped.value)
    assert loop.value.result.message == stepped.value.result.message != ""
    words = {"max_joint_speed": "exceeds max_joint_speed", "max_condition": "cond_F(J)",
             "joint_limit_guard": "a joint left its limits"}  # fmt: skip
    assert words[guard] in str(loop.value)
