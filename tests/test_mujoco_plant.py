"""MuJoCo as a second plant: the paper's claims and polishing on both, its contact, bad input."""

import json
from dataclasses import replace

import numpy as np
import pytest
from expect import exit_2

from varigain import scenario
from varigain.app.cli import main
from varigain.errors import ConfigError
from varigain.scenario import build
from varigain.sim.result import Result
from varigain.sim.simulate import simulate

mujoco_plant = pytest.importorskip("varigain.sim.mujoco_plant")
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


def _pressing(*sets, horizon="8.0"):
    """The polish scenario's constant law on MuJoCo, with the paper's a_max (no design)."""
    doc, _ = scenario.load_document("polish")
    exp = build(scenario.apply_overrides(doc, ["controllers.variable.a_max=[1.5, 10.0, 10.0]",
                                               f"simulation.horizon={horizon}", *sets]),
                only=["constant"])  # fmt: skip
    (c,) = exp.controllers
    return exp, mujoco_plant.simulate_mujoco(exp.plant, c, exp.trajectory, exp.q0,
                                              exp.settings)  # fmt: skip


@pytest.mark.parametrize(("friction", "tolerance"), [(0.0, 0.01), (0.3, 0.05)])
def test_the_mujoco_contact_yields_like_the_planes_spring(friction, tolerance):
    """Pressing with 10 N, MuJoCo's force against K_m r + D_m v of the recorded state (r the
    penetration, v its rate), in the steady window: within 1 % without drag (what is left is
    MuJoCo's direct feed-through A / (A + R), 0.2 %), within 5 % while the tool slides (the
    elliptic cone holds the normal a little stiffer; mujoco_plant.FRICTION_KNEE)."""
    exp, res = _pressing(f"environment.friction={friction}")
    env = exp.plant.contact
    steady = res.t >= 5.0
    n = env.normal
    depth = env.height - res.x[steady] @ n
    spring = env.stiffness * depth - env.damping * (res.xdot[steady] @ n)
    pressing = -(res.force[steady] @ n)
    assert depth.min() > 0  # in contact throughout
    assert abs(pressing.mean() - spring.mean()) < tolerance * pressing.mean(), (
        pressing.mean(), spring.mean())  # fmt: skip
    if friction > 0:
        drag = np.linalg.norm(res.force[steady][:, :2], axis=1)
        assert 0.85 * friction * pressing.mean() < drag.mean() <= 1.001 * friction * pressing.max()


def test_polishing_on_mujoco_holds_the_force_as_the_builtin_plant_does(tmp_path):
    """varigain run polish with plant.engine = "mujoco" (its a_max designed, as shipped): both
    plants hold 10 N within 0.5 N RMS for the constant law and polish the same path within 1 mm,
    the designed law keeps its guarantee on both, and the paper's a_max chatters on both;
    the report sets them side by side and says the robot was balanced."""
    out = tmp_path / "r"
    assert main(["run", "polish", "--set", "plant.engine=mujoco", "--out", str(out),
                 "--no-checks"]) == 0  # fmt: skip
    report = (out / "report.md").read_text()
    assert "## Two plants: MuJoCo and varigain's own" in report
    assert "offending moments are raised" in report
    ms = json.loads((out / "metrics.json").read_text())["controllers"]
    builtin = json.loads((out / "checks.json").read_text())["plants"]["builtin"]
    for m in (ms["constant"], builtin["constant"]):
        assert m["normal_force_error_rms_N"] < 0.5, m["normal_force_error_rms_N"]
    # the designed law loses the path (see test_interaction), and where it then presses is
    # not a property of the law: with a_max_x = 0.738 m/s^2 one CI run measured 0.34 N RMS on
    # MuJoCo and 7.96 N on varigain's plant, another 7.96 N on MuJoCo; with 0.849, 0.160 and
    # 0.105 N. Both plants keep its guarantee, and both see it miss the path.
    for m in (ms["variable"], builtin["variable"]):
        assert m["saturated_fraction"] == 0.0 and m["steady_rms_path_error_m"][0] > 0.1, m
    a, b = (
        ms["constant"]["steady_rms_path_error_m"],
        builtin["constant"]["steady_rms_path_error_m"],
    )
    assert np.allclose(a, b, atol=1e-3), (a, b)
    for m in (ms["variable_paper"], builtin["variable_paper"]):
        assert m["normal_force_error_rms_N"] > 10 and m["contact_losses"] > 10
    res = Result.load(out / "constant.npz")
    # the controller read the sensor (noise, filter, delay), the records keep the true force
    assert not np.array_equal(res.force_sensed, res.force)
    assert np.abs(res.force_sensed - res.force)[res.t > 5].mean() < 1.0


def _chain(joints, site=True):
    """An MJCF arm of ``joints`` hinges, with a site called tool at its end or none."""
    link = '<body pos="0.3 0 0"><joint type="hinge" axis="0 1 0"/><geom size="0.05" mass="1"/>'
    tip = '<site name="tool"/>' if site else ""
    return f"<mujoco><worldbody>{link * joints}{tip}{'</body>' * joints}</worldbody></mujoco>"


TWO_JOINTS = _chain(2)


@pytest.mark.parametrize(
    ("sets", "text", "message"),
    [
        (["plant.engine=mujoco"], TWO_JOINTS, "has 2 joints, nq = 2 and nv = 2; the robot"),
        (
            ["plant.engine=mujoco"],
            _chain(3).replace('type="hinge"', 'type="slide"', 1),
            "joint 1 of the robot 'puma560' is a revolute joint, a hinge in MJCF",
        ),
        (
            ["plant.engine=mujoco"],
            _chain(2).replace('<joint type="hinge" axis="0 1 0"/>', '<joint type="ball"/>', 1),
            "has 2 joints, nq = 5 and nv = 4",
        ),
        (["plant.engine=mujoco"], "DIR", "is a directory; expected an MJCF file"),
        (["plant.engine=mujoco"], _chain(3, site=False), "has no site named 'tool'"),
        (["plant.engine=mujoco"], "<mujoco><worldbody>", "is not a MuJoCo model"),
        (["plant.engine=mujoco"], None, "no such file"),
        ([], TWO_JOINTS, "set plant.engine = 'mujoco'"),
        (["plant.engine=bullet"], None, "plant.engine: expected one of 'builtin', 'mujoco'"),
    ],
)
def test_a_bad_mujoco_model_is_exit_2_naming_the_key(tmp_path, capsys, sets, text, message):
    model = tmp_path / "model.xml"
    if text == "DIR":
        model.mkdir()
    elif text is not None:
        model.write_text(text)
    out = tmp_path / "r"
    args = ["run", "paper", "--out", str(out), "--no-checks", "--set", f"plant.mjcf={model}"]
    exit_2(args, sets, capsys, message, out)


def test_an_mjcf_of_your_own_runs_the_same_controller(paper, tmp_path):
    """The MJCF varigain builds, written to a file and given as plant.mjcf: the run follows
    the built model's within 1 mm (the controller inverts the data sheet's robot for the file,
    the balanced copy for the built model: they differ by link 3's padding)."""
    free = replace(paper.plant, contact=replace(paper.plant.contact, enabled=False))
    model = tmp_path / "puma.xml"
    robot, _ = mujoco_plant.balanced(free.robot)  # a file MuJoCo accepts
    model.write_text(mujoco_plant.mjcf_text(replace(free, robot=robot), paper.settings))
    settings = replace(paper.settings, horizon=4.0)
    c = paper.controllers[1]
    built = mujoco_plant.simulate_mujoco(free, c, paper.trajectory, paper.q0, settings)
    own = mujoco_plant.simulate_mujoco(free, c, paper.trajectory, paper.q0, settings, str(model))
    assert np.abs(own.x - built.x).max() < 1e-3
