"""The drives law (``a_max = "drives"``) on systems beyond arms: the room on the inputs.

A system's inputs u = G(q)^-1 tau lie in a box, not necessarily symmetric; the law's room is the
largest box of feedback acceleration whose every vertex maps into the box the utilisation
leaves (varigain.control.room). Here the room is checked against the box's vertices, the
levitated ball's k_max against what its model says analytically and against the sampled
design, and the report's check of each sample against a run that breaks it.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import replace
from importlib.resources import files

import numpy as np
import pytest

from varigain.app import system_design, system_run
from varigain.app.cli import main
from varigain.control import room
from varigain.errors import ConfigError
from varigain.scenario.system import build_system
from varigain.sim.simulate import simulate
from varigain.systems import ActuatorLimits
from varigain.systems.shipped import spacecraft


def _doc(name):
    return tomllib.loads(files("varigain.scenarios").joinpath(f"{name}.toml").read_text())


def test_a_systems_rows_leave_each_input_its_utilised_share_of_the_box():
    """u in [z + u (lower - z), z + u (upper - z)], z the box's point nearest zero."""
    limits = ActuatorLimits(np.array([0.0, -2.0, 1.0]), np.array([4.0, 3.0, 3.0]))
    rows = limits.room_rows()
    assert rows.shape == (room.DRIVE_ROWS, 3)
    windows = [room.torque_window(rows, 0.9, qd, j) for j, qd in enumerate((5.0, -7.0, 0.0))]
    np.testing.assert_allclose(windows, [(0.0, 3.6), (-1.8, 2.7), (1.0, 2.8)], rtol=1e-15)
    windows = [room.torque_window(rows, 1.0, 0.0, j) for j in range(3)]
    np.testing.assert_array_equal(windows, np.stack([limits.lower, limits.upper], axis=1))
    with pytest.raises(ConfigError, match=r"input 1 has \[-inf, 2\]"):
        ActuatorLimits(np.array([0.0, -np.inf]), np.array([1.0, 2.0])).room_rows()


def _vertices(m):
    return np.array(list(itertools.product((-1.0, 1.0), repeat=m)))


def test_the_room_on_the_inputs_is_the_largest_box_whose_every_vertex_fits():
    """At random states of the spacecraft (G(q) = T(q)^T) with a lopsided box of torques."""
    craft = spacecraft()
    limits = ActuatorLimits(np.array([-0.05, -0.1, -0.2]), np.array([0.1, 0.15, 0.02]))
    rows, util = limits.room_rows(), 0.9
    z = np.clip(0.0, limits.lower, limits.upper)
    lo, hi = z + util * (limits.lower - z), z + util * (limits.upper - z)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        q, qd = rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.05, 0.05, 3)
        terms = craft.kernel_terms(craft.default_task().data(), q, qd)
        assert terms.G.shape == (3, 3)
        B = terms.M @ np.linalg.inv(terms.J)
        centre, shape = rng.uniform(-0.005, 0.005, 3), rng.uniform(0.5, 2.0, 3)
        t = B @ (centre - terms.jdqd) + terms.c
        Ginv = np.linalg.inv(terms.G)
        s = room.mapped_room(Ginv, B, t, rows, util, qd, shape)

        def inputs(scale, B=B, t=t, Ginv=Ginv, shape=shape):
            return (Ginv @ (t[:, None] + B @ (scale * shape[:, None] * _vertices(3).T))).T

        if s <= 0:
            continue  # the centre alone does not fit: no box to check
        checked += 1
        inside = inputs(s * (1 - 1e-9))
        assert np.all(inside >= lo - 1e-15) and np.all(inside <= hi + 1e-15)
        outside = inputs(s * (1 + 1e-6))
        assert np.any((outside < lo) | (outside > hi))
    assert checked >= 20


@pytest.fixture(scope="module")
def ball_scenario():
    return build_system(_doc("maglev"))


@pytest.fixture(scope="module")
def ball_drives(ball_scenario):
    exp = ball_scenario
    law = next(c for c in exp.controllers if c.room is not None)
    return law, simulate(exp.plant, law, exp.trajectory, exp.q0, exp.settings, qd0=exp.qd0)


def test_the_levitated_balls_k_max_comes_from_gravity(ball_scenario, ball_drives):
    """u = i^2 >= 0: the ball falls away from the magnet at most at g, whatever the gap.

    On a hold the feed-forward is zero, so the room is g and eq. (11) gives
    k_max = (sqrt(1 + g) - 1)^2 at every sample; the sampled design of the fixed k_max
    (varigain design, its own bisection over runs) finds the same number.
    """
    exp = ball_scenario
    law, res = ball_drives
    g = exp.system.params[1]
    np.testing.assert_allclose(res.room, g, rtol=1e-9)
    np.testing.assert_allclose(res.kmax, (np.sqrt(1 + g) - 1) ** 2, rtol=1e-9)
    found = system_design.design(exp, "tanh", progress=lambda *_: None)
    assert found["k_max"][0] == pytest.approx(res.kmax[0, 0], rel=2e-3)
    check = system_run._room_check(exp, law, res)
    assert check["samples_admitted"] == check["samples"] == len(res.t)
    assert check["worst_feedback_ratio"] <= 1 and check["worst_input_excess"] == 0.0
    assert not res.saturated.any()


def test_the_single_step_follows_the_room_as_the_loop_does(ball_scenario, ball_drives):
    """ControllerStep runs the drives law sample by sample, its state carried between calls."""
    from varigain.control.law import KMAX
    from varigain.sim.step import ControllerStep

    exp = ball_scenario
    law, res = ball_drives
    step = ControllerStep(exp.system, law, exp.trajectory, exp.settings.control_period)
    scale = np.abs(res.tau_cmd).max()
    for k in range(len(res.t)):
        u = step.step(res.t[k], res.q[k], res.qd[k], res.force[k])
        assert np.abs(u - res.tau_cmd[k]).max() <= 1e-9 * scale, k
        assert step.cart[KMAX, 0] == pytest.approx(res.kmax[k, 0], rel=1e-12), k


def test_the_reports_check_of_each_sample_can_fail(ball_scenario, ball_drives):
    """One commanded input moved past the utilised window: the claim no longer holds."""
    exp = ball_scenario
    law, res = ball_drives
    assert "**holds**" in system_run._room_claim(law.name, system_run._room_check(exp, law, res))
    tau = res.tau_cmd.copy()
    tau[100, 0] = 3.7  # the window is [0, 3.6] A^2 at utilisation 0.9
    broken = system_run._room_check(exp, law, replace(res, tau_cmd=tau))
    assert broken["worst_input_excess"] == pytest.approx(0.1 / 3.6)
    assert "**does not hold**" in system_run._room_claim(law.name, broken)


def test_a_drives_law_controller_is_not_a_fixed_k_max_to_design(ball_scenario):
    with pytest.raises(ConfigError, match="'drives'.*fixed k_max.*pd|fixed k_max.*tanh"):
        system_design.design(ball_scenario, "drives")


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda d: d["controllers"]["drives"].update(a_max="auto"), "'auto' takes an arm's"),
        (lambda d: d["controllers"]["tanh"].update(utilisation=0.8),
         "tanh.utilisation applies to a_max = 'drives' only"),
        (lambda d: d["controllers"]["drives"].update(kmax=4.0), "kmax does not apply"),
        (lambda d: d["controllers"]["drives"].update(utilisation=1.5),
         r"controllers.drives: the drives law's utilisation must be in \(0, 1\]; got 1.5"),
    ],
)  # fmt: skip
def test_a_drives_law_is_refused_where_it_cannot_apply(change, says):
    doc = _doc("maglev")
    change(doc)
    with pytest.raises(ConfigError, match=says):
        build_system(doc)


def test_set_takes_a_systems_own_controller_keys_and_only_a_systems():
    from varigain.scenario import apply_overrides

    done = apply_overrides(_doc("maglev"), ["controllers.drives.utilisation=0.5"])
    assert done["controllers"]["drives"]["utilisation"] == 0.5
    with pytest.raises(ConfigError, match="unknown key 'controllers.drives.utilisation'"):
        apply_overrides(_doc("paper"), ["controllers.drives.utilisation=0.5"])


DRIVES = """
    [controllers.drives]
    gains = "saturating"
    kp = 100.0
    a_max = "drives"
    utilisation = 0.8
"""


def test_a_users_own_model_runs_the_drives_law_and_an_unbounded_one_is_refused(tmp_path, capsys):
    """The pendulum of docs/systems.md, from a file of the user's: no change to varigain."""
    from test_systems_cli import SCENARIO, _user_files  # the user's pendulum scenario

    toml = _user_files(tmp_path, scenario=SCENARIO + DRIVES)
    out = tmp_path / "results"
    assert main(["run", str(toml), "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    claim = next(line for line in report.splitlines() if "*drives keeps each sample" in line)
    assert "**holds**" in claim and "(lower -6.4, upper 6.4)" in claim
    capsys.readouterr()
    unbounded = "\n".join(line for line in SCENARIO.splitlines() if "input_" not in line)
    (tmp_path / "free").mkdir()
    toml = _user_files(tmp_path / "free", scenario=unbounded + DRIVES)
    assert main(["run", str(toml), "--out", str(tmp_path / "free-results")]) == 2
    err = capsys.readouterr().err
    assert "controllers.drives.a_max: the drives law needs a lower and an upper limit" in err
    assert "input 0 has [-inf, inf]" in err and "Traceback" not in err
    assert not (tmp_path / "free-results").exists()
