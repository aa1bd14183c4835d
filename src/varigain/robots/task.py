"""What the controller tracks: a task's coordinates, its error and its Jacobian.

A task maps the joint state to the m task coordinates x the law of eq. (6) works on, and says
how a target and a measured x differ (the error e = x_o - x) and how x moves with the joints
(the Jacobian J, xd = J qd), as mink's ``Task.compute_error`` and ``compute_jacobian``. The
compiled kernels read a task as :class:`varigain.bundles.TaskData`, a kind code, its rows and
its frame; :func:`task_error` is the one place they form e.

Two kinds:

* :class:`PositionTask`: the tool point's position along any subset of the base frame's
  x, y, z [m], with m at most the joint count (fewer: a redundant arm, see
  :mod:`varigain.control.law`).
* :class:`PoseTask`: those position rows, then the tool's orientation as three rows rx, ry,
  rz [rad]. The orientation coordinates are the rotation vector (the log of the rotation) of
  the tool frame relative to the task frame R_f, r = log(R_f^T R); their rates are the tool's
  angular velocity in the task frame, w_f = R_f^T w, and the Jacobian's rows are R_f^T z_j.
  The orientation error is the rotation vector of the relative rotation,

      e_r = log(R_o R_f^T R^T R_f)   (R_o = exp(r_o), the target, in the task frame)

  the rotation that takes the tool to its target, in task-frame axes. It is defined for every
  relative rotation below pi, and unique there; tracking keeps it near zero, far from that
  bound, and the task frame (the held orientation) keeps the recorded r near zero too, away
  from the log's branch cut at pi. For small errors de_r/dt = w_o - w to first order, so the
  gains of eq. (6) act per axis on e_r and w_o - w as on a position and its rate. The tool
  frame is the last joint's body frame: its z axis is the last joint's axis, the flange's
  normal on the PUMA 560, the Panda and the UR5.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numba import njit

from varigain._numerics import sincos
from varigain.bundles import TaskData
from varigain.errors import ConfigError

if TYPE_CHECKING:
    from varigain.robots.chain import SerialChain

#: Task kind codes for the kernels.
POSITION, POSE = 0, 1
#: Names of the task coordinates: base-frame position, then the orientation's rows.
AXES = ("x", "y", "z", "rx", "ry", "rz")
#: The orientation rows' codes in ``task_axes``.
ORIENTATION = (3, 4, 5)


#: Below this angle [rad] exp and log use their Taylor series, whose first omitted terms
#: (t^10 / 4e7, 35 s^8 / 1152) are below 1e-17 there: the tracking errors and the held
#: orientations of a run stay below it, and libm's sin, cos and atan2 cost the loop 3 %.
_SERIES = 1e-2


@njit(cache=True, inline="always")
def rotation_exp(r0, r1, r2):
    """exp([r]): the rotation of angle |r| [rad] about r's direction (Rodrigues), row-major."""
    t2 = r0 * r0 + r1 * r1 + r2 * r2
    if t2 < _SERIES * _SERIES:  # a = sin t / t, b = (1 - cos t) / t^2: Taylor, no libm call
        a = 1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 + t2 * (-1.0 / 5040.0 + t2 / 362880.0)))
        b = 0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 + t2 * (-1.0 / 40320.0 + t2 / 3628800.0)))
    else:
        t = np.sqrt(t2)
        s, c = sincos(t)
        a, b = s / t, (1.0 - c) / t2
    return (
        1.0 - b * (r1 * r1 + r2 * r2), b * r0 * r1 - a * r2, b * r0 * r2 + a * r1,
        b * r0 * r1 + a * r2, 1.0 - b * (r0 * r0 + r2 * r2), b * r1 * r2 - a * r0,
        b * r0 * r2 - a * r1, b * r1 * r2 + a * r0, 1.0 - b * (r0 * r0 + r1 * r1),
    )  # fmt: skip


@njit(cache=True, inline="always")
def rotation_log(R):
    """log(R): the rotation vector (angle in [0, pi] [rad] times the axis) of a row-major R."""
    w0, w1, w2 = 0.5 * (R[7] - R[5]), 0.5 * (R[2] - R[6]), 0.5 * (R[3] - R[1])
    s = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # sin(angle)
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)  # cos(angle)
    if c > -0.99:  # away from pi the skew part gives the axis well
        if s < _SERIES:  # angle / sin(angle) = asin(s) / s for the small angles a loop keeps
            s2 = s * s
            k = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0)))
        else:
            k = np.arctan2(s, c) / s
        return (k * w0, k * w1, k * w2)
    angle = np.arctan2(s, c)
    # near pi, from the symmetric part: (R + R^T)/2 - c I = (1 - c) a a^T
    d = (R[0] - c, R[4] - c, R[8] - c)
    i = 0 if d[0] >= d[1] and d[0] >= d[2] else (1 if d[1] >= d[2] else 2)
    ai = np.sqrt(max(d[i], 0.0) / (1.0 - c))
    if i == 0:
        a = (ai, 0.5 * (R[1] + R[3]) / ((1.0 - c) * ai), 0.5 * (R[2] + R[6]) / ((1.0 - c) * ai))
    elif i == 1:
        a = (0.5 * (R[1] + R[3]) / ((1.0 - c) * ai), ai, 0.5 * (R[5] + R[7]) / ((1.0 - c) * ai))
    else:
        a = (0.5 * (R[2] + R[6]) / ((1.0 - c) * ai), 0.5 * (R[5] + R[7]) / ((1.0 - c) * ai), ai)
    if a[0] * w0 + a[1] * w1 + a[2] * w2 < 0.0:  # the skew part's sign picks the direction
        a = (-a[0], -a[1], -a[2])
    return (angle * a[0], angle * a[1], angle * a[2])


@njit(cache=True, inline="always")
def _mul(A, B):
    """A B of row-major 3x3 tuples."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )  # fmt: skip


@njit(cache=True, inline="always")
def task_error(kind, R, m, rows, xo, xa, x, e):
    """The error e = x_o - x of the task's coordinates (module doc), in rows of ``rows``.

    ``xo``, ``xa``, ``x`` and ``e`` are row indices of the (., m) array ``rows`` (the law's
    record of a sample, whose rows would each cost the loop reference counting as a view);
    row e is filled. For a position, a difference [m]. For a pose's orientation rows (the
    last three) it also forms the compliant target from the desired r_d = xo + xa and the
    impedance filter's rotation x_a, R_o = exp(-x_a) exp(r_d) (the filter's small rotation
    applied in the task frame, first order in x_a as the filter is linear), and writes
    log(R_o) into row xo and the measured log(R) into row x; ``R`` is the tool's orientation
    in the task frame (:class:`varigain.bundles.ModelTerms`), row-major (3, 3).
    """
    k = m - 3 if kind == POSE else m
    for r in range(k):
        rows[e, r] = rows[xo, r] - rows[x, r]
    if kind == POSE:
        Rd = rotation_exp(rows[xo, k] + rows[xa, k], rows[xo, k + 1] + rows[xa, k + 1],
                          rows[xo, k + 2] + rows[xa, k + 2])  # fmt: skip
        Ro = _mul(rotation_exp(-rows[xa, k], -rows[xa, k + 1], -rows[xa, k + 2]), Rd)
        Rm = (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])
        Rt = (Rm[0], Rm[3], Rm[6], Rm[1], Rm[4], Rm[7], Rm[2], Rm[5], Rm[8])
        ro, rm, er = rotation_log(Ro), rotation_log(Rm), rotation_log(_mul(Ro, Rt))
        for a in range(3):
            rows[xo, k + a] = ro[a]
            rows[x, k + a] = rm[a]
            rows[e, k + a] = er[a]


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

    @property
    def position_rows(self) -> int:
        """How many of the rows are positions [m] (the first ones; the rest are rotations)."""
        return len(self.axes)

    def data(self) -> TaskData:
        """The task as the kernels read it."""
        return TaskData(self.kind, np.array(self.axes, dtype=np.int64), np.eye(3))

    def compute_position(self, robot: SerialChain, q: object) -> np.ndarray:
        """The task coordinates x(q) [m], shape (m,)."""
        return robot.terms(q, task=self).p

    def compute_jacobian(self, robot: SerialChain, q: object) -> np.ndarray:
        """J(q) = dx/dq [m/rad], shape (m, n)."""
        return robot.terms(q, task=self).J

    def compute_error(self, target: object, x: object) -> np.ndarray:
        """The error e = target - x [m, rad], shape (m,): what the gains of eq. (6) act on.

        For a pose, x's orientation rows are the measured rotation vector r = log(R_f^T R).
        """
        t = np.array(target, dtype=float).reshape(-1)
        xv = np.array(x, dtype=float).reshape(-1)
        if t.shape != (self.dimension,) or xv.shape != (self.dimension,):
            raise ConfigError(
                f"target and x must have shape ({self.dimension},); got {t.shape}, {xv.shape}"
            )
        R = np.eye(3)
        if self.kind == POSE:
            R = np.array(rotation_exp(*xv[-3:])).reshape(3, 3)
        rows = np.stack([t, np.zeros(self.dimension), xv, np.zeros(self.dimension)])
        task_error(self.kind, R, self.dimension, rows, 0, 1, 2, 3)
        return rows[3]


@dataclass(frozen=True, eq=False)
class PoseTask(PositionTask):
    """Position rows ``axes`` of the tool point [m], then its orientation in ``frame`` [rad].

    ``frame`` is the task frame R_f (3, 3), a rotation in the base frame: the orientation the
    coordinates are measured from (module doc); a held orientation is r = 0 in it.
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

    def data(self) -> TaskData:
        """The task as the kernels read it: the rows, orientation ones coded 3, 4, 5."""
        rows = np.array((*self.axes, *ORIENTATION), dtype=np.int64)
        return TaskData(self.kind, rows, np.ascontiguousarray(self.frame))


def task_for(axes: tuple[int, ...], frame: np.ndarray | None) -> PositionTask:
    """The task of ``task_axes``: a position task, or a pose one when it has rows 3, 4, 5.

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
