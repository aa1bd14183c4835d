"""Standard Denavit-Hartenberg rows as the joint placements the kernels read."""

from __future__ import annotations

import numpy as np


def _se3(rot: np.ndarray, p: object) -> np.ndarray:
    return np.column_stack([rot, np.asarray(p, dtype=float)])


def _rz(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The placement a b of two (3, 4) placements [R | p]."""
    return _se3(a[:, :3] @ b[:, :3], a[:, :3] @ b[:, 3] + a[:, 3])


def dh_placements(dh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard DH rows as joint placements and link frames (:mod:`varigain.dynamics.kernels`).

    Returns (joints, frames), each (n, 3, 4): joint i's placement on body i-1,
    ``Tz(d_(i-1)) Tx(a_(i-1)) Rx(alpha_(i-1)) Rz(theta_i)`` (the first: ``Rz(theta_1)``), and
    DH link frame i in body i's frame, ``Tz(d_i) Tx(a_i) Rx(alpha_i)``.
    """
    n = dh.shape[0]
    frames = np.array([_se3(_rx(dh[i, 3]), (dh[i, 2], 0.0, dh[i, 1])) for i in range(n)])
    joints = []
    for i in range(n):
        before = frames[i - 1] if i else _se3(np.eye(3), np.zeros(3))
        joints.append(_compose(before, _se3(_rz(dh[i, 0]), np.zeros(3))))
    return np.array(joints), frames
