"""The report's figures, drawn by forked worker processes on Linux (one per core).

Workers ignore SIGINT and die quietly on SIGTERM and SIGHUP: the parent handles an interrupt
(it ends the pool and removes its temporary folder), so no worker prints a traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from varigain.app.background import quiet_child
from varigain.control.gains import SATURATING
from varigain.scenario import Experiment
from varigain.sim.result import Result
from varigain.tasks.error import POSE

# figure jobs of the current run; forked workers inherit them instead of unpickling results
_FIGURE_JOBS: list[tuple[str, Callable[[], Any]]] = []


def _render(index: int) -> None:
    from varigain.output import plots

    path, make = _FIGURE_JOBS[index]
    fig = make()
    if fig is not None:  # an animation writes its own file
        plots.save(fig, path)


def draw(
    exp: Experiment,
    results: dict[str, Result],
    sweep: dict[str, Any],
    folder: Path,
    animate: bool = False,
) -> dict[str, str]:
    """Draw every figure into ``folder``; returns {figure key: file name}.

    ``animate``: also an animation of the runs, ``animation.gif`` (:func:`pictures.animate`).
    """
    import multiprocessing

    from varigain.output import pictures, plots

    drives = exp.plant.robot.drives
    assert drives is not None
    figs: dict[str, str] = {}
    jobs: list[tuple[str, Callable[[], Any]]] = []

    def keep(key: str, filename: str, make: Callable[[], Any]) -> None:
        jobs.append((str(folder / filename), make))
        figs[key] = filename

    labels = exp.task.labels
    what = "Pose" if exp.task.kind == POSE else "Position"
    for name, res in results.items():
        c = next(c for c in exp.controllers if c.name == name)
        label = c.gains.label
        keep(f"errors/{name}", f"errors_{name}.png", partial(
            plots.errors_figure, res, f"{what} errors, {label}", exp.steady_start,
            labels))  # fmt: skip
        if drives.torque_only:  # a URDF's effort limits: the torques are what is limited
            effort = drives.current_limit * drives.torque_constant * np.abs(exp.robot.gear)
            units = ["f [N]" if p else "τ [N m]" for p in exp.robot.prismatic]
            efforts = "torques and forces" if any(exp.robot.prismatic) else "torques"
            keep(f"torques/{name}", f"torques_{name}.png", partial(
                plots.joint_figure, res, "tau", effort, units,
                f"Joint {efforts}, {label}"))  # fmt: skip
        else:
            keep(f"voltages/{name}", f"voltages_{name}.png", partial(
                plots.joint_figure, res, "voltage", drives.voltage_limit, "V [V]",
                f"Armature voltages, {label}"))  # fmt: skip
            keep(f"currents/{name}", f"currents_{name}.png", partial(
                plots.joint_figure, res, "current", drives.current_limit, "i [A]",
                f"Armature currents, {label}"))  # fmt: skip
        if c.gains.kind == SATURATING:
            keep(f"kp/{name}", f"kp_{name}.png", partial(
                plots.gains_figure, res, list(c.gains.kp),
                f"Proportional gains K_p, {label}", labels))  # fmt: skip
        if c.room is not None:
            keep(f"room/{name}", f"room_{name}.png", partial(
                plots.room_figure, res, f"The drives' room and the feedback bound, {label}",
                labels))  # fmt: skip
    listed = list(results.values())
    keep("path", "path_xy.png",
         partial(plots.path_figure, listed, "End-effector path in the x-y plane"))  # fmt: skip
    env = exp.plant.contact
    normal = env.normal if env.enabled else None
    target = max(float(-np.asarray(c.impedance.force_target, float) @ env.normal)
                 for c in exp.controllers) if env.enabled else 0.0  # fmt: skip
    keep("force", "contact_force.png", partial(plots.force_figure, listed, "Contact force",
                                               target, exp.steady_start, normal))  # fmt: skip
    keep("arm", "arm.png", partial(pictures.arm_figure, exp.robot, exp.task.axes, listed, env,
                                   f"The arm, {exp.robot.name}"))  # fmt: skip
    if animate:

        def animation() -> None:
            pictures.animate(exp.robot, exp.task.axes, listed, env, folder / "animation.gif")

        keep("animation", "animation.gif", animation)
    if sweep:
        keep("sweep", "coulomb_sweep.png", partial(
            plots.sweep_figure, sweep["coulomb_scales"], sweep["controllers"],
            "Coulomb friction sweep"))  # fmt: skip
    _FIGURE_JOBS[:] = jobs
    plots.preload()  # once, before forking: each worker would otherwise import matplotlib
    try:
        count = min(os.cpu_count() or 1, len(jobs))
        # fork shares the results with the workers for free; only Linux forks safely here
        if count > 1 and sys.platform.startswith("linux"):
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(count, initializer=quiet_child) as pool:
                pool.map(_render, range(len(jobs)))
        else:
            for i in range(len(jobs)):
                _render(i)
    finally:
        _FIGURE_JOBS.clear()
    return figs
