"""The region of states the closed loop can visit, as joint-space boxes.

In task space the region is every point within ``margin`` [m] (per axis) of the desired path,
of the straight segment from the start to the path's first point, and of the path the loop
took in the simulations given (the transient need not follow the segment: with per-axis gains
the fast axes arrive first), at every task speed up to ``max_speed`` [m/s] per axis or at the
speeds those simulations show. The design needs it in joint space, where the drives are:

* positions: the path and the segment are sampled; each sample is mapped to joint space by the
  scenario's inverse-kinematics branch, and given the joint box q ± 1.25 |J^-1| margin (the
  first-order image of the task box, widened by a quarter for the curvature of the map).
  Consecutive boxes are merged while the merged box is at most 1.5 times as wide as one, so
  that a path becomes a few dozen boxes. That the boxes cover the task region is checked, not
  assumed: random points of the task region are mapped by the inverse kinematics and must fall
  in a box; if some do not, the widening grows and the check runs again.
* velocities, in each box, either from task speeds or from a simulation:
  - with ``max_speed`` (m/s per axis): |qd_j| <= 1.25 max over the box's samples of
    sum_k |J^-1_jk| max_speed_k. It holds every task velocity up to those speeds at every
    position of the box, in every direction: conservative, since the axes' peak speeds need
    not coincide, nor happen where J^-1 is largest (at the PUMA's start it asks 2.6 rad/s of
    the waist, whose back-EMF alone then exceeds 90 % of the supply).
  - from the joint states of a nominal simulation of the closed loop (the default: the
    paper's "estimation ... from simulations"): |qd_j| <= SPEED_MARGIN times the largest
    |qd_j| the simulation shows in the box, and at least SPEED_MARGIN times what the desired
    path itself asks there (J^-1 xd_d). The design then holds for states near the ones the
    loop visits; the report checks that the final run stays inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from varigain._numerics import rounded
from varigain.errors import ConfigError, UnreachableError
from varigain.robots import SerialChain
from varigain.tasks import task_on
from varigain.trajectories import Trajectory

#: Samples per metre of path and segment, and at least this many per path.
SAMPLES_PER_M, MIN_SAMPLES = 400, 100
#: The first widening of the joint boxes, and how much wider than one a merged box may be.
WIDEN, MERGE = 1.25, 1.5
#: Random task points per path sample in the coverage check.
COVERAGE_POINTS = 8
#: Joint-speed bounds from a simulation: this factor on what it shows (and on the path's own).
SPEED_MARGIN = 1.25


@dataclass(frozen=True)
class Region:
    """The region in joint space.

    Attributes:
        boxes: (k, n, 2) joint boxes [rad] whose union holds every position of the region.
        qd_max: (k, n) bound on |qd_j| [rad/s] in each box.
        q_samples: (s, n) joint positions of the path and segment samples [rad].
        qd_samples: (s, n) the joint-speed bounds at each sample [rad/s].
        x_samples: (s, m) their task positions [m].
        margin: the task-space margin [m].
        widen: the widening the coverage check settled on.
        coverage_points: task points the coverage check mapped (all inside the boxes).
        q_probe: (c, n) their joint positions [rad]: states of the whole region, margin
            included, for the design's samples.
    """

    boxes: np.ndarray
    qd_max: np.ndarray
    q_samples: np.ndarray
    qd_samples: np.ndarray
    x_samples: np.ndarray
    margin: float
    widen: float
    coverage_points: int
    q_probe: np.ndarray

    def _inside(self, q: np.ndarray) -> np.ndarray:
        """(s, k): which box holds each position (in chunks, to keep the arrays small)."""
        lo, hi = self.boxes[None, :, :, 0], self.boxes[None, :, :, 1]
        return np.concatenate([
            ((q[k : k + 2000, None, :] >= lo) & (q[k : k + 2000, None, :] <= hi)).all(axis=2)
            for k in range(0, max(len(q), 1), 2000)
        ])  # fmt: skip

    def contains(self, q: np.ndarray) -> np.ndarray:
        """Which of the joint positions ``q`` (s, n) lie in a box of the region."""
        return np.asarray(self._inside(q).any(axis=1))

    def which(self, q: np.ndarray) -> np.ndarray:
        """The first box that holds each of ``q`` (s, n) (all must lie in one)."""
        inside = self._inside(q)
        if not inside.any(axis=1).all():
            raise ValueError("which: a position outside the region")
        return inside.argmax(axis=1)

    def misses(self, p_lo: np.ndarray, p_hi: np.ndarray) -> np.ndarray:
        """Which task boxes [p_lo, p_hi] (k, m) [m] provably hold no point of the task region.

        The task region is every point within margin of the path, the segment and the visited
        path, whose samples are 1 / SAMPLES_PER_M apart (a dropped point lies within that of a
        kept one): a box misses it when every sample is farther than margin + 1 / SAMPLES_PER_M
        plus the box's half-width from the box's centre on some axis.
        """
        centre, half = 0.5 * (p_lo + p_hi), 0.5 * (p_hi - p_lo)
        tree = cKDTree(self.x_samples)
        reach = self.margin + 1.0 / SAMPLES_PER_M + half.max(axis=1)
        # Chebyshev distance to the nearest sample, capped just past where it matters
        dist, _ = tree.query(
            centre, p=np.inf, distance_upper_bound=np.nextafter(reach.max(), np.inf)
        )
        return np.asarray(~(dist <= np.nextafter(reach, np.inf)))

    def holds(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Which states (q, qd) lie in a box with |qd| within that box's speed bound."""
        inside = self._inside(q)
        slow = (np.abs(qd)[:, None, :] <= self.qd_max[None, :, :]).all(axis=2)
        return np.asarray((inside & slow).any(axis=1))


def _samples(
    trajectory: Trajectory, start: np.ndarray, horizon: float
) -> tuple[np.ndarray, np.ndarray]:
    """Task positions of the segment and the path, and the desired velocity at each."""
    t = np.linspace(0.0, horizon, max(MIN_SAMPLES, int(horizon * 200)) + 1)
    path, vel, _ = trajectory.sample(t)
    keep = _thinned(path)  # a slow path repeats its points
    path, vel = path[keep], vel[keep]
    d = np.abs(path[0] - start).max()
    segment = start + np.linspace(0.0, 1.0, max(2, int(d * SAMPLES_PER_M) + 1))[:, None] * (
        path[0] - start
    )
    return np.concatenate([segment, path]), np.concatenate([np.zeros_like(segment), vel])


def _thinned(path: np.ndarray) -> list[int]:
    """Indices of a path's points at least 1 / SAMPLES_PER_M apart (its ends kept)."""
    keep = [0]
    for k in range(1, len(path)):
        if np.abs(path[k] - path[keep[-1]]).max() >= 1.0 / SAMPLES_PER_M or k == len(path) - 1:
            keep.append(k)
    return keep


def _solve(robot: SerialChain, x: np.ndarray, arm: str, elbow: str) -> np.ndarray:
    """The joint positions of the task points ``x`` (s, m), on the scenario's branch."""
    try:
        return task_on(robot).inverse_kinematics_rows(robot, x, arm, elbow)
    except UnreachableError as exc:
        raise ConfigError(f"design.margin: the region is not reachable: {exc}") from None


def build_region(
    robot: SerialChain,
    trajectory: Trajectory,
    start: np.ndarray,
    horizon: float,
    arm: str,
    elbow: str,
    margin: float,
    max_speed: np.ndarray | None,
    visited: tuple[np.ndarray, np.ndarray] | None = None,
    seed: int = 0,
) -> Region:
    """The region of the module doc; exit-2 errors for a region out of reach or limits.

    ``max_speed`` (m,) [m/s], or None with ``visited`` = (q, qd) of a nominal simulation.
    """
    xs, vs = _samples(trajectory, np.asarray(start, float), horizon)
    if visited is not None:  # where the loop went: its own path joins the region's
        went = np.array([robot.terms(q).p for q in visited[0][::10]])
        went = went[_thinned(went)]
        xs, vs = np.concatenate([xs, went]), np.concatenate([vs, np.zeros_like(went)])
    qs = _solve(robot, xs, arm, elbow)
    lo_lim, hi_lim = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    jinv = []
    for x, q in zip(xs, qs, strict=True):
        J = robot.jacobian(q)
        cond = np.linalg.cond(J, "fro")
        if not cond < 1e4:
            raise ConfigError(
                f"design.margin: the region reaches a singularity at x = {rounded(x)} m "
                f"(condition number of J {cond:.3g} > 1e4)"
            )
        jinv.append(np.linalg.inv(J))
    jinv_signed = jinv
    absinv = np.abs(np.array(jinv))  # (s, n, m)
    half = absinv.sum(axis=2) * margin  # first-order half-widths (s, n)
    if max_speed is not None:
        speeds = WIDEN * (absinv @ np.asarray(max_speed, float))  # (s, n) per sample
    else:
        path_qd = np.abs(np.einsum("sjm,sm->sj", np.array(jinv_signed), vs))
        speeds = SPEED_MARGIN * path_qd
    rng = np.random.default_rng(seed)
    widen = WIDEN
    for _ in range(4):
        boxes, qd_max = _merge(qs, widen * half, speeds)
        if max_speed is None and visited is not None:
            qd_max = np.maximum(qd_max, _visited_speeds(boxes, *visited))
        probe = xs[rng.integers(0, len(xs), COVERAGE_POINTS * len(xs))]
        probe = probe + rng.uniform(-margin, margin, probe.shape)
        q_probe = _solve(robot, probe, arm, elbow)
        region = Region(boxes, qd_max, qs, speeds, xs, margin, widen, len(probe),
                        q_probe)  # fmt: skip
        if region.contains(q_probe).all():
            break
        widen *= 1.5
    else:
        raise ConfigError(
            f"design.margin: the joint boxes do not cover the region of margin {margin:g} m "
            f"even widened {widen / 1.5:.3g} times (the inverse kinematics bends too much "
            "there; try a smaller margin)"
        )
    outside = (boxes[:, :, 0] < lo_lim) | (boxes[:, :, 1] > hi_lim)
    if outside.any():
        k, j = map(int, np.argwhere(outside)[0])
        raise ConfigError(
            f"design.margin: the region leaves joint {j + 1}'s limits "
            f"[{np.degrees(lo_lim[j]):.1f}, {np.degrees(hi_lim[j]):.1f}] deg: it reaches "
            f"[{np.degrees(boxes[k, j, 0]):.1f}, {np.degrees(boxes[k, j, 1]):.1f}] deg "
            "(try a smaller margin)"
        )
    return region


def _visited_speeds(boxes: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """(k, n) SPEED_MARGIN times the largest |qd_j| of the visited states in each box."""
    speed = np.abs(qd)
    fast = np.zeros(boxes.shape[:2])
    for k, box in enumerate(boxes):  # box by box: no (states, boxes, joints) temporaries
        inside = ((q >= box[:, 0]) & (q <= box[:, 1])).all(axis=1)
        if inside.any():
            fast[k] = speed[inside].max(axis=0)
    return SPEED_MARGIN * fast


def _merge(qs: np.ndarray, half: np.ndarray, speeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes q ± half per sample, consecutive ones merged while at most MERGE times as wide.

    With each box, the largest joint speeds of its samples.
    """
    boxes, fast = [], []
    lo, hi, ref, v = qs[0] - half[0], qs[0] + half[0], half[0], speeds[0]
    for q, h, sp in zip(qs[1:], half[1:], speeds[1:], strict=True):
        nlo, nhi = np.minimum(lo, q - h), np.maximum(hi, q + h)
        if np.all(nhi - nlo <= 2.0 * MERGE * np.minimum(ref, h)):
            lo, hi, v = nlo, nhi, np.maximum(v, sp)
        else:
            boxes.append(np.stack([lo, hi], axis=1))
            fast.append(v)
            lo, hi, ref, v = q - h, q + h, h, sp
    boxes.append(np.stack([lo, hi], axis=1))
    fast.append(v)
    return np.array(boxes), np.array(fast)
