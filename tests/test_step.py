"""The single-step API runs the very law of the simulation loop."""

import numpy as np
import pytest

from varigain.errors import SingularityError
from varigain.step import ControllerStep


@pytest.mark.parametrize("name", ["constant", "variable"])
def test_step_reproduces_the_loop_bit_for_bit(paper, paper_runs, name):
    res = paper_runs[name]
    c = next(c for c in paper.controllers if c.name == name)
    step = ControllerStep(paper.robot, c, paper.trajectory, paper.settings.control_period)
    for k in range(3000):
        tau = step.step(res.t[k], res.q[k], res.qd[k], res.force[k])
        assert np.array_equal(tau, res.tau_cmd[k]), k
    assert np.array_equal(step.cart[5], res.error[2999])  # row E of the law: x tilde
    step.reset()
    assert np.array_equal(step.step(res.t[0], res.q[0], res.qd[0], res.force[0]), res.tau_cmd[0])


def test_step_refuses_a_singular_jacobian(paper):
    step = ControllerStep(paper.robot, paper.controllers[0], paper.trajectory, max_condition=2.0)
    with pytest.raises(SingularityError, match="condition number .* exceeds the threshold 2"):
        step.step(0.0, paper.q0, np.zeros(3), np.zeros(3))
