"""What a task's coordinates are, and how a target and a measured x differ.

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

from numba import njit

from varigain.bundles import POSE, POSITION
from varigain.tasks.rotation import mul, rotation_exp, rotation_log

__all__ = ["AXES", "ORIENTATION", "POSE", "POSITION", "task_error"]

#: Names of the task coordinates: base-frame position, then the orientation's rows.
AXES = ("x", "y", "z", "rx", "ry", "rz")
#: The orientation rows' codes in a task's rows.
ORIENTATION = (3, 4, 5)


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
        Ro = mul(rotation_exp(-rows[xa, k], -rows[xa, k + 1], -rows[xa, k + 2]), Rd)
        Rm = (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])
        Rt = (Rm[0], Rm[3], Rm[6], Rm[1], Rm[4], Rm[7], Rm[2], Rm[5], Rm[8])
        ro, rm, er = rotation_log(Ro), rotation_log(Rm), rotation_log(mul(Ro, Rt))
        for a in range(3):
            rows[xo, k + a] = ro[a]
            rows[x, k + a] = rm[a]
            rows[e, k + a] = er[a]
