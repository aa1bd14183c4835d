"""Pictures of the arm: a 3-D stick figure at three instants, and an animation of a run.

The paper's Fig. 2 shows the robot and the plane. Here the arm is drawn from the chain's own
kinematics (:func:`varigain.dynamics.kernels.frames`): links as segments between the joint
origins, the tool point with its frame (the last body's axes), the plane where the scenario
has one, and the desired path, with equal scales on the three axes so that nothing is
distorted. The animation (``--animate``) draws the same scene over the run.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from varigain.dynamics import kernels
from varigain.output.plots import COLOURS, animation_classes, pyplot
from varigain.robots import SerialChain
from varigain.sim.result import Result

if TYPE_CHECKING:
    from varigain.plant import PlaneContact

#: Length of the tool frame's axes, as a fraction of the scene's size.
TRIAD = 0.08
#: The animation: frames per second, its duration [s] at most, and its size [inches, dpi].
FPS = 15
MAX_SECONDS = 8.0
ANIMATION_SIZE, ANIMATION_DPI = (5.0, 4.4), 72


def body_poses(robot: SerialChain, q: np.ndarray) -> np.ndarray:
    """Each body's pose along a run, (samples, n, 4, 4), from the kernels' own kinematics."""
    joints = robot.kernel_args()[0]
    n = robot.dof
    out = np.zeros((q.shape[0], n, 4, 4))
    out[:, :, 3, 3] = 1.0
    R, o = np.zeros((n, 3, 3)), np.zeros((n, 3))
    for k in range(q.shape[0]):
        kernels.frames(joints, np.ascontiguousarray(q[k], dtype=float), R, o)
        out[k, :, :3, :3] = R
        out[k, :, :3, 3] = o
    return out


def tool_points(robot: SerialChain, poses: np.ndarray) -> np.ndarray:
    """The tool point along a run (samples, 3) [m], from the last body's poses."""
    tool = robot.kernel_args()[6]
    return poses[:, -1, :3, :3] @ tool + poses[:, -1, :3, 3]


def skeleton(robot: SerialChain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The arm at ``q``: base, joint origins and tool (n + 2, 3) [m]; the last body's axes.

    The second value is the last body's rotation (3, 3) in the base frame.
    """
    poses = body_poses(robot, np.asarray(q, dtype=float)[None, :])
    tip = tool_points(robot, poses)[0]
    return np.vstack([np.zeros(3), poses[0, :, :3, 3], tip]), poses[0, -1, :3, :3]


def task_points(axes: tuple[int, ...], rows: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """Task coordinates (k, m) as base-frame points (k, 3), other axes from ``fill``.

    ``axes``: the task's position axes (:attr:`varigain.tasks.PositionTask.axes`), the first
    rows; a pose's orientation rows are left out.
    """
    out = np.repeat(fill[None, :], rows.shape[0], axis=0)
    out[:, list(axes)] = rows[:, : len(axes)]
    return out


def _scene(robot: SerialChain, results: Sequence[Result]) -> tuple[np.ndarray, float]:
    """The centre and half-size [m] of a cube holding every arm, path and base."""
    pts = [np.zeros((1, 3))]
    for r in results:
        for k in np.linspace(0, len(r.t) - 1, 25).astype(int):
            pts.append(skeleton(robot, r.q[k])[0])
    allp = np.vstack(pts)
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.55 * float(np.max(allp.max(axis=0) - allp.min(axis=0))) + 1e-3
    return centre, half


#: A plane's frame in the base frame: (p0, u, v, n) [m].
Frame = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def plane_frame(contact: PlaneContact, axes: tuple[int, ...], centre: np.ndarray) -> Frame:
    """The plane n . x = h in the base frame, as (p0, u, v, n).

    p0 is its point nearest ``centre``, u and v two unit axes in it, n its unit normal
    (u, v, n right-handed); ``axes``: the task's position axes, whose coordinates the
    contact's normal is given in.
    """
    n = task_points(axes, np.asarray(contact.normal)[None, :], np.zeros(3))[0]
    n /= np.linalg.norm(n)
    p0 = centre - (centre @ n - contact.height) * n
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return p0, u, np.cross(n, u), n


def _plane(ax: Any, contact: PlaneContact, axes: tuple[int, ...], centre: np.ndarray,
           half: float) -> None:  # fmt: skip
    """The plane n . x = h as a translucent square around the scene's centre."""
    p0, u, v, _ = plane_frame(contact, axes, centre)
    s = np.linspace(-0.8 * half, 0.8 * half, 2)
    a, b = np.meshgrid(s, s)
    xyz = p0[:, None, None] + u[:, None, None] * a + v[:, None, None] * b
    ax.plot_surface(*xyz, color="tab:gray", alpha=0.18, linewidth=0)


def _draw_arm(ax: Any, robot: SerialChain, q: np.ndarray, colour: str, label: str | None,
              size: float) -> list[Any]:  # fmt: skip
    pts, R = skeleton(robot, q)
    artists = ax.plot(*pts.T, "-o", color=colour, lw=2.2, ms=3.5, label=label)
    for axis, c in zip(R.T, ("r", "g", "b"), strict=True):
        seg = np.vstack([pts[-1], pts[-1] + TRIAD * size * axis])
        artists += ax.plot(*seg.T, color=c, lw=1.2)
    return artists


def _axes(ax: Any, centre: np.ndarray, half: float) -> None:
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.set_zlabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=7)


def arm_figure(robot: SerialChain, axes: tuple[int, ...], results: Sequence[Result],
               contact: PlaneContact, title: str) -> Any:  # fmt: skip
    """The arm of every run at its start, mid-run and end, with the plane and the path.

    ``axes``: the task's position axes (the path's coordinates).
    """
    plt = pyplot()
    fig = plt.figure(figsize=(13.5, 4.8))
    centre, half = _scene(robot, results)
    first = results[0]
    path = task_points(axes, first.x_des, skeleton(robot, first.q[0])[0][-1])
    for i, (frac, word) in enumerate(((0.0, "start"), (0.5, "mid-run"), (1.0, "end"))):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        if contact.enabled:
            _plane(ax, contact, axes, centre, half)
        ax.plot(*path.T, "k--", lw=0.8, label="desired path")
        for r, colour in zip(results, COLOURS, strict=False):
            k = int(round(frac * (len(r.t) - 1)))
            _draw_arm(ax, robot, r.q[k], colour, r.controller, 2 * half)
        _axes(ax, centre, half)
        ax.set_title(f"{word}, t = {first.t[int(round(frac * (len(first.t) - 1)))]:.1f} s",
                     fontsize=10)  # fmt: skip
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.subplots_adjust(left=0.0, right=0.97, top=0.9, bottom=0.02, wspace=0.05)
    return fig


def animate(robot: SerialChain, axes: tuple[int, ...], results: Sequence[Result],
            contact: PlaneContact, path: Path) -> Path:  # fmt: skip
    """A GIF of the runs, every arm in its colour (matplotlib's Pillow writer).

    ``axes``: the task's position axes (the path's coordinates).

    At most :data:`MAX_SECONDS` long: the runs are sampled at :data:`FPS` frames per second.
    """
    FuncAnimation, PillowWriter = animation_classes()
    plt = pyplot()
    fig = plt.figure(figsize=ANIMATION_SIZE)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    centre, half = _scene(robot, results)
    first = results[0]
    fill = skeleton(robot, first.q[0])[0][-1]
    if contact.enabled:
        _plane(ax, contact, axes, centre, half)
    ax.plot(*task_points(axes, first.x_des, fill).T, "k--", lw=0.8, label="desired path")
    _axes(ax, centre, half)
    frames = max(int(min(MAX_SECONDS, max(first.duration, 1e-9)) * FPS), 2)
    times = np.linspace(0.0, first.t[-1], frames)
    drawn: list[Any] = []

    def draw(t: float) -> list[Any]:
        for a in drawn:
            a.remove()
        drawn.clear()
        for r, colour in zip(results, COLOURS, strict=False):
            k = min(int(np.searchsorted(r.t, t)), len(r.t) - 1)
            drawn.extend(_draw_arm(ax, robot, r.q[k], colour, r.controller, 2 * half))
        ax.set_title(f"t = {t:.2f} s", fontsize=9)
        return drawn

    draw(0.0)
    ax.legend(fontsize=7, loc="upper left")
    anim = FuncAnimation(fig, draw, frames=times, blit=False)
    anim.save(str(path), writer=PillowWriter(fps=FPS), dpi=ANIMATION_DPI)
    plt.close(fig)
    return path
