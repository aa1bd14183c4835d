"""Systems beyond arms (varigain.systems): the model's checks, and closed-loop runs checked by SciPy.

The plant's integration is checked period by period against SciPy's ``solve_ivp`` of the
user's own functions as written (not compiled), the law's inputs against the inverse dynamics
computed here in NumPy, and the spacecraft's MRP model against Euler's equations.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from varigain.control.controller import Controller
from varigain.control.gains import constant_gains, saturating_gains
from varigain.control.impedance import Impedance
from varigain.errors import ModelError
from varigain.plant.contact import PlaneContact
from varigain.plant.plant import Plant
from varigain.sim.forms import loop_module
from varigain.sim.settings import Settings
from varigain.sim.simulate import simulate
from varigain.systems import ActuatorLimits, System, load_file
from varigain.systems.shipped import maglev, spacecraft
from varigain.trajectories import hold, min_jerk


@pytest.fixture(scope="module")
def ball():
    return maglev()


@pytest.fixture(scope="module")
def craft():
    return spacecraft()


def _impedance(m):
    return Impedance(np.eye(m), 10 * np.eye(m), 25 * np.eye(m))


def _run(system, controller, trajectory, q0, horizon, qd0=None):
    m = len(system.outputs)
    plant = Plant(robot=system, contact=PlaneContact(normal=np.ones(m)))
    return simulate(plant, controller, trajectory, q0, Settings(horizon=horizon), qd0=qd0)


#: Each system's closed-loop case: the controller, its reference, q0, the horizon [s], qd0.
CASES = {
    "ball": (Controller("tanh", saturating_gains([400.0], [5.0]), _impedance(1)),
             min_jerk([0.01], [0.015], 0.5, t0=0.1), [0.01], 1.0, None),
    "craft": (Controller("tanh", saturating_gains([0.5] * 3, [0.01] * 3), _impedance(3)),
              # 120 deg about (1, 1, 1)
              min_jerk(np.zeros(3), np.tan(np.radians(120.0) / 4) * np.ones(3) / np.sqrt(3),
                       20.0, t0=0.5), np.zeros(3), 25.0, [0.002, -0.001, 0.0]),
}  # fmt: skip


@pytest.fixture(scope="module")
def ball_run(ball):
    ctl, reference, q0, horizon, qd0 = CASES["ball"]
    return _run(ball, ctl, reference, q0, horizon, qd0)


@pytest.fixture(scope="module")
def craft_run(craft):
    ctl, reference, q0, horizon, qd0 = CASES["craft"]
    return _run(craft, ctl, reference, q0, horizon, qd0)


def _plant_matches_scipy(system, res, every):
    """Each checked period: the loop's q and qd at t_k+1 against solve_ivp's from its t_k."""
    n, dt = system.dof, res.t[1] - res.t[0]
    worst = 0.0
    for k in range(0, res.t.shape[0] - 1, every):
        u = res.tau[k].copy()  # the inputs delivered, held over the period

        def rhs(_t, s, u=u):
            return np.concatenate([s[n:], system.accelerations(s[:n], s[n:], u)])

        sol = solve_ivp(rhs, (0.0, dt), np.concatenate([res.q[k], res.qd[k]]), method="DOP853",
                        rtol=1e-12, atol=1e-15)  # fmt: skip
        assert sol.success
        worst = max(
            worst,
            np.abs(sol.y[:n, -1] - res.q[k + 1]).max(),
            np.abs(sol.y[n:, -1] - res.qd[k + 1]).max(),
        )
    return worst


def test_the_maglev_plant_equals_scipys_integration_of_the_written_functions(ball, ball_run):
    assert _plant_matches_scipy(ball, ball_run, every=10) < 1e-9


def test_the_spacecraft_plant_equals_scipys_integration_of_the_written_functions(craft, craft_run):
    assert _plant_matches_scipy(craft, craft_run, every=250) < 1e-9


@pytest.mark.parametrize("which", ["ball", "craft"])
def test_the_law_commands_the_inputs_of_the_inverse_dynamics(which, request):
    """u = G(q)^-1 (M J^-1 (a - Jdot qd) + h) at every checked sample, from the written model."""
    system = request.getfixturevalue(which)
    res = request.getfixturevalue(f"{which}_run")
    py, p, n = system.functions.python, np.array(system.params), system.dof
    m = len(system.outputs)
    for k in range(0, res.t.shape[0], 97):
        q, qd = res.q[k], res.qd[k]
        M, h, G = np.zeros((n, n)), np.zeros(n), np.eye(n)
        y, J, jd = np.zeros(m), np.zeros((m, n)), np.zeros(m)
        py["inertia"](p, q, M)
        py["bias"](p, q, qd, h)
        py["actuation"](p, q, G)
        py["output"](p, q, qd, y, J, jd)
        tau = M @ np.linalg.solve(J, res.accel_cmd[k] - jd) + h
        u = np.linalg.solve(G, tau)
        np.testing.assert_allclose(res.tau_cmd[k], u, rtol=1e-10, atol=1e-12 * np.abs(u).max())
        np.testing.assert_allclose(res.x[k], y, rtol=0, atol=1e-15)


def test_the_listing_of_the_shipped_systems_is_theirs(ball, craft):
    from varigain.systems.shipped import SUMMARIES, fivebar

    for system in (ball, craft, fivebar()):
        assert SUMMARIES[system.name] == (system.dof, system.description)


def test_the_closed_loops_track_their_references(ball_run, craft_run):
    assert ball_run.complete and craft_run.complete
    assert np.abs(ball_run.x[-1] - 0.015).max() < 1e-6  # m
    goal = np.tan(np.radians(120.0) / 4) / np.sqrt(3)
    assert np.abs(craft_run.x[-1] - goal).max() < 1e-5  # MRP
    assert np.abs(craft_run.tau).max() <= 0.1  # N m: within the wheels' limits


def test_the_inputs_are_clipped_to_the_limits_and_flagged(ball):
    """A step of 4 mm towards the magnet under a stiff constant PD (k_p = 1e4 1/s^2) asks for
    more current than the coil has (u = m (g - a) z^2 / k: 5.1 A^2 at first)."""
    ctl = Controller("pd", constant_gains([1.0e4]), _impedance(1))
    res = _run(ball, ctl, hold([0.006]), [0.01], 0.3)
    assert res.tau_cmd.max() > 4.0 or res.tau_cmd.min() < 0.0  # asked beyond [0, 4] A^2
    assert res.tau.min() >= 0.0 and res.tau.max() <= 4.0
    clipped = (res.tau_cmd < 0.0) | (res.tau_cmd > 4.0)
    assert np.array_equal(res.saturation[:, 0] > 0, clipped[:, 0])


def test_the_spacecraft_model_is_eulers_equations(craft):
    """sigma_ddot from M, h, G equals d/dt (B omega / 4) with omega_dot from Euler's equations."""
    rng = np.random.default_rng(3)
    p = craft.params
    J = np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])

    def b_matrix(s):
        x = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
        return (1 - s @ s) * np.eye(3) + 2 * x + 2 * np.outer(s, s)

    for _ in range(20):
        s, u = rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.1, 0.1, 3)
        w = rng.normal(scale=0.2, size=3)
        sd = b_matrix(s) @ w / 4
        wd = np.linalg.solve(J, u - np.cross(w, J @ w))
        eps = 1e-6  # dB/dt by a central difference along sigma_dot
        bd = (b_matrix(s + eps * sd) - b_matrix(s - eps * sd)) / (2 * eps)
        want = (bd @ w + b_matrix(s) @ wd) / 4
        np.testing.assert_allclose(craft.accelerations(s, sd, u), want, rtol=1e-7, atol=1e-12)


def test_new_parameters_run_the_same_compiled_loop(ball, ball_run):
    heavier = ball.with_params([0.06, 9.81, ball.params[2]])
    module = loop_module("auto", ball, ball, None)
    assert loop_module("auto", heavier, heavier, None) is module
    ctl = Controller("tanh", saturating_gains([400.0], [5.0]), _impedance(1))
    res = _run(heavier, ctl, hold([0.01]), [0.01], 0.2)
    assert module.compiled_forms() == 1
    # a heavier ball needs more current to hang at 10 mm: i^2 = m g z^2 / k
    assert res.tau[-1, 0] == pytest.approx(0.06 * 9.81 * 1e-4 / ball.params[2], rel=1e-6)
    assert ball_run.tau[0, 0] == pytest.approx(1.0, rel=1e-6)  # 1 A holds the 50 g ball


def _model_file(tmp_path, body, name="model.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


GOOD = """
    def inertia(p, q, M):
        M[0, 0] = p[0]

    def bias(p, q, qd, h):
        h[0] = p[1] * qd[0]

    def output(p, q, qd, y, J, jdqd):
        y[0] = q[0]
        J[0, 0] = 1.0
        jdqd[0] = 0.0
"""


def _system(path, params=(2.0, 0.5)):
    return System("test", load_file(path), np.array(params), ("x",), ("x",),
                  ActuatorLimits.symmetric([10.0]))  # fmt: skip


def test_a_users_file_loads_and_an_edit_is_a_new_model(tmp_path):
    path = _model_file(tmp_path, GOOD)
    first = _system(path)
    assert not first.functions.actuated
    np.testing.assert_array_equal(first.actuation([0.0]), np.eye(1))
    path.write_text(path.read_text().replace("p[1] * qd[0]", "2.0 * p[1] * qd[0]"))
    second = _system(path)
    assert second.functions.digest != first.functions.digest
    assert second.kernel_terms(second.default_task().data(), [0.0], [1.0]).c[0] == 1.0


@pytest.mark.parametrize(
    ("old", "new", "says"),
    [
        ("M[0, 0] = p[0]", "M[0, 0] = -p[0]", "not positive definite"),
        ("M[0, 0] = p[0]", "M[0, 0] = p[0]\n        M[1, 1] = p[0]", "IndexError"),
        ("h[0] = p[1] * qd[0]", "h[0] = float('nan')", "left h[0] unwritten or not finite"),
        ("h[0] = p[1] * qd[0]", "pass", "left h[0] unwritten"),
        ("J[0, 0] = 1.0", "J[0, 0] = 2.0", "not the derivative of y"),
        ("h[0] = p[1] * qd[0]", "h[0] = p[1] * qd[0] + len({'a': object()})",
         "numba cannot compile bias(p, q, qd, h)"),
    ],
)  # fmt: skip
def test_bad_models_are_refused_naming_the_function(tmp_path, old, new, says):
    path = _model_file(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ModelError, match=re.escape(says)):
        _system(path)


def test_helpers_of_the_file_are_compiled_and_their_faults_named(tmp_path):
    helper = "\n    def helper(v):\n        return 0.5 * v\n"
    fine = _system(_model_file(tmp_path, GOOD.replace("p[1] * qd[0]", "helper(p[1] * qd[0])")
                               + helper))  # fmt: skip
    assert fine.kernel_terms(fine.default_task().data(), [0.0], [2.0]).c[0] == 0.5
    bad = helper.replace("0.5 * v", "0.5 * v + len({'a': object()})")
    path = _model_file(tmp_path, GOOD.replace("p[1] * qd[0]", "helper(p[1] * qd[0])") + bad,
                       "bad_helper.py")  # fmt: skip
    with pytest.raises(
        ModelError,
        match=re.escape(
            "cannot compile what bias(p, q, qd, h) calls in bad_helper.py: Untyped global name"
        ),
    ):
        _system(path)


def test_a_model_without_a_required_function_or_file_is_refused(tmp_path):
    path = _model_file(tmp_path, GOOD.replace("def bias", "def other"))
    with pytest.raises(ModelError, match="has no function 'bias'"):
        _system(path)
    with pytest.raises(ModelError, match="cannot read the model file missing.py"):
        load_file(tmp_path / "missing.py")
    broken = _model_file(tmp_path, "raise RuntimeError('boom')\n", "broken.py")
    with pytest.raises(ModelError, match="broken.py failed as it was run: RuntimeError: boom"):
        load_file(broken)


def test_the_docs_example_runs_from_a_file_of_its_own(tmp_path, monkeypatch, capsys):
    """docs/systems.md's example, its two blocks: the model file, then its run, as a user would
    copy them."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "systems.md").read_text()
    example = page.split("## An example in a file of your own")[1].split("\n## ")[0]
    model_code, run_code = re.findall(r"```python\n(.*?)```", example, flags=re.S)
    assert len(model_code.splitlines()) + len(run_code.splitlines()) < 40
    (tmp_path / "pendulum.py").write_text(model_code)
    monkeypatch.chdir(tmp_path)
    exec(compile(run_code, "systems.md", "exec"), {})  # noqa: S102 -- the page's own code
    x, u = re.fullmatch(r"x = (\S+) m, \|u\| <= (\S+) N m\n", capsys.readouterr().out).groups()
    assert abs(float(x) - 0.3) < 1e-4 and float(u) <= 8.0


def test_a_system_pressing_a_plane_holds_the_impedance_force(ball):
    """The ball pressed down onto a plate 12 mm below the magnet, the reference 2 mm into it: in
    steady state the impedance K x_a = f and the plate f = K_m (z - h) meet at
    f = K_m K (z_d - h) / (K + K_m), whatever the plant (the law cancels it)."""
    plate = PlaneContact(normal=[-1.0], height=-0.012, stiffness=1.0e4, enabled=True)
    ctl = Controller("pd", constant_gains([400.0]), _impedance(1))
    res = simulate(ball.plant(contact=plate, limits=False), ctl, hold([0.014]), [0.01],
                   Settings(horizon=8.0))  # fmt: skip
    k, km = 25.0, 1.0e4
    want = km * k * (0.014 - 0.012) / (k + km)  # N, the ball on the plate
    assert res.force[-1, 0] == pytest.approx(want, rel=1e-6)  # f_m = K_m delta n, n = -1
    assert res.x[-1, 0] == pytest.approx(0.012 + want / km, rel=1e-6)  # m: in the plate


@pytest.mark.parametrize("which", ["ball", "craft"])
def test_the_single_step_commands_the_inputs_the_loop_commands(which, request):
    """ControllerStep on a system returns its inputs u = G(q)^-1 tau, as the loop commands them.

    The step and the loop are two compiled functions (each may fuse multiply-adds its own way),
    so the inputs agree to within rounding, not bit for bit: 1e-9 of the run's peak input.
    """
    from varigain.sim.step import ControllerStep

    system, res = request.getfixturevalue(which), request.getfixturevalue(f"{which}_run")
    ctl, reference, *_ = CASES[which]
    step = ControllerStep(system, ctl, reference, 1e-3)
    scale = np.abs(res.tau_cmd).max()
    for k in range(len(res.t)):
        u = step.step(res.t[k], res.q[k], res.qd[k], res.force[k])
        assert np.abs(u - res.tau_cmd[k]).max() <= 1e-9 * scale, k
