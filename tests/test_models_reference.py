"""Every kinematic and dynamic term against Pinocchio built from the same data (issue 2)."""

import numpy as np
import pytest
from reference import SLIDER3, pinocchio_arm, slider3, urdf_arm

from varigain.robots import puma560
from varigain.robots.registry import MODELS, URDF_MODELS
from varigain.tasks import PositionTask

TOL = 1e-10
N_STATES = 500


def _states(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, n))
    qd = rng.uniform(-4.0, 4.0, (N_STATES, n))
    tau = rng.uniform(-60.0, 60.0, (N_STATES, n))
    return q, qd, tau


def _reference(name):
    """Pinocchio's model of a named robot: parsed from its URDF by Pinocchio itself, or built
    from the chain's placements for a robot varigain writes in DH."""
    if name == "slider3":  # prismatic joints: no named robot has one
        robot = slider3()
        return robot, urdf_arm(robot, SLIDER3, "tool")
    robot = MODELS[name]()
    if name in URDF_MODELS:
        from varigain.robots.urdf import packaged_urdf

        return robot, urdf_arm(robot, packaged_urdf(name), URDF_MODELS[name])
    return robot, pinocchio_arm(robot)


@pytest.mark.parametrize("name", [*sorted(MODELS), "slider3"])
def test_every_term_matches_pinocchio(name):
    robot, ref = _reference(name)
    worst: dict[str, float] = {}

    def record(name, ours, theirs):
        # relative to the term's size where that exceeds 1: the Panda's light wrist without
        # armature turns 60 N m into 1e5 rad/s^2, whose last digits are ~1e-11
        assert ours.shape == theirs.shape, name
        scale = max(1.0, float(np.abs(theirs).max()))
        worst[name] = max(worst.get(name, 0.0), float(np.abs(ours - theirs).max()) / scale)

    for q, qd, tau in zip(*_states(robot.dof, 7), strict=True):
        record("inertia", robot.inertia(q), ref.inertia(q))
        record("gravity", robot.gravity(q), ref.gravity(q))
        record("coriolis", robot.coriolis(q, qd), ref.coriolis(q, qd))
        record("coriolis_matrix", robot.coriolis_matrix(q, qd), ref.coriolis_matrix(q, qd))
        record("position", robot.position(q), ref.position(q))
        record("jacobian", robot.jacobian(q), ref.jacobian(q))
        record("jacobian_dot_qd", robot.jacobian_dot_qd(q, qd), ref.jacobian_dot_qd(q, qd))
        record(
            "forward_dynamics",
            robot.forward_dynamics(q, qd, tau),
            ref.forward_dynamics(q, qd, tau),
        )
    assert len(worst) == 8
    assert max(worst.values()) <= TOL, worst


def test_operational_space_terms_match_pinocchio():
    robot = puma560()
    ref = pinocchio_arm(robot)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(N_STATES):
        q = rng.uniform(-np.pi, np.pi, 3)
        qd = rng.uniform(-2.0, 2.0, 3)
        J = ref.jacobian(q)
        if np.linalg.cond(J) > 1e3:
            continue
        Jinv = np.linalg.inv(J)
        M = ref.inertia(q)
        H = Jinv.T @ M @ Jinv
        mu = Jinv.T @ (ref.coriolis(q, qd) - M @ Jinv @ ref.jacobian_dot_qd(q, qd))
        ops = PositionTask().operational_space(robot, q, qd)
        scale = max(1.0, np.abs(H).max())
        assert np.abs(ops.H - H).max() <= TOL * scale
        assert np.abs(ops.coriolis - mu).max() <= TOL * max(1.0, np.abs(mu).max())
        assert np.abs(ops.gravity - Jinv.T @ ref.gravity(q)).max() <= TOL * scale
        checked += 1
    assert checked > 400


def test_operational_space_raises_near_singularity():
    from varigain.errors import SingularityError

    robot = puma560()
    # elbow singularity: wrist centre in line with the upper arm, q3 = -90 deg + atan(a3/d4)
    q = np.array([0.3, 0.4, -np.pi / 2 + np.arctan2(0.0203, 0.4318)])
    with pytest.raises(
        SingularityError, match=r"condition number .* exceeds the threshold 1e\+06"
    ):
        PositionTask().operational_space(robot, q, np.zeros(3))
