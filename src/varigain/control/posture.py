"""The posture a redundant arm holds in its task's null space, with saturating joint gains.

For an arm with more joints than task rows (n > m) the task leaves n - m joint motions free.
The law (:mod:`varigain.control.law`) fills them with the joint acceleration

    qdd_n = K_p,n(e_q) e_q + K_v,n(e_q, ed_q) ed_q,   e_q = q_n - q,  ed_q = -qd

projected by N = I - J# J, where J# is the dynamically consistent inverse: J N = 0, so the
projected term changes no task acceleration (tested to 1e-9). The gains are eqs. (7)-(10) per
joint, with k_p,n [1/s^2], k_max,n [rad/s^2] and v_0 = sqrt(k_max,n / k_p,n) [rad/s], so eq.
(11)'s bound holds for the posture too: |qdd_n,i| <= k_max,n,i + 2 sqrt(k_max,n,i) before the
projection. N is the projector that is orthogonal in the inertia metric (N^T M N = M N), so
the projection does not enlarge qdd_n's kinetic-energy norm, sqrt(qdd^T M qdd).

Both controllers of a comparison share the posture task: the comparison is of the task gains.
The posture q_n is the robot's ``posture`` where it has one, else the run's start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varigain.control.gains import SaturatingGains, saturating_gains
from varigain.errors import ConfigError

#: k_p,n [1/s^2]: small-error K_v,n = 2 sqrt(k_p,n) = 10 /s, the damping the self-motion had
#: before it held a posture; slow beside the task's k_p (180 /s^2 in the paper's Table 1), so
#: the posture never competes with the task for the drives.
DEFAULT_KP = 25.0
#: k_max,n [rad/s^2]: with eq. (11) the posture asks for at most 10 + 2 sqrt(10) = 16.3 rad/s^2
#: per joint before the projection.
DEFAULT_KMAX = 10.0


@dataclass(frozen=True)
class Posture:
    """The null-space posture task: gains per joint (scalars broadcast) and the target.

    Attributes:
        kp: k_p,n [1/s^2], one per joint or one for all.
        kmax: k_max,n [rad/s^2], one per joint or one for all.
        target: q_n [rad], shape (n,); None: the robot's posture, else the run's start.
    """

    kp: float | np.ndarray = DEFAULT_KP
    kmax: float | np.ndarray = DEFAULT_KMAX
    target: np.ndarray | None = None

    def gains(self, n: int) -> SaturatingGains:
        """The saturating gains of the n joints (3, n), eq. (11)'s v_0 per joint."""
        kp, kmax = (np.broadcast_to(np.asarray(v, dtype=float), (n,)) if np.ndim(v) == 0
                    else np.asarray(v, dtype=float) for v in (self.kp, self.kmax))  # fmt: skip
        for name, v in (("posture kp", kp), ("posture kmax", kmax)):
            if v.shape != (n,):
                raise ConfigError(f"{name} must have one value per joint ({n}); got {v.shape}")
        return saturating_gains(kp, kmax)

    def resolve(self, n: int, home: np.ndarray | None, q0: np.ndarray) -> np.ndarray:
        """q_n [rad]: the target, else ``home`` (the robot's posture), else the start q0."""
        chosen = self.target if self.target is not None else home if home is not None else q0
        q_n = np.array(chosen, dtype=float).reshape(-1)
        if q_n.shape != (n,) or not np.all(np.isfinite(q_n)):
            raise ConfigError(f"the posture must be {n} finite joint angles [rad]; got {chosen!r}")
        return q_n
