"""The start and the whole path checked by inverse kinematics before a run."""

from __future__ import annotations

from typing import Any

import numpy as np

from varigain._numerics import rounded
from varigain.errors import ConfigError, UnreachableError
from varigain.robots import SerialChain
from varigain.tasks import PositionTask
from varigain.trajectories import Trajectory

#: The path is checked by IK at least every this many seconds before a run [s], and at least
#: PATH_CHECK_PER_PERIOD times per period of the trajectory's fastest rate.
PATH_CHECK_STEP = 0.02
PATH_CHECK_PER_PERIOD = 50
#: More IK solves than this for the path check is a trajectory too fast to check (or track).
PATH_CHECK_MAX_POINTS = 2_000_000


def start_and_path(
    robot: SerialChain,
    task: PositionTask,
    r: dict[str, Any],
    traj: Trajectory,
    horizon: float,
    start: Any,
) -> np.ndarray:
    """IK of ``task``'s start and path on ``robot``, against limits and singularity.

    The path is sampled densely enough for its own rate (module constants), so that it cannot
    leave the workspace between two checked points unnoticed.
    """
    arm, elbow = r.get("arm", "right"), r.get("elbow", "up")
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]

    previous: list[np.ndarray] = []  # numerical IK follows the path from the last point

    def solve(x: np.ndarray, what: str) -> np.ndarray:
        try:
            seed = previous[-1] if previous else r.get("posture")
            q = task.inverse_kinematics(robot, x, arm, elbow, seed=seed)
        except UnreachableError as exc:
            raise ConfigError(f"{what}: {exc}") from None
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise ConfigError(
                f"{what}: x = {rounded(x)} m needs joint {j + 1} at "
                f"{np.degrees(q[j]):.2f} deg, outside its limits [{np.degrees(lo[j]):.1f}, "
                f"{np.degrees(hi[j]):.1f}] deg ({arm} arm, elbow {elbow})"
            )
        J = task.compute_jacobian(robot, q)
        cond = np.linalg.cond(J, "fro" if J.shape[0] == J.shape[1] else None)
        if cond > 1e4:
            raise ConfigError(
                f"{what}: x = {rounded(x)} m is too close to a singularity "
                f"(condition number of J {cond:.3g} > 1e4)"
            )
        previous[:] = [q]
        return q

    q0 = solve(np.array(start, dtype=float), "robot.start")
    rate = traj.bandwidth()
    step = PATH_CHECK_STEP if rate == 0 else min(
        PATH_CHECK_STEP, 2 * np.pi / rate / PATH_CHECK_PER_PERIOD)  # fmt: skip
    if horizon / step > PATH_CHECK_MAX_POINTS:
        raise ConfigError(
            f"trajectory: checking the path every {step:.3g} s ({PATH_CHECK_PER_PERIOD} points "
            f"per period of its fastest rate, {rate:.6g} rad/s) over {horizon:g} s needs more "
            f"than {PATH_CHECK_MAX_POINTS} points; slow the trajectory or shorten the horizon"
        )
    times = np.arange(0.0, horizon + 1e-12, step)
    positions = traj.sample(times)[0]
    for t, x in zip(times, positions, strict=True):
        solve(x, f"trajectory at t = {t:.2f} s")
    return q0


def start_only(robot: SerialChain, task: PositionTask, r: dict[str, Any],
               start: Any) -> np.ndarray:  # fmt: skip
    """The IK of ``task``'s start on ``robot``, checked against nothing.

    :func:`start_and_path` checks it (limits, singularity) and the path too.
    """
    return task.inverse_kinematics(robot, np.array(start, dtype=float), r.get("arm", "right"),
                                   r.get("elbow", "up"), seed=r.get("posture"))  # fmt: skip
