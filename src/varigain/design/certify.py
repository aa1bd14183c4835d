"""Branch and bound over joint boxes: the largest a_max the enclosures certify.

With a_max = a0 + s r (a design's offset and ratio between the axes), each box and joint give a
largest s (:func:`varigain.design.bounds.scale_limits`); the region allows the smallest. The
enclosures are loose on large boxes (interval arithmetic's dependency problem), so the boxes
that bind -- those whose bound falls short of what the samples allow, or where det J is not
yet provably non-zero -- are halved along their widest joint, and the enclosures recomputed,
until the certified s is within ``tolerance`` of the sampled one or a box budget runs out.
What is returned holds for the whole region either way; the gap to the samples says how tight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varigain.design.bounds import Demand, Drives, enclosed, scale_limits
from varigain.models import SerialChain


@dataclass(frozen=True)
class Certificate:
    """The certified scale, and the boxes it was certified on.

    Attributes:
        scale: the certified s (a_max = s r holds over every box).
        boxes: (k, n, 2) the final boxes, qd_max: (k, n) their speed bounds, demand: their
            enclosures.
        binding: (box index, joint index) of the smallest bound.
        rounds: bisection rounds; converged: within the tolerance of the sampled scale.
    """

    scale: float
    boxes: np.ndarray
    qd_max: np.ndarray
    demand: Demand
    binding: tuple[int, int]
    rounds: int
    converged: bool


#: Boxes start no wider than this [rad]: the enclosures are useless on wider ones (measured
#: on the PUMA: 20x the sampled torque at 0.1 rad, 1.1x at 0.0125 rad; the mean-value form's
#: excess shrinks with the square of the width).
START_WIDTH = 0.05


def _split(boxes: np.ndarray, qd_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Halve every box along its widest joint; each half keeps its box's speed bound."""
    j = np.argmax(boxes[:, :, 1] - boxes[:, :, 0], axis=1)
    k = np.arange(len(boxes))
    mid = 0.5 * (boxes[k, j, 0] + boxes[k, j, 1])
    lo, hi = boxes.copy(), boxes.copy()
    lo[k, j, 1] = mid
    hi[k, j, 0] = mid
    return np.concatenate([lo, hi]), np.concatenate([qd_max, qd_max])


def certify(
    robot: SerialChain,
    boxes: np.ndarray,
    qd_max: np.ndarray,
    direction: tuple[np.ndarray, np.ndarray],
    force: float,
    allowance: np.ndarray,
    drives: Drives,
    target: float,
    tolerance: float = 0.05,
    max_boxes: int = 20000,
) -> Certificate:
    """The certified scale over ``boxes``; ``target`` is the sampled scale (an upper bound).

    Boxes wider than :data:`START_WIDTH` are halved first. Each round encloses the boxes not
    yet settled; a box whose bound reaches ``target (1 - tolerance)`` is settled and kept, the
    others are halved, until none is left or the next round would pass ``max_boxes`` (then
    the unsettled boxes' bounds are what the certificate says).
    """
    while (boxes[:, :, 1] - boxes[:, :, 0]).max() > START_WIDTH:
        wide = (boxes[:, :, 1] - boxes[:, :, 0]).max(axis=1) > START_WIDTH
        b2, v2 = _split(boxes[wide], qd_max[wide])
        boxes, qd_max = np.concatenate([boxes[~wide], b2]), np.concatenate([qd_max[~wide], v2])
    done_boxes, done_speeds, done_limits, done_demand = [], [], [], []
    rounds = 0
    while True:
        d = enclosed(robot, boxes, qd_max)
        found = scale_limits(d, direction, force, allowance, drives, qd_max)
        limits = np.where(d.singular[:, None], -np.inf, found)
        settled = limits.min(axis=1) >= target * (1.0 - tolerance)
        done_boxes.append(boxes[settled])
        done_speeds.append(qd_max[settled])
        done_limits.append(limits[settled])
        done_demand.append(_take(d, settled))
        left = ~settled
        total = sum(len(b) for b in done_boxes) + 2 * int(left.sum())
        if not left.any() or total > max_boxes:
            done_boxes.append(boxes[left])
            done_speeds.append(qd_max[left])
            done_limits.append(limits[left])
            done_demand.append(_take(d, left))
            all_limits = np.concatenate(done_limits)
            kk, jj = np.unravel_index(int(np.argmin(all_limits)), all_limits.shape)
            demand = Demand(*(np.concatenate([getattr(x, f) for x in done_demand])
                              for f in ("B", "b", "JT", "singular")))  # fmt: skip
            return Certificate(float(all_limits.min()), np.concatenate(done_boxes),
                               np.concatenate(done_speeds), demand, (int(kk), int(jj)), rounds,
                               not left.any())  # fmt: skip
        boxes, qd_max = _split(boxes[left], qd_max[left])
        rounds += 1


def _take(d: Demand, which: np.ndarray) -> Demand:
    return Demand(d.B[which], d.b[which], d.JT[which], d.singular[which])
