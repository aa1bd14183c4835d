"""MuJoCo as a second plant: the robot's data as an MJCF model, behind the same controller.

:class:`MujocoPlant` is an :class:`varigain.external.ExternalPlant`. :func:`simulate_mujoco`
runs a scenario's controller against it through :func:`varigain.external.simulate_external`
(the very control law of the compiled loop, one sample at a time), so the Result, metrics and
reports are the built-in plant's.

What MuJoCo models in its own way, and so where the two plants differ by design:

* **Bodies.** Hinge joints on the DH axes, each link's mass, centre of mass and inertia
  tensor, the motors' armature G^2 J_m on the joints. MuJoCo refuses inertias that break the
  triangle inequality of principal moments, and the PUMA's data-sheet link 3 does (0.066 +
  0.0125 < 0.086 kg m^2). :func:`balanced` raises each offending moment just enough. The
  MuJoCo plant, and the built-in plant it is compared with, run on that balanced copy.
* **Friction.** MuJoCo's ``frictionloss`` is a dry-friction constraint of the joint-side
  Coulomb level coulomb_scale G (|Tc+| + |Tc-|) / 2, not varigain's smoothed sign with its
  direction-dependent levels; ``damping`` is the viscous G^2 B_m, times viscous_scale.
* **Contact.** The plane is a plane geom with MuJoCo's soft contact. Its reference is the
  plane's stiffness and damping per unit of the arm's effective mass along the normal,
  updated every step (``solref = -K_m / m -D_m / m``), and its impedance is near 1
  (``solimp``), so that it comes close to varigain's spring. It is still a constraint solved
  per step, with MuJoCo's friction cone for the drag. The tool is a sphere of
  :data:`TOOL_RADIUS` whose surface touches the plane where varigain's tool point does.
* **Integration.** RK4 at the control period divided by the scenario's substeps, the drives'
  torque held over the period, as in varigain's loop.

Measured (tests/test_mujoco_plant.py): on the paper scenario the two plants agree on what the
paper's claims rest on, the steady x and y errors of both laws within 3 % and the saturated
fraction within 0.1 % of the samples. They do not agree on the z error and the contact force,
which differ by a factor of about 2 at 0.003 N. Pressing with 10 N (the polish scenario) they
do not agree at all: MuJoCo's soft contact is a constraint that imposes its reference
dynamics on the penetration, not a spring that the applied force compresses. The constant law
then holds the mean force (10.1 N) but with 7 N of RMS ripple and 450 N bounces, and the
variable law leaves its joint limits. A MuJoCo contact that polishes like varigain's plane
is still to be found (issue #16).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from varigain.errors import ConfigError
from varigain.external import simulate_external
from varigain.models import SerialChain
from varigain.result import Result
from varigain.simulate import Controller, Plant, Settings
from varigain.trajectories import Trajectory

#: Radius of the tool's contact sphere [m]: small, so that its curvature does not matter.
TOOL_RADIUS = 1e-3
#: MuJoCo's constraint impedance (solimp d0, dwidth, width): near 1 at any depth, so that the
#: contact force is close to the reference's spring and damper.
SOLIMP = "0.99 0.99 0.001"


def need_mujoco() -> object:
    """The mujoco module, or a clear message saying what to install."""
    try:
        import mujoco
    except ImportError:
        raise ConfigError(
            "the MuJoCo plant needs the mujoco package: pip install 'varigain[mujoco]'"
        ) from None
    return mujoco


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


def mjcf(plant: Plant, settings: Settings) -> str:
    """The MJCF text of ``plant`` (its robot balanced first: :func:`balanced`)."""
    from scipy.spatial.transform import Rotation

    chain = plant.robot
    fr = plant.friction
    loss = fr.coulomb_scale * np.abs(chain.gear) * 0.5 * np.abs(chain.coulomb).sum(axis=1)
    damping = fr.viscous_scale * chain.gear**2 * chain.viscous

    def fixed(row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th, d, a, al = row[:4]
        rz = Rotation.from_euler("z", th).as_matrix()
        rx = Rotation.from_euler("x", al).as_matrix()
        return rz @ rx, rz @ np.array([a, 0.0, d])

    def quat(rot: np.ndarray) -> str:
        x, y, z, w = Rotation.from_matrix(rot).as_quat()
        return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"

    def vec(v: object) -> str:
        return " ".join(f"{float(x):.17g}" for x in np.asarray(v, dtype=float).ravel())

    body, closing = "", ""
    r_prev, t_prev = np.eye(3), np.zeros(3)
    for i in range(chain.dof):
        r_x, t_x = fixed(chain.dh[i])
        com = r_x @ chain.com[i] + t_x
        inertia = r_x @ chain.link_inertia[i] @ r_x.T
        if i == 0:  # turns only about its axis (z here): pad the moments that never enter
            pad = max(0.0, inertia[2, 2] - inertia[0, 0] - inertia[1, 1]) / 2 + 1e-6
            inertia = inertia + np.diag([pad, pad, 0.0])
        full = vec([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                    inertia[1, 2]])  # fmt: skip
        body += (f'<body name="l{i}" pos="{vec(t_prev)}" quat="{quat(r_prev)}">'
                 f'<joint name="j{i}" type="hinge" axis="0 0 1" '
                 f'armature="{chain.armature[i]:.17g}" frictionloss="{loss[i]:.17g}" '
                 f'damping="{damping[i]:.17g}"/>'
                 f'<inertial pos="{vec(com)}" mass="{max(chain.mass[i], 1e-9):.17g}" '
                 f'fullinertia="{full}"/>')  # fmt: skip
        closing += "</body>"
        r_prev, t_prev = r_x, t_x
    tool = r_prev @ chain.tool + t_prev
    env = plant.contact
    contact = '<flag contact="disable"/>' if not env.enabled else ""
    body += f'<site name="tool" pos="{vec(tool)}"/>'
    cond = 3 if env.friction > 0 else 1
    if env.enabled:  # MuJoCo takes the larger condim and friction of the two geoms: both alike
        body += (f'<geom name="tool" type="sphere" size="{TOOL_RADIUS}" pos="{vec(tool)}" '
                 f'mass="0" contype="1" conaffinity="1" condim="{cond}" '
                 f'friction="{env.friction:.17g} 0 0"/>')  # fmt: skip
    world = ""
    if env.enabled:
        n = _normal3(plant)
        # the plane n . x = h, lowered by the sphere's radius: the sphere's surface touches it
        # where the tool point reaches the plane
        centre = (env.height - TOOL_RADIUS) * n
        zrot = Rotation.align_vectors([n], [[0.0, 0.0, 1.0]])[0].as_matrix()
        world = (f'<geom name="plane" type="plane" size="0 0 1" pos="{vec(centre)}" '
                 f'quat="{quat(zrot)}" contype="1" conaffinity="1" condim="{cond}" '
                 f'friction="{env.friction:.17g} 0 0" solref="{-env.stiffness:.17g} '
                 f'{-env.damping:.17g}" solimp="{SOLIMP}"/>')  # fmt: skip
    g = chain.gravity_vector
    step = settings.control_period / settings.plant_substeps
    option = f'<option timestep="{step:.17g}" integrator="RK4" gravity="{vec(g)}">'
    return (
        f"<mujoco>{option}{contact}</option><worldbody>{world}{body}{closing}</worldbody></mujoco>"
    )


def _normal3(plant: Plant) -> np.ndarray:
    """The plane's normal in the base frame (the task's axes are base coordinates)."""
    rows = list(plant.robot.task_axes)
    n = np.zeros(3)
    n[rows] = plant.contact.normal
    return n


class MujocoPlant:
    """``plant`` (a varigain Plant) simulated by MuJoCo; see the module doc."""

    def __init__(self, plant: Plant, settings: Settings) -> None:
        """Build the MuJoCo model and data (its robot balanced, :func:`balanced`)."""
        mujoco = need_mujoco()
        robot, _ = balanced(plant.robot)
        self.plant = replace(plant, robot=robot)
        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(mjcf(self.plant, settings))  # type: ignore[attr-defined]
        self.data = mujoco.MjData(self.model)  # type: ignore[attr-defined]
        if self.model.nv != robot.dof:
            raise ConfigError(f"the MuJoCo model has {self.model.nv} joints; the robot "
                              f"{robot.name!r} has {robot.dof}")  # fmt: skip
        self._substeps = int(settings.plant_substeps)
        self._rows = list(robot.task_axes)
        self._tool = self.model.geom("tool").id if plant.contact.enabled else -1
        self._plane = self.model.geom("plane").id if plant.contact.enabled else -1
        self._site = self.model.site("tool").id
        self._normal = _normal3(self.plant)
        n = robot.dof
        self._M, self._J = np.zeros((n, n)), np.zeros((3, n))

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
            self._contact_reference()
            self._mj.mj_step(self.model, self.data)  # type: ignore[attr-defined]
        self._mj.mj_forward(self.model, self.data)  # type: ignore[attr-defined]
        return self.data.qpos.copy(), self.data.qvel.copy(), self.force()

    def _contact_reference(self) -> None:
        """The contact's reference as the plane's K_m and D_m for the arm's current inertia.

        MuJoCo's soft contact takes its stiffness and damping per unit of effective mass at
        the contact (a reference acceleration). Dividing K_m and D_m by the arm's effective
        mass along the normal, 1 / (n J M^-1 J^T n), at the current state makes the contact
        force K_m delta + D_m d(delta)/dt, as varigain's plane.
        """
        if self._plane < 0:
            return
        mj = self._mj
        mj.mj_fullM(self.model, self.data, self._M)  # type: ignore[attr-defined]
        mj.mj_jacSite(self.model, self.data, self._J, None, self._site)  # type: ignore[attr-defined]
        jn = self._normal @ self._J
        mass = 1.0 / float(jn @ np.linalg.solve(self._M, jn))
        env = self.plant.contact
        self.model.geom_solref[self._plane] = (-env.stiffness / mass, -env.damping / mass)

    def force(self) -> np.ndarray:
        """f_m [N]: the force the tool exerts on the plane, in task coordinates."""
        total = np.zeros(3)
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if self._tool not in (c.geom1, c.geom2):
                continue
            self._mj.mj_contactForce(self.model, self.data, i, f6)  # type: ignore[attr-defined]
            world = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, from geom1
            total += world if c.geom1 == self._tool else -world
        return total[self._rows]


def simulate_mujoco(
    plant: Plant, controller: Controller, trajectory: Trajectory, q0: object,
    settings: Settings,
) -> Result:  # fmt: skip
    """``controller`` against the MuJoCo plant of ``plant`` (its robot balanced)."""
    mj = MujocoPlant(plant, settings)
    c = controller if controller.model is None else replace(controller, model=mj.plant.robot)
    return simulate_external(mj, mj.plant.robot, c, trajectory, q0, settings,
                             drive_limits=plant.drive_limits)  # fmt: skip
