"""Robots from URDF: any serial chain of revolute and prismatic joints, parsed by Pinocchio.

:func:`load_urdf` reads a URDF with Pinocchio (``pin``, the project's trusted rigid-body
library; only the inertial values are read here first, by :mod:`.urdf_check`) and turns the
chain from its root (or ``base``) to the link ``tip`` into a
:class:`varigain.robots.SerialChain`:

* Joints off that chain (a gripper's fingers) and joints named in ``locked`` are held at a
  fixed value (their neutral value unless ``locked`` gives one). Pinocchio's
  ``buildReducedModel`` folds their bodies into the links that carry them.
* Each remaining joint becomes a placement on its parent body and a turn about (revolute) or
  a slide along (prismatic) the z axis of its frame (:mod:`varigain.dynamics.kernels`): a URDF
  joint moving about or along the unit axis a of its frame is written with a rotation Q that
  takes z to a (``Rz(q) = Q^T Rot(a, q) Q``, ``Tz(q) = Q^T Trans(q a) Q``), so the kernel
  body frame is the URDF child link's frame times Q. The link data stay in the
  URDF's link frames (``SerialChain.frames`` holds Q^T).
* Inertias, position limits, and where the URDF has them armature (as the rotor inertia
  with a gear of 1), viscous damping and Coulomb friction. The tool point is the tip's origin.
* Drives: a URDF has no motor data, only effort limits. The drive model then clips the torque
  at the effort limit and has no voltage limit (:meth:`varigain.robots.Drives.torque_limits`);
  the report says so.

Revolute and prismatic joints are supported (a prismatic joint's position is in m, its
effort limit a force in N); a continuous, floating, planar or spherical joint on the chain is
an error naming it.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import sys
import tempfile
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from varigain.errors import ConfigError
from varigain.robots.chain import Drives, SerialChain, Visual
from varigain.robots.urdf_check import check_inertials


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Catch what C++ code writes to file descriptor 2 (urdfdom's diagnostics), as text.

    The text goes into varigain's own message when the parse fails; it never reaches the
    terminal raw.
    """
    said: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            said.append(sink.read(4000).decode(errors="replace"))


def need_pinocchio() -> Any:
    """The pinocchio module, or a clear message saying what to install."""
    try:
        import pinocchio
    except ImportError:
        raise ConfigError(
            "robots from URDF need Pinocchio: pip install 'varigain[robots]'"
        ) from None
    return pinocchio


def _align_z(axis: np.ndarray) -> np.ndarray:
    """A rotation Q with Q e_z = axis, exact (no rounding) for the coordinate axes."""
    a = axis / np.linalg.norm(axis)
    for k in range(3):
        if abs(abs(a[k]) - 1.0) < 1e-12:
            sign = float(np.sign(a[k]))
            if k == 2:
                return np.diag([1.0, sign, sign])  # the identity, or a half turn about x
            e = np.eye(3)
            first, third = e[:, (k + 1) % 3], sign * e[:, k]
            return np.column_stack([first, np.cross(third, first), third])
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, a)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + float(z @ a))  # Rodrigues; a != -z here


def _frame_id(pin: Any, model: Any, name: str, key: str) -> int:
    if not model.existFrame(name):
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        more = " ..." if len(links) > 12 else ""
        raise ConfigError(f"{key}: the URDF has no link {name!r}; its links are "
                          f"{', '.join(links[:12])}{more}")  # fmt: skip
    return int(model.getFrameId(name))


def load_urdf(
    path: str | Path,
    tip: str,
    base: str | None = None,
    locked: dict[str, float] | None = None,
    name: str | None = None,
    workspace_axes: tuple[int, ...] = (0, 1, 2),
) -> SerialChain:
    """The serial chain of the URDF at ``path`` from ``base`` (default its root) to ``tip``.

    Args:
        path: the URDF file.
        tip: the link whose origin is the tool point.
        base: the link whose frame is the base frame (default the URDF's root); the joints
            between the root and it must be held by ``locked``.
        locked: joint name -> value [rad] for joints held fixed (others off the chain are
            held at their neutral value).
        name: the robot's name (default the URDF's).
        workspace_axes: the base-frame axes the tool point moves along.

    The chain is remembered per file version (path, size, modification time) and arguments:
    a sweep builds its scenario for every point.

    Raises:
        ConfigError: the file is missing or not a URDF Pinocchio reads, a link or joint name
            is unknown, a joint on the chain is neither revolute nor prismatic, or a locked
            value lies outside
            its joint's limits (each message names which).
    """
    file = Path(path)
    try:
        stat = file.stat()
        version: tuple[int, int] = (stat.st_size, stat.st_mtime_ns)
    except OSError:
        version = (-1, -1)  # _load_urdf says what is wrong with it
    held = tuple(sorted((locked or {}).items()))
    return _load_urdf(str(file.resolve()), version, tip, base, held, name, workspace_axes)


@lru_cache(maxsize=16)
def _load_urdf(
    path: str,
    version: tuple[int, int],  # noqa: ARG001 -- part of the cache's key only
    tip: str,
    base: str | None,
    held: tuple[tuple[str, float], ...],
    name: str | None,
    workspace_axes: tuple[int, ...],
) -> SerialChain:
    """:func:`load_urdf`, read from the file once per version and arguments."""
    pin = need_pinocchio()
    file = Path(path)
    if file.is_dir():
        raise ConfigError(f"robot.urdf: {file} is a directory; expected a URDF file")
    if not file.is_file():
        raise ConfigError(f"robot.urdf: {file}: no such file")
    try:
        text = file.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"robot.urdf: cannot read {file}: {exc}") from None
    check_inertials(text, str(file))
    with _captured_stderr() as said:
        try:
            full = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as exc:
            failure: str | None = str(exc)
        else:
            failure = None
    if failure is not None:
        parser = f" (the parser said: {said[0].strip()})" if said and said[0].strip() else ""
        raise ConfigError(f"robot.urdf: {file} is not a URDF Pinocchio can read: "
                          f"{failure}{parser}")  # fmt: skip
    locked = dict(held)
    q_ref = pin.neutral(full)
    for joint, value in locked.items():
        if not full.existJointName(joint):
            raise ConfigError(f"robot.locked: the URDF has no joint {joint!r}; its joints are "
                              f"{', '.join(list(full.names)[1:])}")  # fmt: skip
        jid = full.getJointId(joint)
        if full.nqs[jid] != 1:
            raise ConfigError(f"robot.locked.{joint}: only a one-angle joint can be held here")
        at = full.idx_qs[jid]
        lo, hi = full.lowerPositionLimit[at], full.upperPositionLimit[at]
        if not lo <= value <= hi:
            raise ConfigError(f"robot.locked.{joint}: expected a value within its limits "
                              f"[{lo:.6g}, {hi:.6g}] (rad, or m if it slides); "
                              f"got {value!r}")  # fmt: skip
        q_ref[at] = value
    tip_id = _frame_id(pin, full, tip, "robot.tip")
    chain, j = [], int(full.frames[tip_id].parentJoint)
    while j > 0:
        chain.append(j)
        j = int(full.parents[j])
    chain.reverse()
    first = 0
    if base is not None:
        base_id = _frame_id(pin, full, base, "robot.base")
        jb = int(full.frames[base_id].parentJoint)
        if jb and jb not in chain:
            raise ConfigError(f"robot.base: link {base!r} is not on the chain from the root to "
                              f"{tip!r}")  # fmt: skip
        first = chain.index(jb) + 1 if jb else 0
        loose = [full.names[k] for k in chain[:first] if full.names[k] not in locked]
        if loose:
            free = ", ".join(loose)
            raise ConfigError(f"robot.base: the joints between the URDF's root and {base!r} "
                              f"must be held (robot.locked); {free} are not")  # fmt: skip
    moving = [k for k in chain[first:] if full.names[k] not in locked]
    for k in moving:
        kind = full.joints[k].shortname()
        if full.nvs[k] == 1 and full.nqs[k] != 1:
            raise ConfigError(f"robot.urdf: joint {full.names[k]!r} is continuous (no limits); "
                              "give it limits in the URDF")  # fmt: skip
        if full.nvs[k] != 1 or not (_slides(kind) or _turns(kind)):
            raise ConfigError(f"robot.urdf: joint {full.names[k]!r} ({kind}) is neither "
                              "revolute nor prismatic; only those are supported")  # fmt: skip
    if not moving:
        raise ConfigError(f"robot.tip: no moving joint between the base and {tip!r}")
    lock_ids = [k for k in range(1, full.njoints) if k not in moving]
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    data = model.createData()
    q0 = pin.neutral(model)
    pin.forwardKinematics(model, data, q0)
    pin.updateFramePlacements(model, data)
    n = model.njoints - 1
    if n != len(moving):  # pragma: no cover -- buildReducedModel keeps exactly the others
        raise ConfigError("robot.urdf: the reduced model does not have the chain's joints")
    # the base frame's pose in the reduced model's world (the root's, unless base is given)
    world_base = data.oMf[model.getFrameId(base)] if base is not None else pin.SE3.Identity()
    joints, frames, com, inertia, mass, turns = [], [], [], [], [], []
    prismatic = tuple(_slides(model.joints[k].shortname()) for k in range(1, n + 1))
    previous_q = None  # Q of the parent joint; the base for the first
    for k in range(1, n + 1):
        # the motion subspace (linear; angular): a slide's axis is linear, a turn's angular
        motion = np.asarray(data.joints[k].S).reshape(6, -1)[:, 0]
        axis = motion[:3] if prismatic[k - 1] else motion[3:]
        if np.linalg.norm(axis) < 0.5:  # pragma: no cover -- the joint types were checked
            raise ConfigError(f"robot.urdf: joint {model.names[k]!r} has no axis")
        Q = _align_z(axis)
        place = model.jointPlacements[k]
        if previous_q is None:
            place = world_base.inverse() * place
            left = np.eye(3)
        else:
            left = previous_q.T
        joints.append(np.column_stack([left @ place.rotation @ Q, left @ place.translation]))
        frames.append(np.column_stack([Q.T, np.zeros(3)]))
        body = model.inertias[k]
        mass.append(float(body.mass))
        com.append(np.array(body.lever))
        inertia.append(np.array(body.inertia))
        previous_q = Q
        turns.append(Q)
    tool_frame = model.frames[model.getFrameId(tip)]
    if int(tool_frame.parentJoint) != n:  # pragma: no cover -- the tip ends the chain
        raise ConfigError(f"robot.tip: {tip!r} is not carried by the chain's last joint")
    idx = [model.idx_qs[k] for k in range(1, n + 1)]
    limits = np.column_stack([model.lowerPositionLimit[idx], model.upperPositionLimit[idx]])
    effort = np.asarray(model.effortLimit[idx], dtype=float)
    friction = np.asarray(model.friction[idx], dtype=float)
    g = world_base.rotation.T @ np.asarray(model.gravity.linear)
    robot = SerialChain(
        name=name or str(full.name or file.stem),
        dh=None,
        mass=np.array(mass),
        com=np.array(com),
        link_inertia=np.array(inertia),
        motor_inertia=np.asarray(model.armature[idx], dtype=float),
        gear=np.ones(n),
        viscous=np.asarray(model.damping[idx], dtype=float),
        coulomb=np.column_stack([friction, -friction]),
        joint_limits=limits,
        gravity_vector=g,
        tool=np.array(tool_frame.placement.translation),
        workspace_axes=workspace_axes,
        drives=Drives.torque_limits(effort) if np.all(effort > 0) else None,
        description=f"{file.name}: {n} joints from {base or 'the root'} to {tip}",
        joints=np.array(joints),
        frames=np.array(frames),
        joint_names=tuple(str(model.names[k]) for k in range(1, n + 1)),
        prismatic=prismatic,
        visuals=_visuals(text, file, model, world_base, turns),
    )
    check_inertia_matrix(robot, file)
    return robot


def _mesh_file(uri: str | None, urdf: Path) -> Path | None:
    """The file a URDF's mesh ``filename`` names, or None where it cannot be found.

    ``package://NAME/REST`` is looked for as NAME/REST beside the URDF and in each folder
    above it (a ROS package tree, as example-robot-data ships); a plain path is relative to
    the URDF's folder.
    """
    if not uri:
        return None
    if uri.startswith("package://"):
        name, _, rest = uri[len("package://") :].partition("/")
        for folder in urdf.parents:
            found = folder / name / rest
            if found.is_file():
                return found
        return None
    found = urdf.parent / uri.removeprefix("file://")
    return found if found.is_file() else None


def _visuals(text: str, urdf: Path, model: Any, world_base: Any,
             turns: list[np.ndarray]) -> tuple[Visual, ...]:  # fmt: skip
    """The meshes of the URDF's links, each placed in the kernel frame of its body.

    A link's frame in the reduced model has the joint that carries it (folded links
    included) and its placement there; kernel body k is joint k's frame turned by Q_k
    (:func:`_align_z`), the base is the world moved to ``world_base``. A mesh that cannot be
    found is left out: the arm is then drawn without it.
    """
    import xml.etree.ElementTree as ET

    from scipy.spatial.transform import Rotation

    try:
        root = ET.fromstring(text)
    except ET.ParseError:  # pragma: no cover -- Pinocchio has read it already
        return ()

    def floats(value: str | None, default: str) -> np.ndarray:
        return np.array([float(v) for v in (value or default).split()], dtype=float)

    out = []
    for link in root.iter("link"):
        name = link.get("name")
        if not name or not model.existFrame(name):
            continue
        frame = model.frames[model.getFrameId(name)]
        k = int(frame.parentJoint)
        to_body = world_base.inverse() * frame.placement if k == 0 else frame.placement
        T = to_body.homogeneous
        if k > 0:
            T = np.block([[turns[k - 1].T, np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]]) @ T
        for kind in ("visual", "collision"):
            for element in link.findall(kind):
                mesh = element.find("geometry/mesh")
                file = _mesh_file(mesh.get("filename") if mesh is not None else None, urdf)
                if mesh is None or file is None:
                    continue
                origin = element.find("origin")
                xyz = floats(origin.get("xyz") if origin is not None else None, "0 0 0")
                rpy = floats(origin.get("rpy") if origin is not None else None, "0 0 0")
                local = np.eye(4)
                local[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
                local[:3, 3] = xyz
                scale = np.diag([*floats(mesh.get("scale"), "1 1 1"), 1.0])
                out.append(Visual(k, str(file), T @ local @ scale, kind))
    return tuple(out)


#: States at which a loaded robot's M(q) is checked (seeded: the same states every time).
CHECK_STATES = 16


def check_inertia_matrix(chain: SerialChain, file: Path) -> None:
    """Refuse a robot whose M(q) is not finite, symmetric and positive definite somewhere.

    Checked at :data:`CHECK_STATES` states drawn within the joint limits (the limits of a
    joint without any are taken as +-pi): the law inverts M, and a singular or indefinite one
    (a massless chain end, a non-physical inertia) would fail deep inside a run instead.
    """
    rng = np.random.default_rng(0)
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    for _ in range(CHECK_STATES):
        q = rng.uniform(lo, hi)
        M = chain.inertia(q)
        ok = np.isfinite(M).all() and np.allclose(M, M.T, rtol=1e-9, atol=1e-12)
        if ok:
            try:
                np.linalg.cholesky(M)
            except np.linalg.LinAlgError:
                ok = False
        if not ok:
            raise ConfigError(
                f"robot.urdf: {file} gives an inertia matrix M(q) that is not finite, "
                f"symmetric and positive definite at q = {np.round(q, 4).tolist()} "
                "(rad, or m for a slide): a link's mass or inertia does not make a body the "
                "joints can move (e.g. a last link without mass)"
            )


def _slides(kind: str) -> bool:
    """True for Pinocchio's prismatic joint models (PX, PY, PZ, PrismaticUnaligned)."""
    return kind in ("JointModelPX", "JointModelPY", "JointModelPZ") or "Prismatic" in kind


def _turns(kind: str) -> bool:
    """True for its bounded revolute ones (RX, RY, RZ, RevoluteUnaligned)."""
    return kind in ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def packaged_urdf(robot: str) -> Path:
    """The URDF of ``robot`` ("panda", "ur5") shipped by the example-robot-data package."""
    files = {"panda": "panda_description/urdf/panda.urdf",
             "ur5": "ur_description/urdf/ur5_robot.urdf"}  # fmt: skip
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(
            f"robot {robot!r} comes from the example-robot-data package: "
            "pip install 'varigain[robots]'"
        ) from None
    want = files[robot]
    for f in dist.files or ():
        if str(f).endswith(want):
            return Path(str(dist.locate_file(f)))
    raise ConfigError(f"example-robot-data {dist.version} does not ship {want}")
