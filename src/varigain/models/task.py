"""What the controller tracks: a task's coordinates, its error and its Jacobian.

A task maps the joint state to the m task coordinates x the law of eq. (6) works on, and says
how a target and a measured x differ (the error e = x_o - x) and how x moves with the joints
(the Jacobian J, xd = J qd), as mink's ``Task.compute_error`` and ``compute_jacobian``. The
compiled kernels read a task as :class:`varigain.bundles.TaskData`, a kind code and its rows;
:func:`task_error` is the one place they form e, so a task kind whose error is not a
difference (an orientation's rotation vector) changes that function and nothing around it.

Today's kind is :class:`PositionTask`: the tool point's position along any subset of the base
frame's x, y, z [m], with m at most the joint count (fewer: a redundant arm, see
:mod:`varigain.control.law`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numba import njit

from varigain.bundles import TaskData
from varigain.errors import ConfigError

if TYPE_CHECKING:
    from varigain.models.chain import SerialChain

#: Task kind codes for the kernels.
POSITION = 0
#: Names of the base-frame coordinates a position task can take.
AXES = ("x", "y", "z")


@njit(cache=True, inline="always")
def task_error(kind, target, x, out):  # noqa: ARG001 -- one kind today; the code dispatches
    """The error e = target - x of the task's coordinates (for a position, a difference) [m]."""
    for r in range(x.shape[0]):
        out[r] = target[r] - x[r]


@dataclass(frozen=True)
class PositionTask:
    """The tool point's position along ``axes`` of the base frame (0 = x, 1 = y, 2 = z) [m]."""

    axes: tuple[int, ...] = (0, 1, 2)
    kind: ClassVar[int] = POSITION
    name: ClassVar[str] = "position"

    def __post_init__(self) -> None:
        """Check the axes: 1 to 3 distinct values among 0, 1, 2."""
        try:
            axes = tuple(int(a) for a in self.axes)
        except (TypeError, ValueError):
            raise ConfigError(f"task axes must be integers 0, 1, 2; got {self.axes!r}") from None
        if not 1 <= len(axes) <= 3 or len(set(axes)) != len(axes) or not set(axes) <= {0, 1, 2}:
            raise ConfigError(
                f"task axes must be 1 to 3 distinct values among 0, 1, 2 (x, y, z); got {axes}"
            )
        object.__setattr__(self, "axes", axes)

    @property
    def dimension(self) -> int:
        """m, the number of task coordinates."""
        return len(self.axes)

    @property
    def labels(self) -> tuple[str, ...]:
        """The coordinates' names, e.g. ("x", "y", "z")."""
        return tuple(AXES[a] for a in self.axes)

    def data(self) -> TaskData:
        """The task as the kernels read it."""
        return TaskData(self.kind, np.array(self.axes, dtype=np.int64))

    def compute_position(self, robot: SerialChain, q: object) -> np.ndarray:
        """The task coordinates x(q) [m], shape (m,)."""
        return robot.terms(q, task=self).p

    def compute_jacobian(self, robot: SerialChain, q: object) -> np.ndarray:
        """J(q) = dx/dq [m/rad], shape (m, n)."""
        return robot.terms(q, task=self).J

    def compute_error(self, target: object, x: object) -> np.ndarray:
        """The error e = target - x [m], shape (m,): what the gains of eq. (6) act on."""
        t = np.asarray(target, dtype=float).reshape(-1)
        xv = np.asarray(x, dtype=float).reshape(-1)
        if t.shape != (self.dimension,) or xv.shape != (self.dimension,):
            raise ConfigError(
                f"target and x must have shape ({self.dimension},); got {t.shape}, {xv.shape}"
            )
        out = np.zeros(self.dimension)
        task_error(self.kind, t, xv, out)
        return out
