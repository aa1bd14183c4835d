"""The drives law's floor, certified: the room s* it is left at every state of a region.

The drives law (``a_max = "drives"``, :mod:`varigain.control.room`) takes k_max,i(t) from the
room w_i s*(q, qd, c) the drives leave around its feed-forward c = xdd_o - d^ at each sample.
What it needs from the design is not a constant a_max but a floor: s* >= s_min > 0 over every
state it can visit, so that k_max never falls below kmax_of_room(w_i s_min) (capped as the law
caps it) and the reference's own torque (gravity, the velocity terms, the contact force
allowance) always fits with room to spare.

That is the certificate of :func:`varigain.design.certify` in the direction (c_0, w): if the
drives hold every commanded acceleration |a_i| <= c_0,i + s w_i at every state of the region,
then for every feed-forward with |c_i| <= c_0,i the box |a_i - c_i| <= s w_i lies inside it, so
s* >= s there. The law's torque window at a joint speed (current, and the supply less the
back-EMF of that speed's sign) contains the design's (the supply less the back-EMF of the
largest |qd| of the box), so the law's s* is at least the design's. c_0 is eq. (11)'s xdd_0
(the path's peak plus the impedance bound, when there is one) plus the observer's bound on
|d^| when the law has an observer.

Its assumptions, each checked along a run by :func:`coverage`: the state lies in the region
(whose joint speeds come from the law's own run: a plant with less friction or an unknown
payload may leave it), every axis of the measured force within ``design.max_force``, and
|c_i| <= c_0,i (the paper's impedance filter has no bound of its own, so a large contact force
can take xdd_o past the path's peak; and the observer's estimate may exceed the disturbance
the floor was certified for, ``design.disturbance``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from varigain.control.room import DriveRoom, kmax_of_room
from varigain.design.a_max import METHOD, DesignSpec, Plan
from varigain.design.certify import Certificate, certify
from varigain.sim.result import Result


def kmax_floor(law: DriveRoom, s: float) -> np.ndarray:
    """k_max,i [m/s^2] the law keeps at least while s* >= s: eq. (11) on w_i s, as it caps it."""
    k = np.array([kmax_of_room(float(w * s)) for w in law.shape])
    return np.maximum(np.minimum(law.cap, k), law.floor)


def centre_bound(law: DriveRoom, xdd0: np.ndarray, disturbance: Any = None) -> np.ndarray:
    """c_0 [m/s^2]: the bound on |xdd_o - d^| the floor assumes (module doc).

    ``disturbance``: the bound on |d^_i| to hold (``design.disturbance``); by default the
    observer's own clip, ``disturbance_bound``, which is an anti-windup limit and often far
    above what the model misses: a floor for the disturbance one expects says more.
    """
    if law.observer <= 0:
        return np.asarray(xdd0, float)
    d = law.disturbance_bound if disturbance is None else disturbance
    return np.asarray(xdd0, float) + np.broadcast_to(np.asarray(d, float), np.shape(xdd0))


@dataclass(frozen=True)
class Floor:
    """The certified floor of a drives law's room (module doc; units m/s^2).

    Attributes:
        s_min: the certified s (every state of the region leaves s* >= s_min).
        sampled: the smallest room the sampled states allow (an upper bound on s_min).
        kmax: the floor of k_max per axis that follows (:func:`kmax_floor`).
        centre: c_0; shape: w.
        binding_joint: the joint whose bound binds, in the box binding_box [rad].
    """

    s_min: float
    sampled: float
    kmax: np.ndarray
    centre: np.ndarray
    shape: np.ndarray
    binding_joint: int
    binding_box: np.ndarray
    plan: Plan
    certificate: Certificate
    spec: DesignSpec
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """design.json's content for a drives law."""
        reg, cert = self.plan.region, self.certificate
        return {
            "law": "drives",
            "room": {"certified_s_min_m_s2": self.s_min, "sampled_m_s2": self.sampled,
                     "tightness": self.s_min / self.sampled if self.sampled > 0 else None,
                     "kmax_floor_m_s2": self.kmax.tolist(),
                     "centre_bound_m_s2": self.centre.tolist(), "shape": self.shape.tolist()},
            "binding": {"joint": self.binding_joint + 1, "box_rad": self.binding_box.tolist()},
            "region": {"margin_m": reg.margin, "boxes": len(reg.boxes),
                       "boxes_certified": len(cert.boxes), "boxes_enclosed": cert.evaluated,
                       "boxes_pruned": cert.pruned, "bisection_rounds": cert.rounds,
                       "converged": cert.converged,
                       "joint_speed_max_rad_s": reg.qd_max.max(axis=0).tolist(),
                       "velocities": ("from max_speed" if self.spec.max_speed is not None
                                      else "from the law's own run")},
            "spec": {"margin_m": self.spec.margin, "utilisation": self.spec.utilisation,
                     "max_force_N": self.spec.max_force,
                     "friction_allowance_N_m": self.spec.friction_allowance,
                     "tolerance": self.spec.tolerance},
            "method": METHOD, "seconds": self.seconds,
        }  # fmt: skip


def certify_floor(robot: Any, p: Plan, law: DriveRoom, spec: DesignSpec,
                  progress: Callable[[str], None] | None = None) -> Floor:  # fmt: skip
    """The certified floor on a plan whose direction is (c_0, w) (:func:`centre_bound`).

    A floor of 0 or less is a result, not an error: it says where the reference's own torque
    may not fit (the binding joint and box), which is what the law then holds through.
    """
    t0 = time.perf_counter()
    cert = certify(robot, p.region, p.direction, spec.max_force, p.allowance, p.drives,
                   p.sampled_scale, spec.tolerance, np.inf, spec.max_boxes, progress)  # fmt: skip
    kb, jb = cert.binding
    # the plan's ratio is w / max(w): its scale is max(w) times the law's s
    unit = float(np.max(law.shape))
    s = float(cert.scale) / unit if np.isfinite(cert.scale) else float("-inf")
    return Floor(s_min=s, sampled=float(cert.sampled) / unit, kmax=kmax_floor(law, s),
                 centre=p.direction[0], shape=law.shape, binding_joint=int(jb),
                 binding_box=cert.boxes[kb], plan=p, certificate=cert, spec=spec,
                 seconds=time.perf_counter() - t0)  # fmt: skip


def coverage(f: Floor, res: Result) -> dict[str, Any]:
    """The floor's claim checked along a run of the law (module doc: its three assumptions).

    On the samples where all three hold, the law's own room s* (``res.room`` / w) must be at
    least s_min; and k_max at least the floor it implies up to the first sample that is not
    covered (after one, k_max may have fallen with the room and not yet risen back: it rises
    only after the law's dwell). The fractions say how much of the run the certificate covers.
    """
    inside = f.plan.region.holds(res.q, res.qd)
    force_ok = np.all(np.abs(res.force_sensed) <= f.spec.max_force, axis=1)
    centre = res.xdd_ref - res.disturbance
    centre_ok = np.all(np.abs(centre) <= f.centre * (1 + 1e-12), axis=1)
    covered = inside & force_ok & centre_ok
    s_run = res.room[:, 0] / f.shape[0]
    tol = 1e-9 * max(1.0, abs(f.s_min))
    s_cov = s_run[covered]
    before = np.cumprod(covered).astype(bool)  # the samples before the first uncovered one
    smallest = float(s_cov.min()) if s_cov.size else None
    return {
        "saturated": bool(res.saturated.any()),
        "states_inside_region": float(inside.mean()),
        "force_within_max_force": float(force_ok.mean()),
        "centre_within_bound": float(centre_ok.mean()),
        "covered": float(covered.mean()),
        "first_uncovered_s": None if covered.all() else float(res.t[~covered][0]),
        "smallest_room_covered_m_s2": smallest,
        "smallest_room_m_s2": float(s_run.min()),
        "room_at_least_s_min": bool(s_cov.size and smallest is not None
                                    and smallest >= f.s_min - tol),
        "kmax_at_least_floor": bool(before.any()
                                    and np.all(res.kmax[before] >= f.kmax * (1 - 1e-12))),
        "peak_current_A": np.abs(res.current).max(axis=0).tolist(),
        "peak_voltage_V": np.abs(res.voltage).max(axis=0).tolist(),
    }  # fmt: skip


__all__ = ["Floor", "centre_bound", "certify_floor", "coverage", "kmax_floor"]
