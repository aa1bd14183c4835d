"""Designing a_max from the drives: eq. (11)'s promise, certified over a region of states.

The paper chooses k_max from "the maximum acceleration a_max attainable by the robot, or at
least an estimation of this value from simulations", and leaves that step open. Here it is
computed: the largest a_max along a design direction (``DesignSpec.objective``) such that,
for every state of the region the closed loop can visit (:mod:`.region`) and every commanded
acceleration |a_i| <= a_max,i, the current and voltage the law asks of every drive stay within
the limits times ``utilisation`` (:mod:`.bounds`). The scale s is certified by branch and bound
over joint boxes with interval enclosures of the model (:mod:`.certify`), and compared with the
smallest scale the sampled states allow, which says how tight the certificate is. k_max then
follows from eq. (11) and v_0 from eq. (10)'s bound (docs/modelling.md §9).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from varigain._numerics import rounded
from varigain.control.gains import kmax_from_eq11
from varigain.design.bounds import Demand, Drives, currents, room, sampled, scale_limits
from varigain.design.certify import Certificate, certify
from varigain.design.region import Region, build_region
from varigain.errors import ConfigError
from varigain.robots import SerialChain
from varigain.tasks import AXES, POSE, PositionTask, task_on
from varigain.trajectories import Trajectory

#: The method, in words, for design.json and the summary.
METHOD = (
    "interval arithmetic on the model kernel (outward rounding) with branch and bound over "
    "joint boxes; the joint-speed bounds of the region per box"
)


@dataclass(frozen=True)
class DesignSpec:
    """The design's inputs (``[design]`` in a scenario; units SI).

    Attributes:
        margin: the region's half-width around the path and the start segment [m].
        utilisation: the fraction of each drive's current and voltage limits to stay within.
        max_speed: task speeds [m/s] per axis for the region's velocities; None: from a
            simulation (:mod:`.region`).
        max_force: the contact force [N] the drives must hold on every task axis at once.
        friction_allowance: extra torque [N m] per joint on top of the law's (the law has no
            friction term; this is a margin for a user who adds compensation or wants one).
        tolerance: the certificate stops refining once within this fraction of the samples.
        max_boxes: the box budget of the refinement (what it certifies then holds anyway).
        objective: "balanced" (a_max = xdd_0 + s (1, .., 1): the largest equal margin above
            xdd_0 on every axis, which maximises the smallest k_max of eq. 11) or "ratio"
            (a_max = s r with r the controller's own a_max: its shape kept, scaled).
    """

    margin: float = 0.03
    utilisation: float = 0.9
    max_speed: np.ndarray | None = None
    max_force: float = 10.0
    friction_allowance: float = 0.0
    tolerance: float = 0.05
    max_boxes: int = 20000
    objective: str = "balanced"

    def __post_init__(self) -> None:
        """Check the ranges, naming the key."""
        if not 0.0 < self.margin <= 0.5:
            raise ConfigError(f"design.margin must be in (0, 0.5] m; got {self.margin!r}")
        if not 0.0 < self.utilisation <= 1.0:
            raise ConfigError(f"design.utilisation must be in (0, 1]; got {self.utilisation!r}")
        if not (np.isfinite(self.max_force) and self.max_force >= 0):
            raise ConfigError(f"design.max_force must be a finite number >= 0 N; got "
                              f"{self.max_force!r}")  # fmt: skip
        if not (np.isfinite(self.friction_allowance) and self.friction_allowance >= 0):
            raise ConfigError(f"design.friction_allowance must be a finite number >= 0 N m; "
                              f"got {self.friction_allowance!r}")  # fmt: skip
        if self.objective not in ("balanced", "ratio"):
            raise ConfigError(f"design.objective must be one of balanced, ratio; got "
                              f"{self.objective!r}")  # fmt: skip
        if not 0.0 < self.tolerance < 1.0:
            raise ConfigError(f"design.tolerance must be in (0, 1); got {self.tolerance!r}")


@dataclass(frozen=True)
class Design:
    """The designed a_max with its certificate (units: m/s^2, A, V)."""

    a_max: np.ndarray
    k_max: np.ndarray
    v0: np.ndarray
    ratio: np.ndarray
    xdd0: np.ndarray
    scale: float  # the scale used: the certified one, or less (design's cap)
    certified_scale: float
    sampled_scale: float
    current: np.ndarray  # certified worst current per joint at a_max
    sampled_current: np.ndarray
    voltage: np.ndarray  # certified worst voltage per joint
    sampled_voltage: np.ndarray
    binding_joint: int
    binding_box: np.ndarray  # (n, 2) [rad]
    binding_state: np.ndarray  # the sampled state that binds, q [rad]
    condition: tuple[float, float]  # cond_F(J) over the samples: min, max
    region: Region
    certificate: Certificate
    spec: DesignSpec
    seconds: float
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """design.json's content."""
        reg = self.region
        return {
            "a_max_m_s2": self.a_max.tolist(), "k_max_m_s2": self.k_max.tolist(),
            "v0_m_s": self.v0.tolist(), "ratio": self.ratio.tolist(),
            "xdd0_m_s2": self.xdd0.tolist(),
            "scale": {"used": self.scale, "certified": self.certified_scale,
                      "sampled": self.sampled_scale,
                      "tightness": self.certified_scale / self.sampled_scale},
            "current_A": {"certified": self.current.tolist(),
                          "sampled": self.sampled_current.tolist()},
            "voltage_V": {"certified": self.voltage.tolist(),
                          "sampled": self.sampled_voltage.tolist()},
            "binding": {"joint": self.binding_joint + 1,
                        "box_rad": self.binding_box.tolist(),
                        "sampled_state_q_rad": self.binding_state.tolist()},
            "condition_number_J": {"min": self.condition[0], "max": self.condition[1]},
            "region": {"margin_m": reg.margin, "boxes": len(reg.boxes),
                       "boxes_certified": len(self.certificate.boxes),
                       "boxes_enclosed": self.certificate.evaluated,
                       "boxes_pruned": self.certificate.pruned,
                       "bisection_rounds": self.certificate.rounds,
                       "converged": self.certificate.converged,
                       "joint_speed_max_rad_s": reg.qd_max.max(axis=0).tolist(),
                       "velocities": ("from max_speed" if self.spec.max_speed is not None
                                      else "from the law's own runs"),
                       "coverage_points": reg.coverage_points, "widening": reg.widen},
            "spec": {"margin_m": self.spec.margin, "utilisation": self.spec.utilisation,
                     "max_force_N": self.spec.max_force,
                     "friction_allowance_N_m": self.spec.friction_allowance,
                     "tolerance": self.spec.tolerance},
            "method": METHOD, "seconds": self.seconds, **self.extra,
        }  # fmt: skip


#: Random points of the region's margin among the sampled states.
PROBE_SAMPLES = 2000


def _sample_states(
    region: Region, visited: tuple[np.ndarray, np.ndarray] | None, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """States to sample, each at random vertices of its box's joint-speed bound.

    The path and segment samples, up to PROBE_SAMPLES random points of the whole region (its
    margin included) and the visited states (thinned); and the visited states as they were.
    """
    rng = np.random.default_rng(seed)
    probe = region.q_probe[rng.permutation(len(region.q_probe))[:PROBE_SAMPLES]]
    q = np.concatenate([region.q_samples, probe])
    if visited is not None:
        vq, vqd = visited
        step = max(1, len(vq) // 2000)
        inside = region.contains(vq[::step])
        q = np.concatenate([q, vq[::step][inside]])
    box = region.which(q)
    reps = 4
    q = np.repeat(q, reps, axis=0)
    qd = rng.choice([-1.0, 1.0], size=q.shape) * region.qd_max[np.repeat(box, reps)]
    if visited is not None:
        q, qd = np.concatenate([q, vq[::step][inside]]), np.concatenate([qd, vqd[::step][inside]])
    return q, qd


@dataclass(frozen=True)
class Plan:
    """A design's region and samples, before the certificate.

    Attributes:
        region: the region (:mod:`.region`); direction: (a0, r), a_max = a0 + s r [m/s^2, -].
        drives: the limits the design holds the drives to; allowance: (n,) [N m].
        q, qd: (s, n) the sampled states [rad, rad/s]; demand: the law's demand there.
        sampled_scale: the largest s every sampled state allows (an upper bound on the
            certified one); sampled_state: the index of the state that binds.
    """

    region: Region
    direction: tuple[np.ndarray, np.ndarray]
    drives: Drives
    allowance: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    demand: Demand
    sampled_scale: float
    sampled_state: int


def plan(
    robot: SerialChain,
    trajectory: Trajectory,
    start: np.ndarray,
    horizon: float,
    branch: tuple[str, str],
    ratio: np.ndarray,
    xdd0: np.ndarray,
    spec: DesignSpec,
    visited: tuple[np.ndarray, np.ndarray] | None = None,
    around: np.ndarray | None = None,
    task: PositionTask | None = None,
) -> Plan:
    """The region of the module doc and its sampled scale.

    Args:
        robot: the controller's model, with its drives.
        trajectory, start, horizon, branch: the path, the start point [m], the horizon [s]
            and the inverse-kinematics branch (arm, elbow) of the region.
        ratio: a_max's shape across the axes for the "ratio" objective.
        xdd0: eq. (11)'s bound on |xdd_o| [m/s^2] (the path's peak, plus any impedance bound).
        spec: the design inputs; visited: (q, qd) of a simulation, for the region's
            velocities when ``spec.max_speed`` is None (None: the path's own speeds).
        around: the direction's offset a0 [m/s^2] whatever the objective, with ``ratio`` as
            given: the drives law's floor (:mod:`.floor`) certifies a box of shape ``ratio``
            around every feed-forward within ``around``.
        task: what the controller tracks; the design covers the tool point's position along
            all of the robot's workspace axes, as many as its joints (None: that task).
    """
    if robot.drives is None:
        raise ConfigError(
            f"robot {robot.name!r} has no drive data: there is nothing to design for"
        )
    task = task_on(robot) if task is None else task  # its own checks below name the design
    if task.kind == POSE:
        raise ConfigError(
            "design: designs a position task's a_max; a pose task's orientation rows are not "
            "covered yet (give a_max or kmax for them)"
        )
    if robot.dof != task.dimension:
        raise ConfigError(
            f"design: needs a square task (as many task axes as joints); {robot.name} has "
            f"{robot.dof} joints and {task.dimension} task axes"
        )
    if task.axes != robot.workspace_axes:
        raise ConfigError(
            f"design: covers the tool point along all the axes it moves along "
            f"({', '.join(AXES[a] for a in robot.workspace_axes)}); the task has "
            f"{', '.join(task.labels)}"
        )
    ratio = np.asarray(ratio, float) / np.max(ratio)
    if spec.objective == "balanced" and around is None:
        ratio = np.ones_like(ratio)
    offset = np.asarray(xdd0, float) if spec.objective == "balanced" else np.zeros_like(ratio)
    if around is not None:
        offset = np.asarray(around, float)
    region = build_region(robot, trajectory, start, horizon, branch[0], branch[1], spec.margin,
                          spec.max_speed, visited)  # fmt: skip
    drives = Drives.of(robot, spec.utilisation)
    allowance = np.full(robot.dof, spec.friction_allowance)
    q, qd = _sample_states(region, visited, seed=0)
    dem = sampled(robot, q, qd)
    short = room(dem, spec.max_force, allowance, drives, np.abs(qd))
    if (short < 0).any():
        k, j = np.unravel_index(int(np.argmin(short)), short.shape)
        need = (dem.b[k, j] + spec.max_force * dem.JT[k, j] + allowance[j]) / drives.gkm[j]
        budget = drives.current_budget(np.abs(qd[k]))[j]
        raise NoRoom(
            f"design: joint {j + 1}'s drive cannot hold the robot over the region: at "
            f"q = {rounded(q[k])} rad, qd = {rounded(qd[k])} rad/s it needs {need:.3g} A before "
            f"any commanded acceleration (gravity, velocity terms, {spec.max_force:g} N of "
            f"contact force), within a budget of {budget:.3g} A (design.utilisation = "
            f"{spec.utilisation:g} of the current and voltage limits); no a_max > 0 exists"
        )
    direction = (offset, ratio)
    limits = scale_limits(dem, direction, spec.max_force, allowance, drives, np.abs(qd))
    ks, _ = np.unravel_index(int(np.argmin(limits)), limits.shape)
    return Plan(region, direction, drives, allowance, q, qd, dem, float(limits.min()), int(ks))


class NoRoom(ConfigError):
    """The drives cannot even hold the robot over the region (no a_max > 0 exists)."""


def design(
    robot: SerialChain,
    p: Plan,
    kp: np.ndarray,
    xdd0: np.ndarray,
    spec: DesignSpec,
    cap: float = np.inf,
    progress: Callable[[str], None] | None = None,
    given: dict[str, np.ndarray] | None = None,
) -> Design:
    """The certified design on a plan's region.

    ``cap`` bounds the scale used (the design job's self-consistent scale: a faster a_max
    would move faster than the speeds the region was built from); the certificate then only
    needs to reach it, and boxes settle once their bound does. ``given``: other a_max [m/s^2]
    to judge on the same boxes, by name (e.g. the paper's): their certified and sampled worst
    current and voltage go into ``extra["given"][name]``.
    """
    t0 = time.perf_counter()
    offset, ratio = p.direction
    cert = certify(robot, p.region, p.direction, spec.max_force, p.allowance, p.drives,
                   p.sampled_scale, spec.tolerance, cap, spec.max_boxes, progress)  # fmt: skip
    if not cert.scale > 0:
        kb, jb = cert.binding
        why = ("det J may vanish there (a singularity)" if cert.demand.singular[kb] else
               "the enclosures leave no room")  # fmt: skip
        budget = ("" if cert.converged else
                  f"; the refinement stopped at design.max_boxes = {spec.max_boxes} after "
                  f"{cert.rounds} rounds (raise it, or narrow the region)")  # fmt: skip
        raise ConfigError(
            f"design: no a_max > 0 is certified over the region: joint {jb + 1} in the box "
            f"q in {rounded(cert.boxes[kb])} rad, where {why} (the samples allow a scale of "
            f"{cert.sampled:.3g}){budget}"
        )
    scale = min(cert.scale, cap)
    a_max = offset + scale * ratio
    bad = np.flatnonzero(a_max <= xdd0)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"design: the drives allow a_max = {rounded(a_max)} m/s^2, which on axis "
            f"{'xyz'[robot.workspace_axes[i]]} does not exceed xdd_0 = {xdd0[i]:.4g} m/s^2: "
            "eq. (11) has no positive k_max (a slower path, a smaller margin or stronger drives)"
        )
    kmax = kmax_from_eq11(a_max, xdd0)
    cur_cert = _worst(cert.demand, a_max, spec, p.allowance, p.drives, cert.qd_max)
    sq, sqd, sdem = cert.samples
    all_q, all_qd = np.concatenate([p.q, sq]), np.concatenate([p.qd, sqd])
    dem = Demand(*(np.concatenate([getattr(p.demand, f), getattr(sdem, f)])
                   for f in ("B", "b", "JT", "singular", "position", "spread")))  # fmt: skip
    limits = scale_limits(dem, p.direction, spec.max_force, p.allowance, p.drives,
                          np.abs(all_qd))  # fmt: skip
    ks = int(np.unravel_index(int(np.argmin(limits)), limits.shape)[0])
    cur_samp = _worst(dem, a_max, spec, p.allowance, p.drives, np.abs(all_qd))
    conds = [np.linalg.cond(robot.jacobian(qk), "fro") for qk in p.region.q_samples]
    extra: dict[str, Any] = {}
    for name, a in (given or {}).items():
        assert robot.drives is not None
        g_cert = _worst(cert.demand, a, spec, p.allowance, p.drives, cert.qd_max)
        g_samp = _worst(dem, a, spec, p.allowance, p.drives, np.abs(all_qd))
        extra.setdefault("given", {})[name] = {
            "a_max_m_s2": np.asarray(a, float).tolist(),
            "current_A": {"certified": g_cert[0].tolist(), "sampled": g_samp[0].tolist()},
            "voltage_V": {"certified": g_cert[1].tolist(), "sampled": g_samp[1].tolist()},
            "current_utilisation": {
                "certified": (g_cert[0] / robot.drives.current_limit).tolist(),
                "sampled": (g_samp[0] / robot.drives.current_limit).tolist(),
            },
        }
    return Design(
        a_max=a_max, k_max=kmax, v0=np.sqrt(kmax / np.asarray(kp, float)), ratio=ratio,
        xdd0=np.asarray(xdd0, float), scale=scale, certified_scale=cert.scale,
        sampled_scale=cert.sampled, current=cur_cert[0], sampled_current=cur_samp[0],
        voltage=cur_cert[1], sampled_voltage=cur_samp[1], binding_joint=cert.binding[1],
        binding_box=cert.boxes[cert.binding[0]], binding_state=all_q[ks],
        condition=(float(min(conds)), float(max(conds))), region=p.region, certificate=cert,
        spec=spec, seconds=time.perf_counter() - t0, extra=extra,
    )  # fmt: skip


def _worst(d: Demand, a_max: np.ndarray, spec: DesignSpec, allowance: np.ndarray,
           drives: Drives, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The worst current [A] and voltage [V] per joint over the states or boxes of ``d``."""
    amps = currents(d, a_max, spec.max_force, allowance, drives.gkm)
    volts = drives.resistance * amps + drives.gkm * qd
    return amps.max(axis=0), volts.max(axis=0)


__all__ = ["Design", "DesignSpec", "NoRoom", "Plan", "design", "plan"]
