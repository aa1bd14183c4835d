"""The paper's closed loop written as a user would with each peer library, in Python.

One NumPy implementation of the controller, friction, drives and contact (what a user writes
around a dynamics library), fed by each peer's own model terms and forward dynamics:

* Pinocchio: ``crba``, ``nonLinearEffects``, frame Jacobian and classical acceleration for the
  controller; ``aba`` for the plant, RK4 with the same stages as varigain;
* Robotics Toolbox for Python: ``inertia``, ``coriolis``, ``gravload``, ``jacob0``,
  ``jacob0_dot`` for the controller; ``accel`` for the plant, RK4;
* MuJoCo: ``mj_fullM``, ``qfrc_bias``, ``mj_jacSite``, ``mj_jacDot`` for the controller;
  ``mj_step`` with its RK4 integrator for the plant, friction and contact applied as joint
  forces held over the step (MuJoCo cannot re-evaluate them inside its stages).

All of them build the robot from varigain's own chain data, so they compute the same loop.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from varigain.scenario import Experiment
from varigain.tasks.error import POSE

# the NumPy loop is the tests' independent reference of the control law; the peers reuse it
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from numpy_loop import NumpyLoop  # noqa: E402


def pinocchio_loop(exp: Experiment, controller_index: int, horizon: float) -> np.ndarray:
    """The loop over Pinocchio."""
    import pinocchio as pin
    from reference import pinocchio_arm

    arm = pinocchio_arm(exp.plant.robot)
    model, data, fid = arm.model, arm.data, arm.tool
    task = exp.task
    rows = list(task.axes)
    Rf = task.data().frame  # a pose's task frame (the tool frame is the last body's, as ours)
    pose = task.kind == POSE
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def jacobian(q):
        J6 = pin.computeFrameJacobian(model, data, q, fid, frame)
        return np.vstack([J6[:3][rows], Rf.T @ J6[3:]]) if pose else J6[:3][rows]

    def position(q):
        p = data.oMf[fid].translation[rows]
        if not pose:
            return p.copy()
        return np.concatenate([p, pin.log3(Rf.T @ data.oMf[fid].rotation)])

    def terms(q, qd):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        c = pin.nonLinearEffects(model, data, q, qd) - g
        pin.forwardKinematics(model, data, q, qd, np.zeros_like(q))
        pin.updateFramePlacements(model, data)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, frame)
        jd = np.concatenate([acc.linear[rows], Rf.T @ acc.angular]) if pose else acc.linear[rows]
        return M, c, g, position(q), jacobian(q), jd

    def plant_terms(q):
        J = jacobian(q)  # computeFrameJacobian updates the frames at q
        return position(q), J

    def accel(q, qd, tau):
        return pin.aba(model, data, q, qd, tau).copy()

    return NumpyLoop(exp, controller_index).run_rk4(terms, plant_terms, accel, horizon)


def rtb_robot(exp: Experiment):
    """A roboticstoolbox DHRobot from varigain's chain data (no RTB friction: ours is added)."""
    import roboticstoolbox as rtb
    from spatialmath import SE3

    chain = exp.plant.robot
    links = []
    for i in range(chain.dof):
        th, d, a, al = chain.dh[i]
        links.append(
            rtb.RevoluteDH(
                d=d,
                a=a,
                alpha=al,
                offset=th,
                m=chain.mass[i],
                r=chain.com[i],
                I=chain.link_inertia[i],
                Jm=chain.motor_inertia[i],
                G=chain.gear[i],
                B=0.0,
                Tc=[0.0, 0.0],
            )  # fmt: skip
        )
    robot = rtb.DHRobot(links, name="varigain-" + chain.name, tool=SE3(*chain.tool))
    robot.gravity = chain.gravity_vector
    return robot


def rtb_loop(exp: Experiment, controller_index: int, horizon: float) -> np.ndarray:
    """The loop over roboticstoolbox-python."""
    robot = rtb_robot(exp)
    rows = list(exp.task.rows)

    def terms(q, qd):
        M = robot.inertia(q)
        c = robot.coriolis(q, qd) @ qd
        g = robot.gravload(q)
        x = robot.fkine(q).t[rows]
        J = robot.jacob0(q)[:3][rows]
        jd = (robot.jacob0_dot(q, qd)[:3] @ qd)[rows]
        return M, c, g, x, J, jd

    def plant_terms(q):
        return robot.fkine(q).t[rows], robot.jacob0(q)[:3][rows]

    def accel(q, qd, tau):
        return np.asarray(robot.accel(q, qd, tau)).reshape(-1)

    return NumpyLoop(exp, controller_index).run_rk4(terms, plant_terms, accel, horizon)


def mujoco_compatible(exp: Experiment) -> Experiment:
    """The experiment on a robot whose inertias MuJoCo accepts.

    The data sheet's link-3 inertia (0.066, 0.086, 0.0125) kg m^2 breaks the triangle
    inequality of principal moments (0.066 + 0.0125 < 0.086), and so does the lumped link;
    MuJoCo refuses such bodies. Each offending principal moment is raised just enough; the first
    link, which only turns about its joint axis, gets the padding about its other axes. The
    bench then compares MuJoCo with varigain on this same robot.
    """
    from dataclasses import replace

    from varigain.sim.mujoco_plant import balanced

    robot, _ = balanced(exp.plant.robot)
    # the scenario's controllers carry no model of their own (None: the plant's robot), so they
    # invert this same balanced robot; a controller with a model of its own gets it replaced,
    # since a balanced plant with the original model would be a mismatch, not the same loop
    controllers = tuple(c if c.model is None else replace(c, model=robot) for c in exp.controllers)
    return replace(exp, robot=robot, plant=replace(exp.plant, robot=robot),
                   controllers=controllers)  # fmt: skip


def mujoco_model(exp: Experiment):
    """An MJCF model of the chain: hinge joints on the DH axes, armature, RK4 at the period."""
    import mujoco
    from scipy.spatial.transform import Rotation

    chain = exp.plant.robot

    def fixed(row):
        th, d, a, al = row
        Rz = Rotation.from_euler("z", th).as_matrix()
        Rx = Rotation.from_euler("x", al).as_matrix()
        return Rz @ Rx, Rz @ np.array([a, 0.0, d])

    def quat(R):
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"

    body = ""
    closing = ""
    R_prev, t_prev = np.eye(3), np.zeros(3)
    for i in range(chain.dof):
        R_x, t_x = fixed(chain.dh[i])
        com = R_x @ chain.com[i] + t_x
        inertia = R_x @ chain.link_inertia[i] @ R_x.T
        if i == 0:
            # the first link only turns about its joint axis (z here): its other moments never
            # enter the dynamics, so pad them until MuJoCo's triangle inequality holds
            pad = max(0.0, inertia[2, 2] - inertia[0, 0] - inertia[1, 1]) / 2 + 1e-6
            inertia = inertia + np.diag([pad, pad, 0.0])
        moments = (inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                   inertia[1, 2])  # fmt: skip
        full = " ".join(f"{v:.17g}" for v in moments)
        mass = max(chain.mass[i], 1e-9)
        pos = " ".join(f"{v:.17g}" for v in t_prev)
        cpos = " ".join(f"{v:.17g}" for v in com)
        body += (f'<body name="l{i}" pos="{pos}" quat="{quat(R_prev)}"><joint name="j{i}" '
                 f'type="hinge" axis="0 0 1" armature="{chain.armature[i]:.17g}"/>'
                 f'<inertial pos="{cpos}" mass="{mass:.17g}" fullinertia="{full}"/>')  # fmt: skip
        closing += "</body>"
        R_prev, t_prev = R_x, t_x
    tool = R_prev @ chain.tool + t_prev
    body += f'<site name="tool" pos="{tool[0]:.17g} {tool[1]:.17g} {tool[2]:.17g}"/>'
    g = chain.gravity_vector
    step = exp.settings.control_period / exp.settings.plant_substeps
    xml = (f'<mujoco><option timestep="{step}" integrator="RK4" '
           f'gravity="{g[0]} {g[1]} {g[2]}"><flag contact="disable"/></option>'
           f"<worldbody>{body}{closing}</worldbody></mujoco>")  # fmt: skip
    return mujoco.MjModel.from_xml_string(xml)


def mujoco_loop(exp: Experiment, controller_index: int, horizon: float) -> np.ndarray:
    """MuJoCo as the plant (and the source of the controller's model terms)."""
    import mujoco

    model = mujoco_model(exp)
    data = mujoco.MjData(model)
    loop = NumpyLoop(exp, controller_index)
    rows = list(exp.task.rows)
    sid = model.site("tool").id
    n = model.nv
    M = np.zeros((n, n))
    jacp = np.zeros((3, n))
    jdot = np.zeros((3, n))
    data.qpos[:] = exp.q0
    data.qvel[:] = 0.0
    steps = int(round(horizon / exp.settings.control_period))
    errors = np.zeros((steps + 1, loop.m))
    for k in range(steps + 1):
        mujoco.mj_forward(model, data)
        qd = data.qvel.copy()
        mujoco.mj_fullM(model, data, M)
        bias = data.qfrc_bias.copy()  # C qd + g
        mujoco.mj_jacSite(model, data, jacp, None, sid)
        mujoco.mj_jacDot(model, data, jdot, None, data.site_xpos[sid], model.site_bodyid[sid])
        x = data.site_xpos[sid][rows].copy()
        J = jacp[rows].copy()
        jd = (jdot @ qd)[rows]
        force = loop.contact(x, J @ qd)
        # qM includes the armature; qfrc_bias is C qd + g, so g is folded into c here
        tau_cmd, errors[k] = loop.control(k * loop.dt, M, bias, np.zeros(n), x, J, jd, qd,
                                          force, data.qpos.copy())  # fmt: skip
        if k == steps:
            break
        tau = loop.drive(tau_cmd, qd)
        for j in range(exp.settings.plant_substeps):  # friction and contact held over each
            if j:
                mujoco.mj_forward(model, data)
                mujoco.mj_jacSite(model, data, jacp, None, sid)
                J = jacp[rows].copy()
                force = loop.contact(data.site_xpos[sid][rows].copy(), J @ data.qvel)
            data.qfrc_applied[:] = tau - loop.friction(data.qvel.copy()) - J.T @ force
            mujoco.mj_step(model, data)
    return errors


def mujoco_floor(exp: Experiment, horizon: float) -> None:
    """MuJoCo stepping the same model with zero input: the floor of any MuJoCo loop."""
    import mujoco

    model = mujoco_model(exp)
    data = mujoco.MjData(model)
    data.qpos[:] = exp.q0
    s = exp.settings
    for _ in range(int(round(horizon / s.control_period)) * s.plant_substeps):
        mujoco.mj_step(model, data)
