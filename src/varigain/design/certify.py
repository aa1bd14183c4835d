"""Branch and bound over joint boxes: the largest a_max the enclosures certify.

With a_max = a0 + s r (a design's offset and ratio between the axes), each box and joint give a
largest s (:func:`varigain.design.bounds.scale_limits`); the region allows the smallest. The
enclosures are loose on large boxes (interval arithmetic's dependency problem), so the boxes
that bind -- those whose bound falls short of what the samples allow, or where det J is not
yet provably non-zero -- are halved along their widest joint, and the enclosures recomputed,
until every box reaches the target (the design's: within its tolerance of the sampled scale,
or the scale it needs) or a box budget runs out.
What is returned holds for the whole region either way; the gap to the samples says how tight.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from varigain.design.bounds import Demand, Drives, enclosed, sampled, scale_limits
from varigain.design.region import Region
from varigain.robots import SerialChain


@dataclass(frozen=True)
class Certificate:
    """The certified scale, and the boxes it was certified on.

    Attributes:
        scale: the certified s (a_max = a0 + s r holds over every box).
        boxes: (k, n, 2) the final boxes, qd_max: (k, n) their speed bounds, demand: their
            enclosures.
        binding: (box index, joint index) of the smallest bound.
        rounds: bisection rounds; converged: every box reached the target.
        evaluated: boxes enclosed in all; pruned: boxes dropped because their task position
            provably lies outside the region.
        sampled: the sampled scale, lowered by the states sampled during the refinement;
            samples: those states (q, qd) [rad, rad/s] and their demand.
    """

    scale: float
    boxes: np.ndarray
    qd_max: np.ndarray
    demand: Demand
    binding: tuple[int, int]
    rounds: int
    converged: bool
    evaluated: int
    pruned: int
    sampled: float
    samples: tuple[np.ndarray, np.ndarray, Demand]


#: Boxes start no wider than this [rad]. Wider ones are mostly pruned or split at once: the
#: enclosures of J^-1 rarely exclude a singularity on them (measured on the PUMA).
START_WIDTH = 0.2


def _split(boxes: np.ndarray, qd_max: np.ndarray,
           spread: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Halve every box along the joint that spreads its enclosure most.

    Along its widest joint where that is not known (``spread`` None, or not finite: J^-1 not
    enclosed on the box). Each half keeps its box's speed bound.
    """
    width = boxes[:, :, 1] - boxes[:, :, 0]
    if spread is not None:
        width = np.where(np.isfinite(spread).all(axis=1)[:, None], spread, width)
    j = np.argmax(width, axis=1)
    k = np.arange(len(boxes))
    mid = 0.5 * (boxes[k, j, 0] + boxes[k, j, 1])
    lo, hi = boxes.copy(), boxes.copy()
    lo[k, j, 1] = mid
    hi[k, j, 0] = mid
    return np.concatenate([lo, hi]), np.concatenate([qd_max, qd_max])


def certify(
    robot: SerialChain,
    region: Region,
    direction: tuple[np.ndarray, np.ndarray],
    force: float,
    allowance: np.ndarray,
    drives: Drives,
    sampled_scale: float,
    tolerance: float,
    cap: float = np.inf,
    max_boxes: int = 20000,
    progress: Callable[[str], None] | None = None,
) -> Certificate:
    """The certified scale over the region's boxes, refined until each box reaches the goal.

    The goal is min(cap, (1 - tolerance) x the sampled scale). The sampled scale is an upper
    bound on the certified one; each round lowers it by sampling the centres of the boxes
    below the goal (those in the region) at every vertex of their speed bounds, so that the
    refinement stops where the enclosures are as low as real states, instead of chasing a
    goal the region does not allow.

    Boxes wider than :data:`START_WIDTH` are halved first. Each round encloses the boxes not
    yet settled: a box whose task position provably lies outside the region is pruned (branch
    and prune: the joint boxes cover more than the region, and their corners may reach a
    singularity the region does not); a box whose bound reaches ``target`` is
    settled and kept; the others are halved. It ends when none is left or the next round would
    take the boxes enclosed past ``max_boxes``; the unsettled boxes' bounds are then what the
    certificate says.
    """
    boxes, qd_max = region.boxes, region.qd_max
    while (boxes[:, :, 1] - boxes[:, :, 0]).max() > START_WIDTH:
        wide = (boxes[:, :, 1] - boxes[:, :, 0]).max(axis=1) > START_WIDTH
        b2, v2 = _split(boxes[wide], qd_max[wide])
        boxes, qd_max = np.concatenate([boxes[~wide], b2]), np.concatenate([qd_max[~wide], v2])
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray, Demand]] = []
    rounds = evaluated = pruned = 0
    extra: list[tuple[np.ndarray, np.ndarray, Demand]] = []
    while True:
        d = enclosed(robot, boxes, qd_max)
        evaluated += len(boxes)
        inside = ~region.misses(d.position[:, :, 0], d.position[:, :, 1])
        pruned += int((~inside).sum())
        found = scale_limits(d, direction, force, allowance, drives, qd_max)
        limits = np.where(d.singular[:, None], -np.inf, found)
        low = inside & (limits.min(axis=1) < min(cap, sampled_scale * (1.0 - tolerance)))
        if low.any():
            order = np.flatnonzero(low)[np.argsort(limits[low].min(axis=1))]
            q, qd, dem = _centre_samples(robot, region, boxes[order], qd_max[order])
            if len(q):
                extra.append((q, qd, dem))
                found_s = scale_limits(dem, direction, force, allowance, drives, np.abs(qd))
                sampled_scale = min(sampled_scale, float(found_s.min()))
        goal = min(cap, sampled_scale * (1.0 - tolerance))
        settled = inside & (limits.min(axis=1) >= goal)
        left = inside & ~settled
        last = not left.any() or evaluated + 2 * int(left.sum()) > max_boxes
        if progress is not None:
            lowest = limits[inside].min() if inside.any() else np.inf
            progress(
                f"    round {rounds}: {len(boxes)} boxes, {int(settled.sum())} settled, "
                f"{int((~inside).sum())} outside the region, lowest bound {lowest:.3g}, "
                f"sampled {sampled_scale:.3g}"
            )
        which = inside if last else settled
        kept.append((boxes[which], qd_max[which], limits[which], _take(d, which)))
        if last:
            break
        boxes, qd_max = _split(boxes[left], qd_max[left], d.spread[left])
        rounds += 1
    all_limits = np.concatenate([x[2] for x in kept])
    kk, jj = np.unravel_index(int(np.argmin(all_limits)), all_limits.shape)
    demand = Demand(*(np.concatenate([getattr(x[3], f) for x in kept])
                      for f in ("B", "b", "JT", "singular", "position", "spread")))  # fmt: skip
    n = boxes.shape[1]
    samples = (np.concatenate([x[0] for x in extra]) if extra else np.zeros((0, n)),
               np.concatenate([x[1] for x in extra]) if extra else np.zeros((0, n)),
               Demand(*(np.concatenate([getattr(x[2], f) for x in extra]) for f in
                        ("B", "b", "JT", "singular", "position", "spread"))) if extra else
               sampled(robot, np.zeros((0, n)), np.zeros((0, n))))  # fmt: skip
    return Certificate(float(all_limits.min()), np.concatenate([x[0] for x in kept]),
                       np.concatenate([x[1] for x in kept]), demand, (int(kk), int(jj)),
                       rounds, not left.any(), evaluated, pruned, sampled_scale,
                       samples)  # fmt: skip


def _centre_samples(robot: SerialChain, region: Region, boxes: np.ndarray,
                    qd_max: np.ndarray) -> tuple[np.ndarray, np.ndarray, Demand]:  # fmt: skip
    """The centres of ``boxes`` that lie in the region, at every vertex of their speed bounds.

    The torque's velocity part is even in qd, so half the vertices (the first sign fixed)
    are all of them.
    """
    q = boxes.mean(axis=2)
    p = np.array([robot.terms(qk).p for qk in q]).reshape(len(q), -1)
    keep = ~region.misses(p, p)
    q, v = q[keep][:MAX_CENTRES], qd_max[keep][:MAX_CENTRES]
    n = boxes.shape[1]
    signs = np.array(list(itertools.product([1.0, -1.0], repeat=n - 1)))
    signs = np.hstack([np.ones((len(signs), 1)), signs])
    qs = np.repeat(q, len(signs), axis=0)
    qds = np.tile(signs, (len(q), 1)) * np.repeat(v, len(signs), axis=0)
    return qs, qds, sampled(robot, qs, qds)


#: At most this many box centres sampled a round (the lowest-bound boxes come first).
MAX_CENTRES = 500


def _take(d: Demand, which: np.ndarray) -> Demand:
    return Demand(
        d.B[which], d.b[which], d.JT[which], d.singular[which], d.position[which], d.spread[which]
    )
