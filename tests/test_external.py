"""An external plant behind the same controller: a pure-Python plant reproduces the built-in.

The example plant below is what a user writes around another engine: it integrates eq. (1)
with classical RK4 in Python, from the chain's model terms, the friction and the plane, and
knows nothing of the compiled loop. Behind ControllerStep it must give the built-in plant's run.
"""

from dataclasses import replace

import numpy as np
import pytest
from numpy_loop import NumpyLoop
from reference import rk4_step

from varigain.errors import ConfigError, SimulationError
from varigain.sim.external import simulate_external
from varigain.sim.simulate import simulate


class PythonPlant:
    """Eq. (1) by RK4 in Python: M qdd + C qd + g + friction + J^T f_m = tau."""

    def __init__(self, exp, substeps=None):
        self.robot, self.substeps = exp.plant.robot, substeps or exp.settings.plant_substeps
        self.physics = NumpyLoop(exp, 0)  # its friction and contact, written from the equations

    def _force(self, q, qd):
        t = self.robot.terms(q, qd)
        return self.physics.contact(t.p, t.J @ qd), t

    def reset(self, q0, qd0):
        self.q, self.qd = q0.copy(), qd0.copy()
        return self._force(self.q, self.qd)[0]

    def _accel(self, q, qd, tau):
        f, t = self._force(q, qd)
        rhs = tau - t.c - t.g - self.physics.friction(qd) - t.J.T @ f
        return np.linalg.solve(t.M, rhs)

    def step(self, tau, dt):
        h = dt / self.substeps
        q, qd = self.q, self.qd
        for _ in range(self.substeps):
            q, qd = rk4_step(self._accel, q, qd, tau, h)
        self.q, self.qd = q, qd
        return q, qd, self._force(q, qd)[0]


@pytest.mark.parametrize("index", [0, 1], ids=["constant", "variable"])
def test_a_python_plant_reproduces_the_built_in_plant(paper, index):
    settings = replace(paper.settings, horizon=2.0)
    c = paper.controllers[index]
    built_in = simulate(paper.plant, c, paper.trajectory, paper.q0, settings)
    external = simulate_external(PythonPlant(paper), paper.plant.robot, c, paper.trajectory,
                                 paper.q0, settings)  # fmt: skip
    assert external.complete and len(external.t) == len(built_in.t)
    assert np.abs(external.x - built_in.x).max() <= 1e-9
    assert np.abs(external.tau - built_in.tau).max() <= 1e-6
    assert np.array_equal(external.saturation, built_in.saturation)
    assert np.allclose(external.lyapunov, built_in.lyapunov, rtol=1e-6, atol=1e-12)


def test_an_external_plant_that_returns_the_wrong_shape_is_named(paper):
    class Broken(PythonPlant):
        def step(self, tau, dt):
            q, qd, f = super().step(tau, dt)
            return q, qd, f[:2]

    with pytest.raises(
        ConfigError, match=r"the plant's step\(\) returned f_m of shape \(2,\); expected \(3,\)"
    ):
        simulate_external(Broken(paper), paper.plant.robot, paper.controllers[0],
                          paper.trajectory, paper.q0, replace(paper.settings, horizon=0.01))  # fmt: skip


def test_an_external_run_stops_at_a_guard_with_its_partial_result(paper):
    class Runaway(PythonPlant):
        def step(self, tau, dt):
            q, qd, f = super().step(tau, dt)
            return q, qd + 2e3, f  # a joint speed past max_joint_speed

    with pytest.raises(SimulationError, match="the state diverged") as info:
        simulate_external(Runaway(paper), paper.plant.robot, paper.controllers[0],
                          paper.trajectory, paper.q0, replace(paper.settings, horizon=1.0))  # fmt: skip
    assert not info.value.result.complete and len(info.value.result.t) < 1001
