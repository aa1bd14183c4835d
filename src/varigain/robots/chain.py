"""Serial-chain robots as data, and the Python face of the compiled kernels."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from varigain._numerics import rounded
from varigain.bundles import POSITION, ChainData, ModelTerms, TaskData
from varigain.dynamics import kernels
from varigain.errors import ConfigError, UnreachableError
from varigain.robots.dh import dh_placements


def position_axes(name: str, value: object) -> tuple[int, ...]:
    """``value`` as base-frame axes (0 = x, 1 = y, 2 = z), or a ConfigError naming ``name``.

    Args:
        name: what they are, for the message ("task axes", "workspace_axes").
        value: 1 to 3 distinct integers among 0, 1, 2.
    """
    try:
        axes = tuple(int(a) for a in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be integers 0, 1, 2; got {value!r}") from None
    if not 1 <= len(axes) <= 3 or len(set(axes)) != len(axes) or not set(axes) <= {0, 1, 2}:
        raise ConfigError(
            f"{name} must be 1 to 3 distinct values among 0, 1, 2 (x, y, z); got {axes}"
        )
    return axes


def _array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ConfigError(f"{name} must have shape {shape}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite; got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Drives:
    """DC drives per joint (``docs/modelling.md`` §5).

    Attributes:
        torque_constant: Km [N m/A] (equal to the back-EMF constant Kb [V s/rad] in SI).
        resistance: armature resistance R [ohm].
        current_limit: |i| limit [A].
        voltage_limit: |V| limit [V].
    """

    torque_constant: np.ndarray
    resistance: np.ndarray
    current_limit: np.ndarray
    voltage_limit: np.ndarray

    def __post_init__(self) -> None:
        """Validate: every value positive and finite, one per joint (no voltage limit: inf)."""
        n = np.size(self.torque_constant)
        for name in ("torque_constant", "resistance", "current_limit", "voltage_limit"):
            value = np.array(getattr(self, name), dtype=float)
            off = name == "voltage_limit" and value.shape == (n,) and np.all(value == np.inf)
            arr = value if off else _array(name, value, (n,))
            if np.any(arr <= 0):
                raise ConfigError(f"{name} must be positive; got {arr.tolist()}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def torque_limits(cls, effort: np.ndarray) -> Drives:
        """Drives that clip the torque at ``effort`` [N m] and nothing else (a URDF's limits).

        The DC-drive model of the module with K_m = 1 N m/A, R = 1 ohm, i_max = effort and
        no voltage limit (V_max = inf): the delivered torque is the command clipped at the
        effort limit; the voltages it reports are not a motor's.
        """
        n = np.size(effort)
        return cls(np.ones(n), np.ones(n), np.asarray(effort, dtype=float), np.full(n, np.inf))

    @property
    def torque_only(self) -> bool:
        """True for :meth:`torque_limits` drives: no voltage limit."""
        return bool(np.all(self.voltage_limit == np.inf))

    def as_array(self) -> np.ndarray:
        """Rows (Km, R, i_max, V_max), shape (4, n), as the kernels take them."""
        return np.vstack(
            [self.torque_constant, self.resistance, self.current_limit, self.voltage_limit]
        )


@dataclass(frozen=True)
class Visual:
    """One mesh of a robot's looks (a URDF's ``<visual>`` or ``<collision>``), for pictures.

    Attributes:
        body: the body that carries it: 0 the base, k the body of joint k (1-based).
        file: the mesh file (STL, DAE or OBJ), an absolute path.
        placement: (4, 4) the mesh's pose in that body's kernel frame [m], its scale included.
        kind: "visual" or "collision", which the URDF lists it under.
    """

    body: int
    file: str
    placement: np.ndarray
    kind: str


@dataclass(frozen=True)
class SerialChain:
    """A serial arm of revolute and prismatic joints: joint placements and inertial data.

    A chain is written either in standard DH (``dh``), or as joint placements (``joints``,
    what a URDF gives, :mod:`varigain.robots.urdf`); the kernels read placements
    (:mod:`varigain.dynamics.kernels`). Each link's data are given in its link frame
    (``frames``): DH link frame i for a DH chain, the URDF's child link frame for a URDF one.

    Attributes:
        name: registry name.
        dh: (n, 4) rows ``(theta_offset [rad], d [m], a [m], alpha [rad])``, or None for a chain
            given by ``joints``.
        mass: (n,) link masses [kg].
        com: (n, 3) centres of mass in link frames [m].
        link_inertia: (n, 3, 3) inertia tensors about the COM, link-frame axes [kg m^2].
        motor_inertia: (n,) rotor inertia Jm, motor side [kg m^2].
        gear: (n,) gear ratio G = motor speed / joint speed (sign kept) [-].
        viscous: (n,) viscous friction B, motor side [N m s/rad].
        coulomb: (n, 2) Coulomb friction (Tc+, Tc-), motor side, for positive and negative
            motor speed [N m] (Corke's convention: Tc- is negative).
        joint_limits: (n, 2) lower and upper joint limits [rad].
        gravity_vector: (3,) gravitational acceleration in the base frame [m/s^2].
        tool: (3,) end-effector point in the last link frame [m].
        drives: the DC drives, or ``None`` for a robot driven by ideal torque sources.
        ik: closed-form inverse kinematics of the tool point along all of
            :attr:`workspace_axes`, ``ik(chain, x, arm, elbow) -> q``, or ``None``.
        description: one line for listings.
        joints: (n, 3, 4) placements ``[R | p]`` of joint i's frame in body i-1's [m]; the
            joint turns about its frame's z axis, or slides along it (``prismatic``). Derived
            from ``dh`` when that is given.
        frames: (n, 3, 4) each link frame in its body's frame; derived from ``dh``, else the
            identity (the link data are in the body frames).
        joint_names: one name per joint (a URDF's), for messages and listings.
        posture: (n,) a home posture [rad] where numerical IK starts (and a redundant arm's
            null-space posture); None: the middle of the joint limits.
        workspace_axes: the base-frame axes (0 = x, 1 = y, 2 = z) the tool point moves along:
            (0, 1, 2) for a spatial arm, (0, 1) for an arm in the x-y plane. The robot knows no
            task; a task (:mod:`varigain.tasks`) picks its rows among these.
        visuals: the meshes a URDF gives its links (:class:`Visual`), for the 3-D replay;
            () draws the arm as capsules. Not part of the dynamics.
        prismatic: (n,) True for a joint that slides (a URDF's prismatic joint); () for a
            chain of revolute joints. A prismatic joint's position, speed, limits and force
            are in m, m/s and N where a revolute one's are in rad, rad/s and N m.
    """

    name: str
    dh: np.ndarray | None
    mass: np.ndarray
    com: np.ndarray
    link_inertia: np.ndarray
    motor_inertia: np.ndarray
    gear: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    joint_limits: np.ndarray
    gravity_vector: np.ndarray
    tool: np.ndarray
    drives: Drives | None = None
    ik: Callable[..., np.ndarray] | None = field(default=None, compare=False)
    description: str = ""
    # always arrays once built (derived from dh, or the identity for frames)
    joints: np.ndarray = None  # type: ignore[assignment]
    frames: np.ndarray = None  # type: ignore[assignment]
    joint_names: tuple[str, ...] = ()
    posture: np.ndarray | None = None
    workspace_axes: tuple[int, ...] = (0, 1, 2)
    prismatic: tuple[bool, ...] = ()
    visuals: tuple[Visual, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        """Validate shapes and physics (positive masses, SPD inertias) and the workspace axes."""
        given = np.asarray(self.dh if self.dh is not None else self.joints, dtype=object)
        n = given.shape[0] if given.ndim >= 2 else -1
        if n < 1:
            what = (
                "dh must have shape (n, 4)"
                if self.dh is not None
                else "joints must have shape (n, 3, 4)"
            )
            raise ConfigError(f"{what} with n >= 1; got {given.shape}")
        if self.dh is not None:
            dh = _array("dh", self.dh, (n, 4))
            joints, frames = dh_placements(dh)
            # dataclasses.replace passes the derived placements back in: they must agree
            for name, derived in (("joints", joints), ("frames", frames)):
                mine = getattr(self, name)
                if mine is not None and not np.array_equal(np.asarray(mine), derived):
                    raise ConfigError(f"give dh, or joints and frames, not both ({name} "
                                      "differs from the one dh gives)")  # fmt: skip
            object.__setattr__(self, "joints", joints)
            object.__setattr__(self, "frames", frames)
        elif self.frames is None:
            object.__setattr__(self, "frames", np.tile(np.eye(3, 4), (n, 1, 1)))
        for name in ("joints", "frames"):
            arr = _array(name, getattr(self, name), (n, 3, 4))
            rot = arr[:, :, :3]
            if not np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-9) or np.any(
                np.linalg.det(rot) < 0
            ):
                raise ConfigError(f"{name}: each placement's rotation must be orthonormal")
            object.__setattr__(self, name, arr)
        if not self.prismatic:
            object.__setattr__(self, "prismatic", (False,) * n)
        elif len(self.prismatic) != n or (self.dh is not None and any(self.prismatic)):
            raise ConfigError(f"prismatic must flag each of the {n} joints of a chain given "
                              f"by joints (DH rows turn); got {self.prismatic!r}")  # fmt: skip
        else:
            object.__setattr__(self, "prismatic", tuple(bool(p) for p in self.prismatic))
        if not self.joint_names:
            object.__setattr__(self, "joint_names", tuple(f"joint {i + 1}" for i in range(n)))
        elif len(self.joint_names) != n:
            raise ConfigError(f"joint_names must name {n} joints; got {len(self.joint_names)}")
        shapes = {
            "mass": (n,),
            "com": (n, 3),
            "link_inertia": (n, 3, 3),
            "motor_inertia": (n,),
            "gear": (n,),
            "viscous": (n,),
            "coulomb": (n, 2),
            "joint_limits": (n, 2),
            "gravity_vector": (3,),
            "tool": (3,),
        }
        for name, shape in shapes.items():
            object.__setattr__(self, name, _array(name, getattr(self, name), shape))
        if self.dh is not None:
            object.__setattr__(self, "dh", _array("dh", self.dh, (n, 4)))
        if self.posture is not None:
            object.__setattr__(self, "posture", _array("posture", self.posture, (n,)))
        if np.any(self.mass < 0):
            raise ConfigError(f"mass must be >= 0 kg; got {self.mass.tolist()}")
        for k in range(n):
            tensor = self.link_inertia[k]
            if not np.allclose(tensor, tensor.T, atol=1e-12):
                raise ConfigError(f"link_inertia[{k}] must be symmetric; got {tensor.tolist()}")
            if np.linalg.eigvalsh(tensor).min() < -1e-12:
                raise ConfigError(f"link_inertia[{k}] must be positive semi-definite")
        object.__setattr__(self, "workspace_axes",
                           position_axes("workspace_axes", self.workspace_axes))  # fmt: skip
        if np.any(self.joint_limits[:, 0] >= self.joint_limits[:, 1]):
            raise ConfigError(
                f"joint_limits rows must be (lower, upper) with lower < upper; "
                f"got {self.joint_limits.tolist()}"
            )

    # -- derived data handed to the kernels -------------------------------------------------
    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(np.shape(self.joints)[0])

    @property
    def home(self) -> np.ndarray:
        """The posture numerical IK starts from [rad]: :attr:`posture`, else mid-limits."""
        if self.posture is not None:
            return np.array(self.posture)
        return self.joint_limits.mean(axis=1)

    @property
    def armature(self) -> np.ndarray:
        """Reflected rotor inertia ``G^2 Jm`` [kg m^2] added to the diagonal of M."""
        return self.gear**2 * self.motor_inertia

    def kernel_args(self) -> tuple[np.ndarray, ...]:
        """The chain data in the order of :class:`varigain.bundles.ChainData`.

        The link data move from the link frames to the body frames the kernels use; for a
        chain whose link frames are its body frames they are passed as they are, bit for bit.
        """
        frames = np.asarray(self.frames)
        rot, off = frames[:, :, :3], frames[:, :, 3]
        identity = bool(np.array_equal(frames, np.tile(np.eye(3, 4), (self.dof, 1, 1))))
        if identity:
            com, inertia, tool = self.com, self.link_inertia, self.tool
        else:
            com = np.einsum("kab,kb->ka", rot, self.com) + off
            inertia = np.einsum("kab,kbc,kdc->kad", rot, self.link_inertia, rot)
            tool = rot[-1] @ self.tool + off[-1]
        return (
            kernels.kernel_joints(np.asarray(self.joints), self.prismatic),
            self.mass,
            com,
            inertia,
            self.armature,
            self.gravity_vector,
            tool,
        )

    def with_mismatch(
        self,
        payload: float = 0.0,
        payload_offset: object = (0.0, 0.0, 0.0),
        link_mass_scale: object | None = None,
    ) -> SerialChain:
        """This robot with other link masses and a payload: a plant the model does not know.

        Args:
            payload: a point mass [kg] at the tool point plus ``payload_offset``, rigidly
                attached to the last link (its mass, centre of mass and inertia are combined
                with the link's by the parallel-axis theorem).
            payload_offset: (3,) from the tool point, in the last link's frame [m].
            link_mass_scale: (n,) factors on each link's mass and inertia about its centre
                of mass (a link of the same shape and another density); None: all 1.

        With the defaults the data are this robot's, bit for bit.
        """
        n = self.dof
        scale = np.ones(n) if link_mass_scale is None else np.asarray(link_mass_scale, float)
        offset = np.asarray(payload_offset, dtype=float)
        # bounds far beyond any study, which keep the inertia products finite
        if scale.shape != (n,) or not np.all((scale > 0) & (scale <= 1e6)):
            raise ConfigError(f"link_mass_scale must be {n} finite numbers > 0 (at most 1e6); "
                              f"got {np.asarray(link_mass_scale).tolist()}")  # fmt: skip
        if offset.shape != (3,) or not np.all(np.abs(offset) <= 100.0):
            raise ConfigError(f"payload_offset must be 3 finite numbers within 100 m; got "
                              f"{np.asarray(payload_offset).tolist()}")  # fmt: skip
        if not 0 <= payload <= 1e6:
            raise ConfigError(f"payload must be a mass from 0 to 1e6 kg; got {payload!r}")
        mass = self.mass * scale
        com = self.com.copy()
        inertia = self.link_inertia * scale[:, None, None]
        if payload > 0:
            m0, c0 = mass[-1], com[-1]
            r = self.tool + offset
            total = m0 + payload
            c = (m0 * c0 + payload * r) / total

            def shift(mass_: float, d: np.ndarray) -> np.ndarray:
                return mass_ * (float(d @ d) * np.eye(3) - np.outer(d, d))

            inertia[-1] = inertia[-1] + shift(m0, c0 - c) + shift(payload, r - c)
            mass[-1], com[-1] = total, c
        if payload == 0 and np.all(scale == 1):
            return self
        return replace(self, name=f"{self.name} (mismatched)", mass=mass, com=com,
                       link_inertia=inertia)  # fmt: skip

    def same_data(self, other: SerialChain) -> bool:
        """True when ``other`` has this chain's kinematic and dynamic data, bit for bit."""
        pairs = zip(self.kernel_data(), other.kernel_data(), strict=True)  # made once each
        same_axes = self.workspace_axes == other.workspace_axes
        return same_axes and all(np.array_equal(a, b) for a, b in pairs)

    def kernel_data(self) -> ChainData:
        """:meth:`kernel_args` as the loop's bundle, every array a C-contiguous copy.

        Copies, all writable: numba types a read-only array apart, so a robot whose data
        passed through as they are (read-only fields) and one whose data were derived would
        each compile the kernels and the loop of their shape for themselves. Made once per
        robot: its fields are frozen and their arrays read-only. Remade per call it cost
        0.12 ms, 2.9 s of the design's 4 s sampling of 23,416 states.
        """
        made = self.__dict__.get("_kernel_data")
        if made is None:
            made = ChainData(*(np.array(a, order="C") for a in self.kernel_args()))
            object.__setattr__(self, "_kernel_data", made)
        return made

    # -- the public API -------------------------------------------------------------------
    def terms(self, q: object, qd: object | None = None) -> DynamicsTerms:
        """Every kinematic and dynamic term at one state, from one kernel call.

        p, J and Jdot qd are the tool point's, along :attr:`workspace_axes` [m]; a task's
        are :meth:`varigain.tasks.position.PositionTask.terms`.

        Args:
            q: joint positions [rad], shape (n,).
            qd: joint velocities [rad/s], shape (n,); None: at rest.
        """
        return DynamicsTerms(*self.kernel_terms(self.tool_point(), q, qd))

    def kernel_terms(self, rows: TaskData, q: object, qd: object | None = None) -> ModelTerms:
        """The kernel's terms at one state for the coordinate rows ``rows``.

        What :meth:`terms` and a task's terms (:mod:`varigain.tasks`) both read; a pose's
        orientation coordinates are left to the task (p's last rows: 0, see R).

        Args:
            rows: the rows as the kernels read them (:meth:`tool_point`, or a task's data).
            q: joint positions [rad], shape (n,).
            qd: joint velocities [rad/s], shape (n,); None: at rest.
        """
        n, m = self.dof, rows.rows.shape[0]
        qv = self.joint_vector("q", q)
        qdv = np.zeros(n) if qd is None else self.joint_vector("qd", qd)
        out = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                         np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((0, 0)))  # fmt: skip
        kernels.chain_terms(self.kernel_data(), rows, qv, qdv, kernels.workspace(n), out)
        return out

    def tool_point(self) -> TaskData:
        """The kernels' rows of the tool point's position along :attr:`workspace_axes`."""
        return TaskData(POSITION, np.array(self.workspace_axes, dtype=np.int64), np.eye(3))

    def inertia(self, q: object) -> np.ndarray:
        """Joint-space inertia M(q) [kg m^2], shape (n, n), armature included."""
        return self.terms(q).M

    def coriolis(self, q: object, qd: object) -> np.ndarray:
        """Coriolis and centrifugal torque ``C(q, qd) qd`` [N m], shape (n,)."""
        return self.terms(q, qd).c

    def coriolis_matrix(self, q: object, qd: object) -> np.ndarray:
        """Christoffel Coriolis matrix C(q, qd) [N m s/rad], shape (n, n)."""
        qv, qdv = self.joint_vector("q", q), self.joint_vector("qd", qd)
        joints, mass, com, inertia = self.kernel_args()[:4]
        return kernels.coriolis_matrix(joints, mass, com, inertia, qv, qdv)

    def gravity(self, q: object) -> np.ndarray:
        """Gravity holding torque g(q) [N m], shape (n,)."""
        return self.terms(q).g

    def position(self, q: object) -> np.ndarray:
        """The tool point's position along :attr:`workspace_axes` [m]."""
        return self.terms(q).p

    def jacobian(self, q: object) -> np.ndarray:
        """The tool point's Jacobian along :attr:`workspace_axes` [m/rad], (axes, n)."""
        return self.terms(q).J

    def jacobian_dot_qd(self, q: object, qd: object) -> np.ndarray:
        """The tool point's ``Jdot(q, qd) qd`` along :attr:`workspace_axes` [m/s^2]."""
        return self.terms(q, qd).jdqd

    def forward_dynamics(self, q: object, qd: object, tau: object) -> np.ndarray:
        """Joint acceleration [rad/s^2] of the rigid arm under ``tau`` [N m], no friction."""
        t = self.terms(q, qd)
        rhs = self.joint_vector("tau", tau) - t.c - t.g
        return np.linalg.solve(t.M, rhs)

    def reach(self) -> float:
        """Upper bound on the distance from the base origin to the end effector [m].

        For a DH chain (joint 1 at the base origin) the sum of |d| + |a| and the tool's
        offset; for placements, the sum of their offsets and the tool's, and each prismatic
        joint's farthest travel.
        """
        if self.dh is not None:
            return float(np.sum(np.abs(self.dh[:, 1:3]).sum(axis=1)) + np.linalg.norm(self.tool))
        tool = self.kernel_args()[-1]
        offsets = np.linalg.norm(np.asarray(self.joints)[:, :, 3], axis=1)
        travel = np.abs(self.joint_limits[np.array(self.prismatic)]).max(axis=1, initial=0.0)
        return float(offsets.sum() + travel.sum() + np.linalg.norm(tool))

    def joint_vector(self, name: str, value: object) -> np.ndarray:
        """``value`` as an (n,) float array, or a ConfigError that names it and its shape.

        Args:
            name: what it is, for the message ("q", "qd", ...).
            value: the joint values.
        """
        arr = np.asarray(value, dtype=float)
        if arr.shape != (self.dof,):
            raise ConfigError(f"{name} must have shape ({self.dof},); got shape {arr.shape}")
        return arr

    def unreachable(self, x: np.ndarray, why: str) -> UnreachableError:
        """The error for a point outside the workspace, naming the point and the reach."""
        return UnreachableError(
            f"point {rounded(x)} m is out of reach of {self.name}: {why} "
            f"(reach about {self.reach():.4f} m)"
        )


@dataclass(frozen=True)
class DynamicsTerms:
    """Kinematic and dynamic terms at one state (see :func:`kernels.chain_terms`)."""

    M: np.ndarray
    c: np.ndarray
    g: np.ndarray
    p: np.ndarray
    J: np.ndarray
    jdqd: np.ndarray
    R: np.ndarray  # a pose task's tool orientation in its task frame (identity otherwise)
    # a system's actuation map G(q) (varigain.systems); (0, 0) for an arm and where there is none
    G: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
