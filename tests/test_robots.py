"""Any arm (#13): robots from URDF, numerical IK, the embedded scenarios, pictures of the arm."""

import json
import pathlib
import re
from dataclasses import replace

import numpy as np
import pytest
from expect import exit_2

from varigain import scenario
from varigain.app.cli import main
from varigain.errors import ConfigError, UnreachableError
from varigain.robots.registry import MODELS, model
from varigain.tasks import task_on

pytest.importorskip("pinocchio")
urdf = pytest.importorskip("varigain.robots.urdf")


def _packaged(name):
    try:
        return urdf.packaged_urdf(name)
    except ConfigError:
        pytest.skip("example-robot-data is not installed")


def test_models_lists_every_robot_with_its_joints(capsys):
    assert main(["models"]) == 0
    arms, systems = capsys.readouterr().out.split("\n\n")
    rows = {line.split()[0]: line.split()[1] for line in arms.splitlines()[1:]}
    assert rows == {"panda": "7", "planar2": "2", "puma560": "3", "puma560-6": "6", "ur5": "6"}
    rows = {line.split()[0]: line.split()[1] for line in systems.splitlines()[1:]}
    assert rows == {"spacecraft": "3", "maglev": "1", "fivebar": "2"}


def test_without_example_robot_data_the_message_says_what_to_install(monkeypatch):
    import importlib.metadata

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    from varigain.robots import registry

    registry._packaged.cache_clear()  # a robot already parsed is remembered
    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    try:
        with pytest.raises(ConfigError, match=r"pip install 'varigain\[robots\]'"):
            model("panda")
    finally:
        registry._packaged.cache_clear()


def test_without_example_robot_data_the_paper_still_runs_its_own_loop(monkeypatch, paper):
    """The quick start installs no extra: knowing which robots are shipped (for their
    generated loops) must not need the robots of an extra that is missing."""
    import importlib.metadata

    from varigain.robots import registry
    from varigain.sim import forms as sim

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    registry._packaged.cache_clear()
    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    monkeypatch.setattr(sim, "_SHIPPED", {})
    try:
        assert sim.shipped(paper.plant.robot)
        # and under another name, which looks through every registered robot
        assert sim.shipped(replace(paper.plant.robot, name="renamed"))
    finally:
        registry._packaged.cache_clear()


def test_a_urdf_in_a_scenario_is_the_named_robot_bit_for_bit():
    """robot.urdf and robot.tip on the Panda's file give the registry's panda: the fingers
    off the chain are held either way."""
    path = _packaged("panda")
    mine = urdf.load_urdf(path, "panda_hand_tcp")
    assert mine.same_data(model("panda")) and mine.dof == 7
    assert mine.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    # the URDF's effort limits are torque-limited drives: no voltage limit
    assert mine.drives.torque_only
    assert np.array_equal(mine.drives.current_limit, [87.0] * 4 + [12.0] * 3)


def test_a_base_link_and_held_joints_cut_the_chain_where_asked():
    """The UR5 from its shoulder link, the pan joint held at 0.3 rad: the same tool positions
    as the whole arm with q1 = 0.3, in the shoulder link's frame."""
    path = _packaged("ur5")
    whole = urdf.load_urdf(path, "tool0")
    cut = urdf.load_urdf(path, "tool0", base="shoulder_link",
                         locked={"shoulder_pan_joint": 0.3})  # fmt: skip
    assert cut.dof == 5 and "shoulder_pan_joint" not in cut.joint_names
    import pinocchio as pin

    full = pin.buildModelFromUrdf(str(path))
    data = full.createData()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 5)
        qa = np.concatenate([[0.3], q])
        pin.framesForwardKinematics(full, data, qa)
        base = data.oMf[full.getFrameId("shoulder_link")]
        expected = base.actInv(whole.position(qa))
        assert np.abs(cut.position(q) - expected).max() < 1e-12


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["robot.urdf='missing.urdf'", "robot.tip='tool0'"], "missing.urdf: no such file"),
        (["robot.tip='tool0'"], "give model (a registered robot) or urdf, not both"),
        (["robot.tip='nowhere'"], "robot.tip: the URDF has no link 'nowhere'"),
        (
            ["robot.tip='panda_hand_tcp'", "robot.locked={elbow = 0.0}"],
            "robot.locked: the URDF has no joint 'elbow'",
        ),
        (
            ["robot.tip='panda_hand_tcp'", "robot.locked={panda_joint4 = 1.0}"],
            "robot.locked.panda_joint4: expected a value within its limits",
        ),
        ([], "robot.tip is required with robot.urdf"),
        (
            ["robot.tip='panda_hand_tcp'", "robot.base='panda_link3'"],
            "robot.base: the joints between the URDF's root and 'panda_link3' must be held",
        ),
    ],
)
def test_bad_urdf_input_is_exit_2_naming_the_key(tmp_path, capsys, sets, message):
    path = _packaged("panda")
    doc, _ = scenario.load_document("panda")
    del doc["robot"]["model"]
    doc["robot"]["urdf"] = str(path)
    if any(s.startswith("robot.tip='tool0'") for s in sets) and len(sets) == 1:
        doc["robot"]["model"] = "panda"  # both model and urdf
    file = tmp_path / "arm.toml"
    file.write_text(_toml(doc))
    out = tmp_path / "r"
    exit_2(["run", str(file), "--out", str(out), "--no-checks"], sets, capsys, message, out)


def _toml(doc, prefix=""):
    """A minimal TOML writer for the scenario documents of these tests."""
    lines, tables = [], []
    for key, value in doc.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {json.dumps(value)}")
    text = "\n".join(lines) + "\n"
    for key, value in tables:
        name = f"{prefix}{key}"
        text += f"\n[{name}]\n" + _toml(value, name + ".")
    return text


@pytest.mark.parametrize("name", ["panda", "ur5", "puma560-6"])
def test_numerical_ik_reaches_points_within_the_limits(name):
    """Points the arm reaches (forward kinematics of random postures within the limits): IK
    puts the tool within 1e-10 m of each, inside the joint limits."""
    robot = MODELS[name]()
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = robot.position(rng.uniform(lo, hi))
        q = task_on(robot).inverse_kinematics(robot, x)
        assert np.all((q >= lo) & (q <= hi))
        assert np.linalg.norm(robot.position(q) - x) < 1e-10


def test_an_unreachable_point_names_the_point():
    robot = MODELS["ur5"]()
    with pytest.raises(UnreachableError, match=r"point \[0\.0, 0\.0, 1\.5\] m is out of reach"):
        task_on(robot).inverse_kinematics(robot, [0.0, 0.0, 1.5])


def test_a_start_out_of_reach_is_exit_2_naming_robot_start(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "ur5", "--out", str(out), "--no-checks", "--set",
                 "robot.start=[0.0, 0.0, 1.5]"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "robot.start: point [0.0, 0.0, 1.5] m is out of reach of ur5" in err, err


@pytest.mark.parametrize("name", ["puma6", "panda", "ur5"])
def test_the_embedded_arms_run_and_the_variable_law_tracks_closer(tmp_path, name):
    """Each embedded arm's report: both laws, the arm's picture; the variable law's steady
    error below the constant one's on every axis (as on the paper's PUMA)."""
    out = tmp_path / "r"
    assert main(["run", name, "--out", str(out), "--no-checks", "--set",
                 "simulation.horizon=6.0", "--set", "metrics.steady_start=4.0"]) == 0  # fmt: skip
    ms = json.loads((out / "metrics.json").read_text())["controllers"]
    assert np.all(np.array(ms["variable"]["steady_rms_error_m"])
                  < np.array(ms["constant"]["steady_rms_error_m"]))  # fmt: skip
    report = (out / "report.md").read_text()
    assert "![arm](arm.png)" in report and (out / "arm.png").stat().st_size > 10_000
    assert not (out / "animation.gif").exists()  # only when asked


def test_the_stick_figure_ends_at_the_tool_point():
    from varigain.output.pictures import skeleton

    for name in ("puma560", "puma560-6", "panda"):
        robot = MODELS[name]()
        q = robot.home
        points, rot = skeleton(robot, q)
        assert points.shape == (robot.dof + 2, 3)
        assert np.allclose(points[-1][list(robot.workspace_axes)], robot.position(q), atol=1e-12)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)


def test_animate_writes_a_small_gif_the_report_shows(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "planar", "--out", str(out), "--no-checks", "--animate", "--set",
                 "simulation.horizon=6.0", "--set", "metrics.steady_start=4.0"]) == 0  # fmt: skip
    gif = out / "animation.gif"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert 10_000 < gif.stat().st_size < 2_000_000
    assert "![animation](animation.gif)" in (out / "report.md").read_text()


SLIDER = pathlib.Path(__file__).parent / "data" / "slider3.urdf"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            '<mass value="2.5"/>',
            '<mass value="1,5"/>',
            "link 'carriage': <mass value> = '1,5' is not a number",
        ),
        ('<mass value="2.5"/>', '<mass value="nan"/>', "<mass value> = 'nan' is not a number"),
        ('<mass value="2.5"/>', '<mass value="-2.0"/>', "must be a finite number >= 0 kg"),
        ('ixx="0.010"', 'ixx="0,010"', "<inertia ixx> = '0,010' is not a number"),
        ('ixx="0.010"', "", "link 'carriage': <inertia ixx> is missing"),
        ('ixx="0.010"', 'ixx="0.5"', "breaks the triangle inequality"),
        ('ixx="0.010"', 'ixx="-0.5"', "is not positive semi-definite"),
    ],
)
def test_inertial_data_urdfdom_would_misread_are_refused_naming_the_link(
    tmp_path, old, new, message
):
    text = SLIDER.read_text()
    assert old in text
    bad = tmp_path / "bad.urdf"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError, match=re.escape(message)):
        urdf.load_urdf(bad, "tool")


def test_a_directory_is_a_directory_and_urdfdoms_own_words_stay_in_the_message(tmp_path, capfd):
    with pytest.raises(ConfigError, match="is a directory; expected a URDF file"):
        urdf.load_urdf(tmp_path, "tool")
    broken = tmp_path / "broken.urdf"
    broken.write_text(SLIDER.read_text().replace('<parent link="arm"/>',
                                                 '<parent link="nowhere"/>', 1))  # fmt: skip
    with pytest.raises(ConfigError, match="is not a URDF Pinocchio can read") as err:
        urdf.load_urdf(broken, "tool")
    out, raw = capfd.readouterr()
    assert raw == "" and out == ""  # nothing printed behind varigain's back
    assert "nowhere" in str(err.value)


def test_a_relative_urdf_in_a_scenario_file_is_the_file_beside_it(tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "arm.urdf").write_text(SLIDER.read_text())
    doc, _ = scenario.load_document("planar")
    del doc["robot"]["model"]
    doc["robot"].update(urdf="arm.urdf", tip="tool")
    (folder / "arm.toml").write_text(_toml(doc))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded, _ = scenario.load_document("../project/arm.toml")
    assert pathlib.Path(loaded["robot"]["urdf"]).resolve() == (folder / "arm.urdf").resolve()
    assert urdf.load_urdf(loaded["robot"]["urdf"], "tool").dof == 4


def test_a_chain_whose_inertia_matrix_is_singular_is_refused_at_load(tmp_path):
    """The last link without mass or inertia: the slide that carries it moves nothing, M(q)
    is singular, and the load says so instead of a run failing deep inside."""
    text = SLIDER.read_text()
    old = '<mass value="0.6"/>\n      <inertia ixx="0.0008" ixy="0.0" ixz="0.0" iyy="0.0008" iyz="0.0" izz="0.0002"/>'
    assert old in text
    bad = tmp_path / "massless.urdf"
    bad.write_text(text.replace(old, '<mass value="0.0"/>\n      <inertia ixx="0" ixy="0" '
                                     'ixz="0" iyy="0" iyz="0" izz="0"/>'))  # fmt: skip
    with pytest.raises(ConfigError, match="not finite, symmetric and positive definite at q ="):
        urdf.load_urdf(bad, "tool")
