"""MuJoCo as a second plant: the robot's data as an MJCF model, behind the same controller.

:class:`MujocoPlant` is an :class:`varigain.sim.external.ExternalPlant`. :func:`simulate_mujoco`
runs a scenario's controller against it through :func:`varigain.sim.external.simulate_external`
(the very control law of the compiled loop, one sample at a time), so the Result, metrics and
reports are the built-in plant's.

What MuJoCo models in its own way, and so where the two plants differ by design:

* **Bodies.** Hinge (and slide) joints on the joint axes, each link's mass, centre of mass
  and inertia tensor, the motors' armature G^2 J_m on the joints. MuJoCo refuses inertias
  that break the triangle inequality of principal moments, and the PUMA's data-sheet link 3
  does (0.066 + 0.0125 < 0.086 kg m^2). :func:`balanced` raises each offending moment just
  enough. The MuJoCo plant, and the built-in plant it is compared with, run on that balanced
  copy.
* **Friction.** MuJoCo's ``frictionloss`` is a dry-friction constraint of the joint-side
  Coulomb level coulomb_scale G (|Tc+| + |Tc-|) / 2, not varigain's smoothed sign with its
  direction-dependent levels; ``damping`` is the viscous G^2 B_m, times viscous_scale.
* **Contact.** The plane is a plane geom and the tool a small sphere, in one explicit contact
  pair with MuJoCo's soft contact, an elliptic friction cone and the drag's μ. MuJoCo solves
  a contact row as ``f = (a_ref - a0) / (A + R)`` with ``a_ref = -b v - k r`` and the
  regulariser ``R = (1 - d) / d Â``, where Â is its own estimate of the row's inverse mass
  (the tool body's ``body_invweight0``, a constant). :func:`contact_reference` sets k and b
  (the direct, negative ``solref``) so that the static force is exactly varigain's
  ``K_m r`` and its damping ``D_m v``, for any impedance d. With d = :data:`IMPEDANCE` small,
  the pressing force drives the penetration as it compresses varigain's spring; a
  near-rigid d (MuJoCo's default 0.9-0.95) would make the contact ~100x stiffer and the
  normal inertia ~170x larger. What remains of MuJoCo's model along the normal is a
  fraction ``A / (A + R)`` (about 0.2 % here) of the applied force fed through at once.
  The drag is MuJoCo's friction cone, regularised: below the cone it is viscous with the
  slope μ f_ref / v_knee (f_ref the force target, else 1 N; v_knee at least
  :data:`FRICTION_KNEE`), from the pair's ``solreffriction`` and :data:`IMPRATIO`. Soft
  friction rows that slid on the cone's edge lifted the tool off in trials, stiffer ones
  (impratio) do not; a knee much sharper than 1 cm/s stiffens the normal while sliding.
* **Integration.** RK4 at the control period divided by the scenario's substeps, the drives'
  torque held over the period, as in varigain's loop.

Measured (tests/test_mujoco_plant.py): on the paper scenario the two plants agree on what the
paper's claims rest on, the steady x and y errors of both laws within 3 % and the saturated
fraction within 0.1 % of the samples. Polishing (the polish scenario) they agree on the
pressing force and its error; see the tests for the tolerances and ``docs/modelling.md``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from varigain.control.controller import Controller
from varigain.errors import ConfigError
from varigain.plant.plant import Plant
from varigain.robots import SerialChain
from varigain.sim.external import simulate_external
from varigain.sim.result import Result
from varigain.sim.settings import Settings
from varigain.tasks import POSE, PositionTask, task_on
from varigain.trajectories import Trajectory

#: Radius of the tool's contact sphere [m]: small, so that its curvature does not matter.
TOOL_RADIUS = 1e-3
#: MuJoCo's constraint impedance d of the contact, at any depth: small, so that the contact
#: yields like varigain's spring (see the module doc; MuJoCo's floor is 1e-4).
IMPEDANCE = 1e-3
#: MuJoCo's ratio of frictional to normal impedance (elliptic cones): friction rows that are
#: not soft keep the tool on the plane while it slides.
IMPRATIO = 10.0
#: The normal force [N] at which MuJoCo's regularised drag has the slope μ f / v_knee when
#: the scenario sets no force target.
REFERENCE_FORCE = 1.0
#: The least sliding speed [m/s] at which MuJoCo's regularised drag reaches the friction cone.
#: A sharper knee (varigain's default v_s is 1 mm/s) makes the elliptic cone hold the normal
#: stiffer while the tool slides: polishing with 10 N, the penetration times K_m was 60 % of
#: the force with a 1 mm/s knee, 97 % with 1 cm/s, and the drag 94 % of μ f_n (measured on
#: the polish scenario's constant law).
FRICTION_KNEE = 0.01


def need_mujoco() -> object:
    """The mujoco module, or a clear message saying what to install."""
    try:
        import mujoco
    except ImportError:
        raise ConfigError(
            "the MuJoCo plant needs the mujoco package: pip install 'varigain[mujoco]'"
        ) from None
    return mujoco


def version() -> str:
    """The installed MuJoCo's version."""
    return str(getattr(need_mujoco(), "__version__", "?"))


def balanced(robot: SerialChain) -> tuple[SerialChain, bool]:
    """The robot with each link's inertia raised to meet MuJoCo's triangle inequality.

    Returns the robot and whether any link changed. Each principal moment larger than the sum
    of the other two gives the excess (plus 1e-9 kg m^2) half to each of the others. The first
    link turns only about its joint axis, so :func:`mjcf` pads it instead.
    """
    tensors, changed = [], False
    for k, inertia in enumerate(robot.link_inertia):
        vals, vecs = np.linalg.eigh(inertia)
        for _ in range(3):
            for a in range(3):
                others = vals.sum() - vals[a]
                if vals[a] > others:
                    vals[(a + 1) % 3] += (vals[a] - others) / 2 + 1e-9
                    vals[(a + 2) % 3] += (vals[a] - others) / 2 + 1e-9
                    changed = changed or k > 0
        tensors.append(vecs @ np.diag(vals) @ vecs.T if k else inertia)
    return replace(robot, link_inertia=np.array(tensors)), changed


def mjcf_text(plant: Plant, settings: Settings, task: PositionTask | None = None) -> str:
    """The MJCF text of ``plant`` (its robot balanced first: :func:`balanced`)."""
    from scipy.spatial.transform import Rotation

    chain = plant.robot
    fr = plant.friction
    loss = fr.coulomb_scale * np.abs(chain.gear) * 0.5 * np.abs(chain.coulomb).sum(axis=1)
    damping = fr.viscous_scale * chain.gear**2 * chain.viscous

    def quat(rot: np.ndarray) -> str:
        x, y, z, w = Rotation.from_matrix(rot).as_quat()
        return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"

    def vec(v: object) -> str:
        return " ".join(f"{float(x):.17g}" for x in np.asarray(v, dtype=float).ravel())

    _, _, com_b, inertia_b, _, _, tool = chain.kernel_args()  # in the bodies' frames
    body, closing = "", ""
    kind = ["slide" if p else "hinge" for p in chain.prismatic]
    for i in range(chain.dof):
        place = np.asarray(chain.joints)[i]
        inertia = inertia_b[i]
        if i == 0 and not chain.prismatic[0]:  # turns about z only: pad what never enters
            pad = max(0.0, inertia[2, 2] - inertia[0, 0] - inertia[1, 1]) / 2 + 1e-6
            inertia = inertia + np.diag([pad, pad, 0.0])
        full = vec([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                    inertia[1, 2]])  # fmt: skip
        body += (f'<body name="l{i}" pos="{vec(place[:, 3])}" quat="{quat(place[:, :3])}">'
                 f'<joint name="j{i}" type="{kind[i]}" axis="0 0 1" '
                 f'armature="{chain.armature[i]:.17g}" frictionloss="{loss[i]:.17g}" '
                 f'damping="{damping[i]:.17g}"/>'
                 f'<inertial pos="{vec(com_b[i])}" mass="{max(chain.mass[i], 1e-9):.17g}" '
                 f'fullinertia="{full}"/>')  # fmt: skip
        closing += "</body>"
    env = plant.contact
    contact = '<flag contact="disable"/>' if not env.enabled else ""
    body += f'<site name="tool" pos="{vec(tool)}"/>'
    cond = 3 if env.friction > 0 else 1
    world, pair = "", ""
    if env.enabled:  # one explicit pair: its parameters are the contact's, nothing is mixed
        body += (f'<geom name="tool" type="sphere" size="{TOOL_RADIUS}" pos="{vec(tool)}" '
                 f'mass="0" contype="0" conaffinity="0"/>')  # fmt: skip
        n = _normal3(plant, task)
        # the plane n . x = h, lowered by the sphere's radius: the sphere's surface touches it
        # where the tool point reaches the plane
        centre = (env.height - TOOL_RADIUS) * n
        zrot = Rotation.align_vectors([n], [[0.0, 0.0, 1.0]])[0].as_matrix()
        world = (f'<geom name="plane" type="plane" size="0 0 1" pos="{vec(centre)}" '
                 f'quat="{quat(zrot)}" contype="0" conaffinity="0"/>')  # fmt: skip
        mu = f"{env.friction:.17g}"
        imp = f"{IMPEDANCE:.17g}"
        # solref and solreffriction are placeholders in the direct form; contact_reference
        # sets them once the model knows its inverse masses
        pair = (f'<contact><pair geom1="tool" geom2="plane" condim="{cond}" '
                f'friction="{mu} {mu} 0 0 0" solref="-1 -1" solreffriction="0 -1" '
                f'solimp="{imp} {imp} 0.001"/></contact>')  # fmt: skip
    g = chain.gravity_vector
    step = settings.control_period / settings.plant_substeps
    option = (f'<option timestep="{step:.17g}" integrator="RK4" gravity="{vec(g)}" '
              f'cone="elliptic" impratio="{IMPRATIO:.17g}">')  # fmt: skip
    return (f"<mujoco>{option}{contact}</option><worldbody>{world}{body}{closing}"
            f"</worldbody>{pair}</mujoco>")  # fmt: skip


def contact_reference(model: object, plant: Plant, force: float) -> None:
    """Set the contact pair's direct solref and solreffriction (see the module doc).

    With Â the tool body's translational ``body_invweight0`` (MuJoCo's estimate of a contact
    row's inverse mass, which its regulariser uses), ``solref = (-K_m (1 - d) Â,
    -D_m (1 - d) Â)`` makes the static contact force K_m r and its damping D_m v; the
    friction rows' damping gives the drag the slope μ f_ref / v_knee below the cone (v_knee
    the larger of v_s and :data:`FRICTION_KNEE`), f_ref the
    ``force`` [N] if positive (the controller's force target), else :data:`REFERENCE_FORCE`.
    """
    env = plant.contact
    body = model.geom_bodyid[model.geom("tool").id]  # type: ignore[attr-defined]
    scale = (1.0 - IMPEDANCE) * float(model.body_invweight0[body, 0])  # type: ignore[attr-defined]
    model.pair_solref[0] = (-env.stiffness * scale, -env.damping * scale)  # type: ignore[attr-defined]
    knee = max(env.slip_velocity, FRICTION_KNEE)
    slope = env.friction * (force if force > 0 else REFERENCE_FORCE) / knee
    model.pair_solreffriction[0] = (0.0, -slope / IMPRATIO * scale)  # type: ignore[attr-defined]


def _normal3(plant: Plant, task: PositionTask | None) -> np.ndarray:
    """The plane's normal in the base frame (the task's position rows are base coordinates)."""
    axes = task_on(plant.robot, task).axes
    n = np.zeros(3)
    n[list(axes)] = plant.contact.normal[: len(axes)]
    return n


class MujocoPlant:
    """``plant`` (a varigain Plant) simulated by MuJoCo; see the module doc."""

    def __init__(
        self,
        plant: Plant,
        settings: Settings,
        force: float = 0.0,
        mjcf: str | None = None,
        task: PositionTask | None = None,
    ) -> None:
        """Build the MuJoCo model and data (its robot balanced, :func:`balanced`).

        ``force``: the normal force [N] the drag's regularisation is tuned at
        (:func:`contact_reference`), the controller's force target. ``mjcf``: an MJCF file
        of your own instead, used as it is (its contacts, gravity and joints) except for the
        time step, the control period over the substeps; it needs a site named ``tool``
        at the task point, and as many degrees of freedom as the robot has joints. ``task``:
        the controller's, the coordinates of the contact force (None: the tool point along
        the robot's workspace axes).

        Raises:
            ConfigError: mujoco is missing, or the file cannot be read, is not MJCF, has
                another number of joints or no ``tool`` site (the message names which).
        """
        mujoco = need_mujoco()
        self._mj = mujoco
        if mjcf is None:
            robot, _ = balanced(plant.robot)
            self.plant = replace(plant, robot=robot)
            self.model = mujoco.MjModel.from_xml_string(mjcf_text(self.plant, settings, task))  # type: ignore[attr-defined]
            if plant.contact.enabled:
                contact_reference(self.model, self.plant, force)
        else:
            self.plant = plant
            self.model = _load(mujoco, mjcf)
            _check_joints(mujoco, self.model, plant.robot, mjcf)
            self.model.opt.timestep = settings.control_period / settings.plant_substeps
        try:
            site = self.model.site("tool").id
        except KeyError:
            raise ConfigError(f"{mjcf or 'the model'} has no site named 'tool' (the task "
                              "point; its body's contacts are f_m)") from None  # fmt: skip
        self.data = mujoco.MjData(self.model)  # type: ignore[attr-defined]
        self._substeps = int(settings.plant_substeps)
        task = task_on(plant.robot, task)
        self._rows = list(task.axes)
        self._frame = task.data().frame if task.kind == POSE else None
        self._site = site
        self._body = int(self.model.site_bodyid[site])

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
        """Start at (q0, qd0); the contact force there [N]."""
        self._mj.mj_resetData(self.model, self.data)  # type: ignore[attr-defined]
        self.data.qpos[:] = q0
        self.data.qvel[:] = qd0
        self._mj.mj_forward(self.model, self.data)  # type: ignore[attr-defined]
        return self.force()

    def step(self, tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hold ``tau`` [N m] over the control period; the new state and contact force."""
        self.data.qfrc_applied[:] = tau
        for _ in range(self._substeps):
            self._mj.mj_step(self.model, self.data)  # type: ignore[attr-defined]
        self._mj.mj_forward(self.model, self.data)  # type: ignore[attr-defined]
        return self.data.qpos.copy(), self.data.qvel.copy(), self.force()

    def force(self) -> np.ndarray:
        """f_m: the force [N] the tool's body exerts on what it touches, in task coordinates.

        A pose task's orientation rows get the moment [N m] about the tool point, in the task
        frame: what J^T maps to the joints with the orientation rows' Jacobian.
        """
        total, moment = np.zeros(3), np.zeros(3)
        tool = self.data.site_xpos[self._site]
        f6 = np.zeros(6)
        body = self.model.geom_bodyid
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            b1, b2 = body[c.geom1], body[c.geom2]
            if self._body not in (b1, b2) or b1 == b2:
                continue
            self._mj.mj_contactForce(self.model, self.data, i, f6)  # type: ignore[attr-defined]
            world = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
            on_tool = world if b1 == self._body else -world
            total += on_tool
            moment += np.cross(c.pos - tool, on_tool)
        if self._frame is None:
            return total[self._rows]
        return np.concatenate([total[self._rows], self._frame.T @ moment])


def _check_joints(mujoco: Any, model: Any, robot: Any, path: str) -> None:
    """Refuse an MJCF whose joints are not the robot's: the count, nq = nv, each joint's type.

    The loop writes q and qd straight into qpos and qvel, so a ball or free joint (more
    coordinates than speeds), a slide for a turn, or one joint too many would silently run
    another robot.
    """
    n = robot.dof
    if model.nv != n or model.nq != n or model.njnt != n:
        raise ConfigError(f"plant.mjcf: {path} has {model.njnt} joints, nq = {model.nq} and "
                          f"nv = {model.nv}; the robot {robot.name!r} has {n} one-axis joints "
                          f"(nq = nv = {n})")  # fmt: skip
    kinds = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}
    slides = getattr(robot, "prismatic", None) or (False,) * n
    for j in range(n):
        got = kinds.get(int(model.jnt_type[j]), "ball or free")
        want = "slide" if slides[j] else "hinge"
        if got != want:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
            raise ConfigError(f"plant.mjcf: {path}: joint {name!r} (joint {j + 1}) is a {got}; "
                              f"joint {j + 1} of the robot {robot.name!r} is a "
                              f"{'prismatic' if slides[j] else 'revolute'} joint, a {want} in "
                              "MJCF")  # fmt: skip


def _load(mujoco: object, path: str) -> object:
    """The MJCF file at ``path`` as a model, or a ConfigError saying why not."""
    from pathlib import Path

    if Path(path).is_dir():
        raise ConfigError(f"plant.mjcf: {path} is a directory; expected an MJCF file")
    if not Path(path).is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        return mujoco.MjModel.from_xml_path(str(path))  # type: ignore[attr-defined]
    except ValueError as exc:
        raise ConfigError(f"{path} is not a MuJoCo model MuJoCo can load: {exc}") from None


def simulate_mujoco(
    plant: Plant, controller: Controller, trajectory: Trajectory, q0: object,
    settings: Settings, mjcf: str | None = None,
) -> Result:  # fmt: skip
    """``controller`` against the MuJoCo plant of ``plant`` or of the file ``mjcf``.

    A model varigain builds runs the robot balanced (:func:`balanced`); see :class:`MujocoPlant`.
    """
    target = controller.impedance.force_target
    force = float(np.linalg.norm(target)) if target is not None else 0.0
    mj = MujocoPlant(plant, settings, force, mjcf, controller.task_of(plant.robot))
    c = controller if controller.model is None else replace(controller, model=mj.plant.robot)
    return simulate_external(mj, mj.plant.robot, c, trajectory, q0, settings,
                             drive_limits=plant.drive_limits, sensor=plant.sensor)  # fmt: skip
