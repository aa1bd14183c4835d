"""Prismatic joints (#13): a chain that slides runs the same kernels and loop as one that turns.

The test arm ``tests/data/slider3.urdf`` has two revolute and two prismatic joints, one of
them on an axis off the coordinate axes. Its terms against Pinocchio are in
test_models_reference (and its structural identities in test_models_properties); here the
closed loop is held against a plant built on Pinocchio's own parse of the file.
"""

import tomllib

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from expect import exit_2  # noqa: E402
from reference import SLIDER3, rk4_step, slider3, urdf_arm  # noqa: E402

from varigain import scenario  # noqa: E402
from varigain.app.cli import main  # noqa: E402
from varigain.sim.external import simulate_external  # noqa: E402
from varigain.sim.simulate import simulate  # noqa: E402

#: A position task (m = 3 < n = 4: the redundant law, its posture in the null space) that
#: starts 5 cm off the paper's segment, so that the saturating gains have work to do. SI units.
SCENARIO = """
name = "slider3"
description = "the prismatic test arm on the paper's segment"
[robot]
urdf = "{urdf}"
tip = "tool"
start = [0.46, 0.08, 0.47]
[trajectory]
kind = "enveloped_sine"
centre = [0.5, 0.05, 0.5]
amplitude = [0.05, -0.05, 0.0]
rate = 2.0
power = 4.0
frequency = 1.0
[controllers.constant]
gains = "constant"
kp = [20.0, 20.0, 20.0]
[controllers.variable]
gains = "saturating"
kp = [180.0, 180.0, 180.0]
a_max = [1.5, 10.0, 10.0]
[simulation]
horizon = {horizon}
control_period = 0.001
[metrics]
steady_start = 1.0
"""


def _text(horizon):
    return SCENARIO.format(urdf=SLIDER3.as_posix(), horizon=horizon)


class PinocchioPlant:
    """Eq. (1) without friction or contact, by Pinocchio's forward dynamics (ABA) and RK4."""

    def __init__(self, robot):
        self.arm = urdf_arm(robot, SLIDER3, "tool")
        self.m = len(robot.workspace_axes)  # the scenario's task: the tool point's position

    def reset(self, q0, qd0):
        self.q, self.qd = q0.copy(), qd0.copy()
        return np.zeros(self.m)

    def _accel(self, q, qd, tau):
        return pin.aba(self.arm.model, self.arm.data, q, qd, tau).copy()

    def step(self, tau, dt):
        self.q, self.qd = rk4_step(self._accel, self.q, self.qd, tau, dt)
        return self.q, self.qd, np.zeros(self.m)


def test_the_loaded_chain_flags_its_slides_and_bounds_its_reach():
    robot = slider3()
    assert robot.prismatic == (False, True, False, True)
    assert robot.joint_names == ("turn", "lift", "swing", "reach")
    # a slide's travel counts in the reach bound: the tool is within it at both ends
    for q in robot.joint_limits.T:
        assert np.linalg.norm(robot.position(q)) < robot.reach()


@pytest.mark.parametrize("index", [0, 1], ids=["constant", "variable"])
def test_the_compiled_loop_moves_the_slides_as_a_pinocchio_plant_does(index):
    exp = scenario.build(tomllib.loads(_text(2.0)))
    robot, c = exp.plant.robot, exp.controllers[index]
    built_in = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    external = simulate_external(PinocchioPlant(robot), robot, c, exp.trajectory, exp.q0,
                                 exp.settings)  # fmt: skip
    assert built_in.complete and external.complete
    # both slides travelled, and the loop reached the path from its start 5 cm away
    assert np.ptp(built_in.q[:, [1, 3]], axis=0).min() > 1e-3
    assert np.abs(built_in.error[0]).max() > 0.01 > np.abs(built_in.error[-500:]).max()
    assert np.abs(external.x - built_in.x).max() <= 1e-9
    assert np.abs(external.q - built_in.q).max() <= 1e-9


def test_a_scenario_of_the_prismatic_arm_runs_from_the_command_line(tmp_path, capsys):
    file = tmp_path / "slider3.toml"
    file.write_text(_text(1.5))
    out = tmp_path / "run"
    assert main(["run", str(file), "--out", str(out), "--no-checks"]) == 0
    assert (out / "report.md").is_file() and (out / "arm.png").is_file()
    capsys.readouterr()


def test_a_gripper_finger_on_the_chain_is_a_prismatic_joint_of_it():
    urdf = pytest.importorskip("varigain.robots.urdf")
    try:
        path = urdf.packaged_urdf("panda")
    except Exception:  # noqa: BLE001 -- the robots extra is optional
        pytest.skip("example-robot-data is not installed")
    arm = urdf.load_urdf(path, "panda_leftfinger")
    assert arm.dof == 8 and arm.prismatic == (False,) * 7 + (True,)
    assert arm.joint_names[-1] == "panda_finger_joint1"


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ('type="continuous"', "joint 'lift' is continuous (no limits)"),
        (
            'type="floating"',
            "joint 'lift' (JointModelFreeFlyer) is neither revolute nor prismatic",
        ),
    ],
)
def test_a_joint_that_neither_turns_nor_slides_is_exit_2_naming_it(tmp_path, capsys, kind,
                                                                   message):  # fmt: skip
    urdf_text = SLIDER3.read_text()
    bad = tmp_path / "bad.urdf"
    bad.write_text(urdf_text.replace('<joint name="lift" type="prismatic">',
                                     f'<joint name="lift" {kind}>'))  # fmt: skip
    file = tmp_path / "bad.toml"
    file.write_text(_text(1.5).replace(SLIDER3.as_posix(), bad.as_posix()))
    out = tmp_path / "r"
    exit_2(["run", str(file), "--out", str(out), "--no-checks"], [], capsys, message, out)


def test_a_prismatic_flag_on_a_dh_chain_is_refused():
    from dataclasses import replace

    from varigain.errors import ConfigError
    from varigain.robots import puma560

    with pytest.raises(
        ConfigError, match=r"prismatic must flag each of the 3 joints of a chain given"
    ):
        replace(puma560(), prismatic=(True, False, False))
