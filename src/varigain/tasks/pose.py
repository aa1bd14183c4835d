"""A pose task: the tool point's position rows, then the tool's orientation in a task frame.

The orientation's coordinates, its error and its rates are described in
:mod:`varigain.tasks.error`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from varigain.bundles import POSE, TaskData
from varigain.errors import ConfigError
from varigain.tasks.error import AXES, ORIENTATION
from varigain.tasks.position import PositionTask


@dataclass(frozen=True, eq=False)
class PoseTask(PositionTask):
    """Position rows ``axes`` of the tool point [m], then its orientation in ``frame`` [rad].

    ``frame`` is the task frame R_f (3, 3), a rotation in the base frame: the orientation the
    coordinates are measured from (:mod:`varigain.tasks.error`); a held orientation is r = 0 in it.
    """

    axes: tuple[int, ...] = (0, 1, 2)
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    kind: ClassVar[int] = POSE
    name: ClassVar[str] = "pose"

    def __post_init__(self) -> None:
        """Check the position axes (as PositionTask's) and that the frame is a rotation."""
        super().__post_init__()
        f = np.array(self.frame, dtype=float)
        if (
            f.shape != (3, 3)
            or not np.allclose(f @ f.T, np.eye(3), atol=1e-9)
            or not (np.linalg.det(f) > 0)
        ):
            raise ConfigError(f"the task frame must be a rotation matrix (3, 3); got {f.tolist()}")
        f.setflags(write=False)
        object.__setattr__(self, "frame", f)

    def __eq__(self, other: object) -> bool:
        """Equal: the same kind, position axes and frame."""
        return (
            isinstance(other, PoseTask)
            and self.axes == other.axes
            and np.array_equal(self.frame, other.frame)
        )

    def __hash__(self) -> int:
        """From the axes and the frame's values."""
        return hash((self.axes, self.frame.tobytes()))

    @property
    def dimension(self) -> int:
        """m: the position rows and the three orientation rows."""
        return len(self.axes) + 3

    @property
    def labels(self) -> tuple[str, ...]:
        """The coordinates' names, e.g. ("x", "y", "z", "rx", "ry", "rz")."""
        return tuple(AXES[a] for a in (*self.axes, *ORIENTATION))

    @property
    def rows(self) -> tuple[int, ...]:
        """The rows' codes: the position axes, then the orientation's 3, 4, 5."""
        return (*self.axes, *ORIENTATION)

    def data(self) -> TaskData:
        """The task as the kernels read it: the rows, orientation ones coded 3, 4, 5.

        Copies: the task's frame is read-only, and numba types a read-only array apart, so the
        kernels compiled for the frame as it is would be compiled a second time (the generic
        kernel twice in a pose scenario's inverse kinematics: 3.6 s).
        """
        return TaskData(self.kind, np.array(self.rows, dtype=np.int64), np.array(self.frame))


def task_for(axes: tuple[int, ...], frame: np.ndarray | None) -> PositionTask:
    """The task of rows ``axes``: a position task, or a pose one when it has rows 3, 4, 5.

    The orientation rows come last and all three together (a rotation vector has no meaning
    one component at a time); ``frame`` is the pose's task frame (None: the base frame's).
    """
    try:
        values = tuple(int(a) for a in axes)
    except (TypeError, ValueError):
        raise ConfigError(f"task axes must be integers 0 to 5; got {axes!r}") from None
    rotational = tuple(a for a in values if a >= 3)
    if not rotational:
        return PositionTask(values)
    if values[-3:] != ORIENTATION or len(rotational) != 3:
        raise ConfigError(
            f"a pose task's axes end with all three orientation rows 3, 4, 5 (rx, ry, rz) "
            f"after its position rows; got {values}"
        )
    return PoseTask(values[:-3], np.eye(3) if frame is None else frame)
