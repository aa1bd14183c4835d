"""The 3-D replay of runs: one self-contained MeshCat page (three.js inline, no network).

MeshCat (:mod:`meshcat`, the viewer of Pinocchio and Drake) draws a scene tree that commands
build: objects, transforms and animation clips. Its viewer ships as one script, so a page that
inlines the script and the scene's commands replays the run from a file, with MeshCat's own
controls: the scene tree (each law's arm can be hidden), and the animation's play, pause,
time slider and speed (``timeScale``). No MeshCat server is started: the commands are packed
here as the server would pack them.

The scene, in the base frame [m]:

* each law's arm, in the law's colour: a body per joint, animated with its pose, carrying
  the URDF's meshes where the robot has them (:func:`meshes`), else capsules from its joint
  origin to the next one's (and to the tool point);
* the tool frame (red, green, blue axes) and an arrow of the contact force the tool exerts,
  :data:`ARROW_M_PER_N` long per newton;
* the desired path (black) and each law's actual tool path;
* the plane, where the scenario has contact.

A panel on top shows, at the replay's time, each law's tool error, force and gains.
"""

from __future__ import annotations

import base64
import html
import json
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from varigain.errors import ConfigError
from varigain.output.pictures import body_poses, plane_frame, task_points, tool_points
from varigain.plant import PlaneContact
from varigain.robots import SerialChain
from varigain.robots.chain import Visual
from varigain.sim.result import Result

#: Frames per second of the replay's clips (of simulated time) [1/s].
FPS = 30
#: Each law's arm colour (matplotlib's tab10, as the report's figures) as 0xRRGGBB.
ARM_COLOURS = (0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2, 0x7F7F7F)
#: The force arrow's length per newton [m/N] and its radius [m].
ARROW_M_PER_N = 0.01
ARROW_RADIUS = 0.004
#: The capsules' radius as a fraction of the arm's reach [-], and the most points of a path.
LINK_RADIUS = 0.025
MOST_PATH_POINTS = 2000
#: The most bytes of mesh files one law's arm embeds [bytes]: a URDF's visual meshes where they
#: fit, else its collision meshes (example-robot-data's Panda: 11 MB visual, 136 kB
#: collision), else capsules.
MESH_BUDGET = 3_000_000
#: The mesh formats MeshCat's viewer reads.
MESH_FORMATS = (".stl", ".dae", ".obj")


def need_meshcat() -> Any:
    """The meshcat package, or a ConfigError that says how to install it."""
    try:
        with warnings.catch_warnings():
            # meshcat's package imports its (unused here) server, which imports pyzmq's
            # deprecated zmq.eventloop.ioloop: a warning of theirs, not of the user's run
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.commands
            import meshcat.geometry
    except ImportError:
        raise ConfigError(
            "the 3-D replay needs meshcat; install it with: pip install 'varigain[view]'"
        ) from None
    return meshcat


def available() -> bool:
    """True when meshcat is installed (the replay is an extra)."""
    try:
        need_meshcat()
    except ConfigError:
        return False
    return True


def meshes(robot: SerialChain) -> tuple[Visual, ...]:
    """The meshes the replay draws the arm with: () for capsules (see :data:`MESH_BUDGET`)."""
    for kind in ("visual", "collision"):
        chosen = [v for v in robot.visuals
                  if v.kind == kind and Path(v.file).suffix.lower() in MESH_FORMATS]  # fmt: skip
        if chosen and sum(Path(v.file).stat().st_size for v in chosen) <= MESH_BUDGET:
            return tuple(chosen)
    return ()


def _mesh(file: str) -> Any:
    """A mesh file as MeshCat geometry, typed as its viewer asks: ``_meshfile_geometry``.

    The Python package's own lowering writes the deprecated ``_meshfile``, which the viewer
    warns of in the browser's console.
    """
    from meshcat.geometry import MeshGeometry, StlMeshGeometry

    suffix = Path(file).suffix.lower()
    if suffix == ".stl":
        mesh = StlMeshGeometry.from_file(file)
    else:
        mesh = MeshGeometry(Path(file).read_text(encoding="utf-8", errors="replace"), suffix[1:])

    class Typed(MeshGeometry):
        def lower(self, object_data: Any) -> dict[str, Any]:
            return {**super().lower(object_data), "type": "_meshfile_geometry"}

    typed = Typed(mesh.contents, mesh.mesh_format)
    typed.uuid = mesh.uuid
    return typed


def _rotations(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (k, 3, 3) of three.js's (x, y, z, w) quaternions (k, 4)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


def _quaternions(R: np.ndarray) -> np.ndarray:
    """three.js's (x, y, z, w) of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(*R.shape[:-2], 4)


def _matrix(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


@dataclass(frozen=True)
class Scene:
    """What the replay draws: the robot, the runs by law, and the plane (or None).

    ``axes``: the task's position axes (:attr:`varigain.tasks.PositionTask.axes`), whose
    coordinates the paths, the forces and the plane's normal are given in; None: all the
    axes the robot's tool point moves along.
    """

    robot: SerialChain
    runs: dict[str, Result]
    contact: PlaneContact | None
    title: str
    axes: tuple[int, ...] | None = None

    @property
    def position_axes(self) -> tuple[int, ...]:
        """:attr:`axes`, or the robot's workspace axes where they are None."""
        return self.robot.workspace_axes if self.axes is None else self.axes


class _Commands:
    """MeshCat commands in the order the viewer must run them, packed as its server packs."""

    def __init__(self) -> None:
        self.mc = need_meshcat()
        self.packed: list[bytes] = []
        try:  # msgpack's C packer where it is installed (Dask's): an animation is 10x faster
            import msgpack

            self.pack: Callable[[Any], bytes] = partial(msgpack.packb, default=_ext)
        except ImportError:
            import umsgpack

            self.pack = umsgpack.packb

    def send(self, command: Any) -> None:
        self.packed.append(self.pack(command.lower()))

    def path(self, *parts: str) -> Any:
        from meshcat.path import Path as McPath

        return McPath(("varigain", *parts))

    def camera(self, centre: np.ndarray, half: float) -> None:
        """Aim MeshCat's camera at ``centre`` from a distance that frames ``half`` [m].

        MeshCat orbits about the origin of ``/Cameras/default``; its camera sits in that
        node's ``rotated`` child, whose y axis is the base frame's z.
        """
        from meshcat.commands import SetProperty, SetTransform
        from meshcat.path import Path as McPath

        self.send(SetTransform(_matrix(np.eye(3), centre), McPath(("Cameras", "default"))))
        eye = [2.4 * half, 1.5 * half, 2.4 * half]  # x, up, -y of the base frame
        self.send(SetProperty("position", eye,
                              McPath(("Cameras", "default", "rotated", "<object>"))))  # fmt: skip

    def object(self, where: Sequence[str], geometry: Any, material: Any = None) -> None:
        self.send(self.mc.commands.SetObject(geometry, material, self.path(*where)))

    def place(self, where: Sequence[str], T: np.ndarray) -> None:
        self.send(self.mc.commands.SetTransform(T, self.path(*where)))


def _ext(obj: Any) -> Any:
    """MeshCat's typed arrays (umsgpack's Ext) as msgpack's ExtType: the same bytes."""
    import msgpack
    import umsgpack

    if isinstance(obj, umsgpack.Ext):
        return msgpack.ExtType(obj.type, obj.data)
    raise TypeError(f"cannot pack {type(obj).__name__}")


def _material(colour: int, opacity: float = 1.0) -> Any:
    from meshcat.geometry import MeshLambertMaterial

    return MeshLambertMaterial(color=colour, opacity=opacity)


def _line(points: np.ndarray, colour: int) -> Any:
    from meshcat.geometry import Line, LineBasicMaterial, PointsGeometry

    step = max(1, int(np.ceil(points.shape[0] / MOST_PATH_POINTS)))
    pts = np.ascontiguousarray(points[::step].T, dtype=np.float32)
    return Line(PointsGeometry(pts), LineBasicMaterial(color=colour))


def _clip(tracks: dict[str, tuple[str, np.ndarray]]) -> Any:
    """An animation clip at FPS of tracks {property: (three.js type, values per frame)}."""
    from meshcat.animation import AnimationClip, AnimationTrack

    clip = AnimationClip(fps=FPS)
    for prop, (jstype, values) in tracks.items():
        frames = list(range(len(values)))
        clip.tracks[prop] = AnimationTrack(prop, jstype, frames, np.asarray(values).tolist())
    return clip


def _y_onto(d: np.ndarray) -> np.ndarray:
    """three.js quaternions (k, 4) turning the y axis onto the unit vectors ``d`` (k, 3).

    The shortest turn: about y x d, q = (y x d, 1 + y . d) normalised; half a turn about x
    for d = -y.
    """
    q = np.column_stack([d[:, 2], np.zeros(len(d)), -d[:, 0], 1.0 + d[:, 1]])
    flip = q[:, 3] < 1e-12
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1)[:, None]


def _frames(t: np.ndarray) -> np.ndarray:
    """The samples shown at FPS frames per second of simulated time."""
    times = np.arange(0.0, t[-1] + 0.5 / FPS, 1.0 / FPS)
    return np.minimum(np.searchsorted(t, times - 1e-12), len(t) - 1)


def _arm(cmd: _Commands, scene: Scene, law: str, colour: int,
         clips: dict[Any, Any]) -> np.ndarray:  # fmt: skip
    """One law's arm, tool frame, force arrow and path; its clips join ``clips``.

    Returns the joint origins at about 50 samples of the run (k, 3) [m], for the scene's
    bounds.
    """
    from meshcat.geometry import Cylinder, Sphere, triad

    robot, res = scene.robot, scene.runs[law]
    poses = body_poses(robot, res.q)
    tool = tool_points(robot, poses)
    placements = np.asarray(robot.joints)
    radius = LINK_RADIUS * max(robot.reach(), 0.1)
    picks = _frames(res.t)
    quats = _quaternions(poses[picks, :, :3, :3])
    n = robot.dof
    looks = meshes(robot)
    for j, v in enumerate(looks):
        where = (law, "base" if v.body == 0 else f"body{v.body}", f"mesh{j}")
        cmd.object(where, _mesh(v.file), _material(colour))
        cmd.place(where, v.placement)
    for i in range(n):
        clips[cmd.path(law, f"body{i + 1}")] = _clip(
            {"position": ("vector3", poses[picks, i, :3, 3]),
             "quaternion": ("quaternion", quats[:, i])})  # fmt: skip
        if looks:  # the URDF's meshes, placed above
            continue
        cmd.object((law, f"body{i + 1}", "joint"), Sphere(1.3 * radius), _material(colour))
        # body i carries the segment to joint i+1's origin (fixed in it), the last to the tool
        end = placements[i + 1][:, 3] if i + 1 < n else robot.kernel_args()[6]
        length = float(np.linalg.norm(end))
        if length > 1e-6:
            cmd.object((law, f"body{i + 1}", "link"), Cylinder(length, radius), _material(colour))
            turn = _rotations(_y_onto((end / length)[None, :]))[0]
            cmd.place((law, f"body{i + 1}", "link"), _matrix(turn, end / 2))
    cmd.object((law, "tool frame"), triad(0.12 * max(robot.reach(), 0.1)))
    cmd.object((law, "force"), Cylinder(1.0, ARROW_RADIUS), _material(0xD62728))
    force = task_points(scene.position_axes, res.force, np.zeros(3))[picks]
    size = np.linalg.norm(force, axis=1)
    pressing = size > 1e-9
    d = np.where(pressing[:, None], force / np.where(pressing, size, 1.0)[:, None], [0, 0, -1.0])
    length = np.maximum(ARROW_M_PER_N * size, 1e-6)
    tool_clip = _clip({"position": ("vector3", tool[picks]),
                       "quaternion": ("quaternion", quats[:, -1])})  # fmt: skip
    stretch = np.column_stack([np.ones_like(length), length, np.ones_like(length)])
    force_clip = _clip({"position": ("vector3", tool[picks] + d * length[:, None] / 2),
                        "quaternion": ("quaternion", _y_onto(d)),
                        "scale": ("vector3", stretch)})  # fmt: skip
    clips[cmd.path(law, "tool frame")] = tool_clip
    clips[cmd.path(law, "force")] = force_clip
    cmd.object((law, "path"), _line(tool, colour))
    return poses[:: max(1, len(res.t) // 50), :, :3, 3].reshape(-1, 3)


def _plane(cmd: _Commands, scene: Scene, centre: np.ndarray, half: float) -> None:
    from meshcat.geometry import Box

    assert scene.contact is not None
    p0, u, v, n = plane_frame(scene.contact, scene.position_axes, centre)
    cmd.object(("plane",), Box([1.6 * half, 1.6 * half, 0.002]), _material(0x888888, 0.35))
    R = np.column_stack([u, v, n])  # the thin box's z along the normal
    cmd.place(("plane",), _matrix(R, p0 - 0.001 * n))


def commands(scene: Scene) -> list[bytes]:
    """The packed MeshCat commands that draw and animate ``scene``."""
    from meshcat.animation import Animation
    from meshcat.commands import SetAnimation

    if not scene.runs:
        raise ConfigError("the replay needs at least one run; got none")
    cmd = _Commands()
    clips: dict[Any, Any] = {}
    first = next(iter(scene.runs.values()))
    start_tool = tool_points(scene.robot, body_poses(scene.robot, first.q[:1]))[0]
    cmd.object(("desired path",), _line(task_points(scene.position_axes, first.x_des, start_tool),
                                        0x000000))  # fmt: skip
    pts = [np.zeros((1, 3)), start_tool[None, :]]
    for law, colour in zip(scene.runs, _colours(len(scene.runs)), strict=True):
        pts.append(_arm(cmd, scene, law, colour, clips))
    allp = np.vstack(pts)
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.55 * float(np.max(allp.max(axis=0) - allp.min(axis=0))) + 0.05
    if scene.contact is not None and scene.contact.enabled:
        _plane(cmd, scene, centre, half)
    cmd.camera(centre, half)
    cmd.send(SetAnimation(Animation(clips, default_framerate=FPS), play=False))
    return cmd.packed


def _colours(k: int) -> list[int]:
    return [ARM_COLOURS[i % len(ARM_COLOURS)] for i in range(k)]


def _readout(scene: Scene) -> dict[str, Any]:
    """What the panel shows, sampled at the clips' frames: error, force, k_p of each law."""
    out: dict[str, Any] = {"fps": FPS, "laws": {}}
    for law, colour in zip(scene.runs, _colours(len(scene.runs)), strict=True):
        r = scene.runs[law]
        k = _frames(r.t)
        out["laws"][law] = {
            "colour": f"#{colour:06x}",
            "t": np.round(r.t[k], 4).tolist(),
            "error_mm": np.round(1e3 * np.linalg.norm(r.error[k], axis=1), 4).tolist(),
            "force_N": np.round(np.linalg.norm(r.force[k], axis=1), 3).tolist(),
            "kp": np.round(r.kp[k], 2).tolist(),
        }
    return out


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{title}</title><link rel="icon" href="data:,">
<style>
body {{ margin: 0; font: 13px/1.4 system-ui, sans-serif; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#varigain-panel {{ position: fixed; left: 8px; top: 8px; background: rgba(255,255,255,0.88);
  padding: 6px 10px; border-radius: 4px; pointer-events: none; }}
#varigain-panel td {{ padding: 0 6px; text-align: right; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="varigain-panel"><b>{title}</b><div id="varigain-time">t = 0.000 s</div>
<table id="varigain-laws"></table>
<div style="max-width: 26em">Open Controls (top right): Animations has play, pause, the
time slider and the speed (timeScale); Scene hides a law's arm.</div></div>
<script>{viewer}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var VARIGAIN_COMMANDS = {commands};
for (const c of VARIGAIN_COMMANDS) {{
  viewer.handle_command_bytearray(Uint8Array.from(atob(c), ch => ch.charCodeAt(0)));
}}
// the clips act only once played: start them, hold the clock, show t = 0
viewer.animator.play();
viewer.animator.pause();
viewer.animator.seek(0);
var VARIGAIN = {readout};
var only = new URLSearchParams(window.location.search).get("controller");
if (only !== null) {{
  for (const law of Object.keys(VARIGAIN.laws)) {{
    if (law !== only) viewer.scene_tree.find(["varigain", law]).set_property("visible", false);
  }}
}}
function varigainPanel() {{
  const time = viewer.animator.time;
  document.getElementById("varigain-time").textContent = "t = " + time.toFixed(3) + " s";
  let rows = "<tr><td></td><td>|error| [mm]</td><td>|force| [N]</td><td>k_p [1/s²]</td></tr>";
  for (const [law, d] of Object.entries(VARIGAIN.laws)) {{
    if (only !== null && law !== only) continue;
    const k = Math.min(Math.round(time * VARIGAIN.fps), d.t.length - 1);
    rows += "<tr><td style='color:" + d.colour + "'>" + law + "</td><td>" +
      d.error_mm[k].toFixed(3) + "</td><td>" + d.force_N[k].toFixed(2) + "</td><td>" +
      d.kp[k].map(v => v.toFixed(1)).join(", ") + "</td></tr>";
  }}
  document.getElementById("varigain-laws").innerHTML = rows;
  requestAnimationFrame(varigainPanel);
}}
varigainPanel();
</script>
</body></html>
"""


def page(scene: Scene) -> str:
    """The replay of ``scene`` as one HTML page that opens from disk, with no network.

    Args:
        scene: the robot, the runs by law and the plane.
    """
    mc = need_meshcat()
    # the viewer's one script, as MeshCat's own server serves it (its viewer/dist)
    viewer = (
        Path(mc.__file__)
        .parent.joinpath("viewer", "dist", "main.min.js")
        .read_text(encoding="utf-8")
    )
    packed = [base64.b64encode(b).decode("ascii") for b in commands(scene)]
    # a "</script>" inside the inlined viewer or data would end the script element early
    safe = viewer.replace("</script", "<\\/script")
    return _PAGE.format(
        title=html.escape(scene.title),
        viewer=safe,
        commands=json.dumps(packed),
        readout=json.dumps(_readout(scene)).replace("</", "<\\/"),
    )
