"""The single-step API runs the very law of the simulation loop."""

import numpy as np
import pytest

from varigain.app import background
from varigain.errors import SingularityError
from varigain.sim.step import ControllerStep


@pytest.mark.parametrize("name", ["constant", "variable"])
def test_step_reproduces_the_loop_to_within_the_rounding_of_its_reference(paper, paper_runs, name):
    """The same measured state gives the same torque, to within what rounding explains.

    Both call the same compiled law (:func:`varigain.sim.law_kernels.law_kernel`), and the model and
    the reference are compiled into each with ``contract`` fast-math (_numerics.FASTMATH),
    which lets LLVM fuse multiply-adds in each as it sees fit. Measured: the task position is
    bit for bit the loop's on every sample, while the reference x_d(t) of the enveloped sine
    differs by an ulp or two (of its scale over the run) on about 1 sample in 30 (``c + A f``
    fused in one function and not in the other). The law multiplies that ulp by
    its gains, so tau may differ by up to the reference's rounding times M J^-1 and the
    largest gains (kp(0), kv(0): a saturating gain's slope is largest at zero error), plus
    4 ulp of tau for the law's own rounding; 22 ulp of tau were seen on the variable law,
    whose tanh gains are high near zero error.
    """
    res = paper_runs[name]
    c = next(c for c in paper.controllers if c.name == name)
    step = ControllerStep(paper.robot, c, paper.trajectory, paper.settings.control_period)
    views = step._flat.views
    kp0, kv0 = (g.max() for g in c.gains.at(np.zeros(3), np.zeros(3)))
    exact = 0
    for k in range(3000):
        tau = step.step(res.t[k], res.q[k], res.qd[k], res.force[k])
        assert np.array_equal(views.terms.p, res.x[k]), k  # the model: same code, same bits
        moved = []
        for row, loop_row in zip(views.state.des, (res.x_des, res.xd_des, res.xdd_des),
                                 strict=True):  # fmt: skip
            gap = np.abs(row - loop_row[k])  # a few ulp of the quantity's scale at most
            assert np.all(gap <= 4 * np.spacing(np.abs(loop_row).max())), (k, gap)
            moved.append(gap.max())
        explained = 2.0 * np.abs(views.terms.M @ views.work.Jinv).sum(axis=1).max() * (
            kp0 * moved[0] + kv0 * moved[1] + moved[2])  # fmt: skip
        allowed = 4 * np.spacing(np.abs(res.tau_cmd[k]).max()) + explained
        assert np.abs(tau - res.tau_cmd[k]).max() <= allowed, k
        exact += np.array_equal(tau, res.tau_cmd[k])
    assert exact >= 1500
    step.reset()
    again = step.step(res.t[0], res.q[0], res.qd[0], res.force[0])
    assert np.abs(again - res.tau_cmd[0]).max() <= 4 * np.spacing(np.abs(again).max())


def test_the_step_calls_the_law_with_the_types_the_loop_gives_it(paper):
    """The loop and the step call one compiled law (the form's ``sample_law``,
    :func:`varigain.sim.law_kernels.law_kernel`), and the step's views of its buffers have the
    types of the loop's arrays, C-contiguous: numba compiles the law once for both (5 s of a
    step's compile otherwise, measured on the paper's PUMA).

    The law is typed here for the step's views, in a kernel of the test's own: a loop or a
    step loaded from numba's cache types nothing in this process. Its one signature must be
    that of the same data as Python holds it, the arrays the loop passes or makes."""
    import numba
    from numba.core import types

    from varigain.sim.forms import loop_module

    c = paper.controllers[1]
    module = loop_module("auto", paper.robot, paper.robot, c.task_of(paper.robot))
    unpack, sample_law = module.unpack_step, module.sample_law
    step = ControllerStep(paper.robot, c, paper.trajectory, paper.settings.control_period)
    floats, ints, table = step._buffers

    @numba.njit
    def law_on_the_views(floats, ints, table, q, qd, f):
        control, _, terms, work, state = unpack(floats, ints, table)
        return sample_law(control.law, state.impedance, q, qd, f, state.des, terms, work)

    q, zeros = paper.robot.home.astype(float), np.zeros(3)
    law_on_the_views(floats.copy(), ints, table, q, zeros, zeros)
    views = step._flat.views
    held = (views.control.law, views.state.impedance, q, zeros, zeros, views.state.des,
            views.terms, views.work)  # fmt: skip
    assert set(sample_law.signatures) == {tuple(numba.typeof(a) for a in held)}
    # what a compile of the law beside the terms (varigain.app.background.law_beside) gives it
    beside = tuple(numba.typeof(a) for a in background.law_arguments(paper))
    assert set(sample_law.signatures) == {beside}

    def arrays(t):
        if isinstance(t, types.Array):
            return [t]
        return [a for item in getattr(t, "types", ()) for a in arrays(item)]

    layouts = {a.layout for sig in sample_law.signatures for t in sig for a in arrays(t)}
    assert layouts == {"C"}


def test_step_refuses_a_singular_jacobian(paper):
    step = ControllerStep(paper.robot, paper.controllers[0], paper.trajectory, max_condition=2.0)
    with pytest.raises(SingularityError, match="condition number .* exceeds the threshold 2"):
        step.step(0.0, paper.q0, np.zeros(3), np.zeros(3))


# -- safe to drive hardware with: every bad input is refused, and refused without side effects
@pytest.fixture
def stepper(paper):
    return ControllerStep(paper.robot, paper.controllers[1], paper.trajectory)


def _state(step):
    return step._flat.floats.copy(), step._flat.ints.copy()


@pytest.mark.parametrize(
    "args,message",
    [
        (
            (0.0, np.zeros(2), np.zeros(3), np.zeros(3)),
            "step(): q must have shape (3,); got shape (2,)",
        ),
        (
            (0.0, np.zeros(3), np.zeros(1), np.zeros(3)),
            "step(): qd must have shape (3,); got shape (1,)",
        ),
        (
            (0.0, np.zeros(3), np.zeros(3), np.zeros(0)),
            "step(): force must have shape (3,); got shape (0,)",
        ),
        (
            (0.0, np.zeros((1, 3)), np.zeros(3), np.zeros(3)),
            "step(): q must have shape (3,); got shape (1, 3)",
        ),
        (
            (0.0, "abc", np.zeros(3), np.zeros(3)),
            "step(): q must be real numbers, shape (3,); got str",
        ),
        (
            (0.0, np.zeros(3), np.array(["a", "b", "c"]), np.zeros(3)),
            "step(): qd must be real numbers, shape (3,); got <U1 array",
        ),
        (
            (0.0, np.zeros(3), np.zeros(3), None),
            "step(): force must be real numbers, shape (3,); got object array",
        ),
        (
            ("now", np.zeros(3), np.zeros(3), np.zeros(3)),
            "step(): t must be a real number [s]; got str",
        ),
        ((np.nan, np.zeros(3), np.zeros(3), np.zeros(3)), "step(): t must be finite; got nan"),
        (
            (0.0, np.array([0.0, np.nan, 0.0]), np.zeros(3), np.zeros(3)),
            "step(): q[1] is nan, not a finite number; the controller's state is unchanged",
        ),
        (
            (0.0, np.zeros(3), np.zeros(3), np.array([0.0, 0.0, np.inf])),
            "step(): force[2] is inf, not a finite number",
        ),
        ((0.0, [0.0, 0.0, float("nan")], np.zeros(3), np.zeros(3)), "step(): q[2] is nan"),
    ],
)
def test_step_refuses_bad_input_by_name_and_keeps_its_state(paper, stepper, args, message):
    q0 = paper.q0
    stepper.step(0.0, q0, np.full(3, 0.1), np.array([0.0, 0.0, 2.0]))  # a filter state to keep
    before = _state(stepper)
    with pytest.raises(ValueError) as info:
        stepper.step(*args)
    assert message in str(info.value)
    after = _state(stepper)
    same = [np.array_equal(b, a, equal_nan=True) for b, a in zip(before, after, strict=True)]
    assert all(same)  # NaN: the drives law's "no previous sample"


def test_step_accepts_lists_ints_and_float32_as_float64(paper, stepper):
    q, qd, f = paper.q0, np.array([0.1, -0.2, 0.05]), np.array([0.0, 0.0, 3.0])
    ref = ControllerStep(paper.robot, paper.controllers[1], paper.trajectory)
    expected = ref.step(1.0, q, qd, f).copy()
    got = stepper.step(1, list(q), tuple(qd), f.astype(np.float32).astype(np.float64))
    assert np.array_equal(got, expected)
    stepper.reset()
    ref.reset()
    q32 = q.astype(np.float32)
    assert np.array_equal(stepper.step(0.5, q32, qd[::1], [0, 0, 3]),
                          ref.step(0.5, q32.astype(np.float64), qd, f))  # fmt: skip
    strided = np.zeros(6)[::2]  # a view that is not C-contiguous: copied, not misread
    assert np.all(np.isfinite(stepper.step(0.0, q, strided, strided)))


@pytest.mark.parametrize(
    ("bad", "error", "message"),
    [
        ("force", ValueError, "force"),  # a non-finite input, refused before any state changes
        # finite inputs whose torque overflows (1e200 rad/s squares past the largest double):
        # never inf or NaN returned, the impedance's state left as it was
        ("qd", "SimulationError", "commanded torque at t = 0.01 s is not finite"),
    ],
)
def test_one_bad_sample_does_not_poison_later_steps(paper, bad, error, message):
    """After a refused sample the controller continues exactly as if it had never come."""
    from varigain import errors

    error = getattr(errors, error) if isinstance(error, str) else error
    q, qd, f = paper.q0, np.array([0.1, -0.2, 0.05]), np.array([0.0, 0.0, 3.0])
    wrong = {"force": (qd, np.array([np.nan, 0.0, 0.0])), "qd": (np.full(3, 1e200), f)}[bad]
    clean = ControllerStep(paper.robot, paper.controllers[1], paper.trajectory)
    hit = ControllerStep(paper.robot, paper.controllers[1], paper.trajectory)
    for k in range(20):
        t = k * 1e-3
        if k == 10:
            with pytest.raises(error, match=message):
                hit.step(t, q, *wrong)
        assert np.array_equal(hit.step(t, q, qd, f), clean.step(t, q, qd, f)), k
