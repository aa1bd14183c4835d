"""Pose tasks: the orientation's rows, their error, trajectory, impedance and closed loop.

Each orientation quantity is checked against an independent one: scipy's rotations for exp
and log, Pinocchio's frame Jacobian and classical acceleration for the kernel's rows, finite
differences of the slerp for its rates, and the closed loop's own records for the held tool.
"""

import numpy as np
import pinocchio as pin
import pytest
from expect import exit_2
from reference import pinocchio_arm, urdf_arm
from scipy.spatial.transform import Rotation

from varigain import scenario
from varigain.app.cli import main
from varigain.control import law
from varigain.control.controller import Controller
from varigain.control.gains import feedback_bound, saturating_gains
from varigain.control.impedance import Impedance
from varigain.dynamics import kernels
from varigain.errors import ConfigError
from varigain.plant import PlaneContact
from varigain.robots.registry import URDF_MODELS, model
from varigain.sim.simulate import simulate
from varigain.sim.step import ControllerStep
from varigain.tasks.error import POSE
from varigain.tasks.pose import PoseTask, task_for
from varigain.tasks.rotation import rotation_exp, rotation_log
from varigain.trajectories import hold, oriented

FRAME = Rotation.from_rotvec([2.9, 0.3, -0.4]).as_matrix()  # a task frame near "tool down"


def _pose(robot, frame=FRAME):
    """The pose task of ``robot``'s tool point in ``frame``."""
    return PoseTask(robot.workspace_axes, frame).check(robot)


def test_exp_and_log_agree_with_scipy_across_the_angles():
    rng = np.random.default_rng(1)
    # 1e-2: where exp and log leave their series (task._SERIES) for sin, cos and atan2
    angles = np.r_[0.0, 1e-12, 1e-7, 1e-3, 5e-3, 1e-2 * (1 - 1e-12), 1e-2, 1e-2 * (1 + 1e-12),
                   2e-2, rng.uniform(0, np.pi, 200), np.pi - 1e-3,
                   np.pi - 1e-7, np.pi]  # fmt: skip
    for angle in angles:
        axis = rng.normal(size=3)
        r = angle * axis / np.linalg.norm(axis)
        R = np.array(rotation_exp(*r)).reshape(3, 3)
        assert np.allclose(R, Rotation.from_rotvec(r).as_matrix(), atol=1e-15, rtol=0)
        back = np.array(rotation_log(R.ravel()))
        if angle < 0.1:  # the series' side of the threshold too: relative to the angle
            assert np.allclose(back, r, rtol=1e-14, atol=1e-300)
        elif angle < np.pi - 1e-6:
            assert np.allclose(back, r, atol=1e-12 if angle < np.pi - 1e-3 else 1e-9)
        else:  # at pi, r and -r are the same rotation: compare the rotations
            assert np.allclose(np.array(rotation_exp(*back)).reshape(3, 3), R, atol=1e-9)


@pytest.mark.parametrize("name", ["puma560-6", "panda", "ur5"])
def test_the_orientation_rows_match_pinocchio(name):
    """J's rows R_f^T z_j and Jdot qd's R_f^T alpha against Pinocchio's tool frame."""
    if name in URDF_MODELS:
        from varigain.robots.urdf import packaged_urdf

        robot = model(name)

        task = _pose(robot)
        ref = urdf_arm(robot, packaged_urdf(name), URDF_MODELS[name])
    else:
        robot = model(name)
        task = _pose(robot)
        ref = pinocchio_arm(robot)
    rng = np.random.default_rng(2)
    offsets = []
    for _ in range(100):
        q, qd = rng.uniform(-np.pi, np.pi, robot.dof), rng.uniform(-3, 3, robot.dof)
        t = task.terms(robot, q, qd)
        Jp = pin.computeFrameJacobian(ref.model, ref.data, q, ref.tool,
                                      pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)  # fmt: skip
        assert np.allclose(t.J[3:], FRAME.T @ Jp[3:], atol=1e-10)
        assert np.allclose(t.J[:3], Jp[:3], atol=1e-10)
        pin.forwardKinematics(ref.model, ref.data, q, qd, np.zeros_like(q))
        pin.updateFramePlacements(ref.model, ref.data)
        acc = pin.getFrameClassicalAcceleration(ref.model, ref.data, ref.tool,
                                                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)  # fmt: skip
        scale = max(1.0, np.abs(acc.angular).max())
        assert np.allclose(t.jdqd[3:], FRAME.T @ acc.angular, atol=1e-10 * scale)
        # the tool frame: Pinocchio's is on the same body, a constant rotation away
        offsets.append(t.R.T @ FRAME.T @ ref.data.oMf[ref.tool].rotation)
        assert np.allclose(t.p[3:], Rotation.from_matrix(t.R).as_rotvec(), atol=1e-9)
    assert np.allclose(offsets, offsets[0], atol=1e-10)
    if name not in URDF_MODELS:  # a DH chain's tool frame is the last body's itself
        assert np.allclose(offsets[0], np.eye(3), atol=1e-12)


def test_the_error_is_the_remaining_rotation():
    task = PoseTask((0, 1, 2), FRAME)
    rng = np.random.default_rng(3)
    for _ in range(50):
        target, x = rng.normal(0, 0.5, 6), rng.normal(0, 0.5, 6)
        e = task.compute_error(target, x)
        assert np.allclose(e[:3], target[:3] - x[:3], atol=1e-15)
        Ro = Rotation.from_rotvec(target[3:])
        R = Rotation.from_rotvec(x[3:])
        assert np.allclose(e[3:], (Ro * R.inv()).as_rotvec(), atol=1e-12)


def test_task_axes_refuse_a_partial_orientation():
    with pytest.raises(ConfigError, match="all three orientation rows"):
        task_for((0, 1, 2, 5), None)
    with pytest.raises(ConfigError, match="rotation matrix"):
        PoseTask((0, 1, 2), np.diag([1.0, 1.0, -1.0]))


def test_the_slerp_rates_are_the_angular_velocity_and_acceleration():
    """Finite differences of R(t) = R_f exp(r(t)): w_f = R_f^T w equals the xd rows."""
    w = np.array([0.4, -0.9, 0.3])
    traj = oriented(hold([0.1, 0.2, 0.3]), w, t0=0.5, duration=2.0)
    assert traj.dim == 6
    h = 1e-5

    def rot(t):
        return Rotation.from_rotvec(traj.at(t)[0][3:])

    for t in (0.3, 0.7, 1.2, 1.9, 2.6):
        x, xd, xdd = traj.at(t)
        omega = (rot(t + h) * rot(t - h).inv()).as_rotvec() / (2 * h)  # R_f-frame rates
        assert np.allclose(omega, xd[3:], atol=1e-8)
        assert np.allclose((traj.at(t + h)[1] - traj.at(t - h)[1])[3:] / (2 * h), xdd[3:],
                           atol=1e-5)  # fmt: skip
        assert np.allclose(x[:3], [0.1, 0.2, 0.3]) and not np.any(xd[:3])
    assert np.allclose(traj.at(2.5)[0][3:], w, atol=1e-15)
    assert np.allclose(traj.at(0.0)[0][3:], 0.0)
    with pytest.raises(ConfigError, match="less than pi"):
        oriented(hold([0.0, 0.0, 0.0]), [0.0, 0.0, 3.2])


def _step(robot, task, traj, gains=None, imp=None):
    gains = gains or saturating_gains([180.0] * 6, [0.257, 5.2, 5.37, 5.37, 5.37, 5.37])
    imp = imp or Impedance([1.0] * 6, [10.0] * 6, [25.0] * 6)
    return ControllerStep(robot, Controller("variable", gains, imp, task=task), traj)


def test_eq11_bounds_the_rotational_rows_too():
    """|a - xdd_o| <= k_max + 2 sqrt(k_p) v_0 on every row, over random states."""
    robot = model("puma560-6")
    task = _pose(robot)
    q0 = np.array([2.3214, 0.4597, 0.1377, 0.0, -0.6, 0.0])
    x0 = task.terms(robot, q0).p
    step = _step(robot, task, oriented(hold(x0[:3]), [0.3, 0.2, -0.1], duration=1.0))
    bound = feedback_bound(
        step_gains := saturating_gains([180.0] * 6, [0.257, 5.2, 5.37, 5.37, 5.37, 5.37])
    )
    assert step_gains is not None
    rng = np.random.default_rng(4)
    worst = np.zeros(6)
    for k in range(300):
        q, qd = q0 + rng.normal(0, 0.5, 6), rng.normal(0, 20.0, 6)
        step.step(0.01 * k, q, qd, np.zeros(6))
        fb = np.abs(step.cart[law.ACC] - step.cart[law.XDDO])
        worst = np.maximum(worst, fb / bound)
    assert np.all(worst <= 1.0 + 1e-12)
    assert worst[3:].max() > 0.8  # the states did come near the rotational bound


def test_the_compliant_frame_turns_by_the_filter_rotation():
    """A constant moment m: x_a -> K^-1 m, and R_o = exp(-x_a) R_d (the target is turned)."""
    robot = model("puma560-6")
    task = _pose(robot)
    q = np.array([2.3214, 0.4597, 0.1377, 0.0, -0.6, 0.0])
    x = task.terms(robot, q).p
    step = _step(robot, task, oriented(hold(x[:3])))
    moment = np.array([0.0, 0.0, 0.0, 0.5, -0.25, 1.0])  # [N m], the K of 25 N m/rad
    for k in range(5000):  # 5 s: the filter (A 1, B 10, K 25) settles in about 1 s
        step.step(0.001 * k, q, np.zeros(6), moment)
    xa = step.cart[law.XA][3:]
    assert np.allclose(xa, moment[3:] / 25.0, rtol=1e-6)
    Ro = Rotation.from_rotvec(step.cart[law.XO][3:])
    assert np.allclose(Ro.as_matrix(), Rotation.from_rotvec(-xa).as_matrix(), atol=1e-12)


def test_a_pose_start_is_found_by_ik_and_held():
    robot = model("puma560-6")
    task = _pose(robot)
    q0 = np.array([2.3214, 0.4597, 0.1377, 0.0, -0.6, 0.0])
    target = task.terms(robot, q0).p + np.r_[0.01, -0.02, 0.0, 0.05, -0.03, 0.02]
    q = task.inverse_kinematics(robot, target, seed=q0)
    assert np.abs(task.compute_error(target, task.terms(robot, q).p)).max() < 1e-10


def test_the_plane_neither_pushes_nor_drags_the_orientation_rows():
    contact = PlaneContact(normal=np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], height=0.5,
                           friction=0.5, enabled=True, linear_rows=3)  # fmt: skip
    position = PlaneContact(normal=[0.0, 0.0, 1.0], height=0.5, friction=0.5, enabled=True)
    x, xd = np.r_[0.1, 0.2, 0.499, 0.3, 0.2, 0.1], np.r_[0.05, -0.02, 0.0, 3.0, -2.0, 1.0]
    f = contact.force(x, xd)
    assert not np.any(f[3:])
    assert np.allclose(f[:3], position.force(x[:3], xd[:3]), rtol=1e-15)
    with pytest.raises(ConfigError, match="linear_rows"):
        PlaneContact(normal=np.r_[0.0, 0.0, 1.0, 0.0, 1.0, 0.0], linear_rows=3)


def test_puma6_holds_its_tool_normal_to_the_plane():
    """The embedded scenario's closed loop: the tool's z axis stays on the plane's normal."""
    doc, _ = scenario.load_document("puma6")
    doc["simulation"]["horizon"], doc["metrics"]["steady_start"] = 8.0, 5.0
    exp = scenario.build(doc)
    assert exp.task.kind == POSE
    results = {c.name: simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
               for c in exp.controllers}  # fmt: skip
    n = exp.robot.dof
    R, o = np.zeros((n, 3, 3)), np.zeros((n, 3))
    worst = {}
    for name, res in results.items():
        tilt = 0.0
        for q in res.q[res.t >= exp.steady_start][::50]:
            kernels.frames(exp.robot.kernel_data().joints, q, R, o)
            tilt = max(tilt, np.arccos(np.clip(R[-1][2, 2], -1, 1)))  # from the normal +z
        worst[name] = tilt
    assert worst["variable"] < 2e-3  # [rad]: about 0.1 degree
    assert worst["variable"] < worst["constant"] / 3


@pytest.mark.parametrize(
    ("name", "sets", "message"),
    [
        ("puma6", ["controllers.constant.kp=[20.0, 20.0, 20.0]"],
         "controllers.constant.kp: expected a list of 6 finite numbers"),
        ("paper", ["task.frame=[0.0, 0.0, 1.0]"], "task.frame applies to a pose task only"),
        ("puma6", ["task.rotation=[0.0, 0.0, 3.2]"], "rotation must turn by less than pi rad"),
        ("puma6", ["task.kind='orientation'"], "task.kind: expected one of"),
        ("paper", ["null_space.kp=5.0"], "null_space: expected no table for an arm with as many"),
        ("puma6", ["task.rotation_duration=0.0"], "task.rotation_duration: expected"),
    ],
)  # fmt: skip
def test_bad_pose_input_is_exit_2_naming_the_key(tmp_path, capsys, name, sets, message):
    out = tmp_path / "r"
    exit_2(["run", name, "--out", str(out), "--no-checks"], sets, capsys, message, out)


def test_a_slerped_orientation_is_tracked(tmp_path):
    """The PUMA turns its tool by 0.3 rad about x while tracing the segment: both laws follow."""
    doc, _ = scenario.load_document("puma6")
    doc["task"].update(rotation=[0.3, 0.0, 0.0], rotation_start=6.0, rotation_duration=2.0)
    doc["simulation"]["horizon"], doc["metrics"]["steady_start"] = 10.0, 5.0
    exp = scenario.build(doc)
    res = simulate(exp.plant, exp.controllers[1], exp.trajectory, exp.q0, exp.settings)
    assert res.complete
    end = res.t >= 9.0
    assert np.allclose(res.x_des[end][:, 3], 0.3)
    assert np.abs(res.error[end][:, 3:]).max() < 5e-3  # [rad]
    assert np.abs(res.error[res.t >= 5.0][:, 3:]).max() < 2e-2


def test_a_failed_pose_run_says_its_x_is_metres_then_radians(tmp_path, capsys):
    """The Panda with the base frame as its task frame runs its wrist into a limit: exit 3."""
    out = tmp_path / "r"
    assert main(["run", "panda", "--set", "task.frame=[0.0, 0.0, 0.0]", "--out", str(out),
                 "--no-checks"]) == 3  # fmt: skip
    err = capsys.readouterr().err
    assert "a joint left its limits" in err and "] m, then rad" in err, err
    assert not out.exists()
