"""A run's sampling and guards (:class:`Settings`), and the memory a run may use."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from varigain.errors import ConfigError

#: Bound on Runge-Kutta steps per control period, which keeps a run's time finite.
MAX_SUBSTEPS = 10_000
#: A joint speed above this [rad/s] is taken as divergence (about 10,000 rpm at the link; no
#: arm comes near it), so an exploding state is reported as such, not as the joint limit it
#: crosses on the way. ``Settings.max_joint_speed`` changes it.
MAX_JOINT_SPEED = 1e3
#: Default memory budget of a run: this fraction of the machine's physical memory.
MEMORY_FRACTION = 0.5


def physical_memory() -> int:
    """The machine's physical memory [bytes] (8 GiB when the system does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return 8 * 2**30


@dataclass(frozen=True)
class Settings:
    """Sampling and guards.

    Attributes:
        horizon: simulated time [s].
        control_period: controller sample time dt [s].
        plant_substeps: Runge-Kutta 4 steps per control period [-].
        max_condition: stop when the Frobenius condition number of J exceeds this [-].
        joint_limit_guard: stop when a joint leaves its limits.
        max_joint_speed: stop, as diverged, when a joint's speed exceeds this [rad/s].
        max_memory_gb: memory budget of a run [GB]; None: half the physical memory.
    """

    horizon: float = 20.0
    control_period: float = 1e-3
    plant_substeps: int = 1
    max_condition: float = 1e6
    joint_limit_guard: bool = True
    max_joint_speed: float = MAX_JOINT_SPEED
    max_memory_gb: float | None = None

    def __post_init__(self) -> None:
        """Validate: positive finite times, a whole number of samples, substeps >= 1."""
        for name in ("horizon", "control_period", "max_condition", "max_joint_speed"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a finite number > 0; got {value!r}")
        if self.max_memory_gb is not None and not (
            np.isfinite(self.max_memory_gb) and self.max_memory_gb > 0
        ):
            raise ConfigError(
                f"max_memory_gb must be a finite number > 0; got {self.max_memory_gb!r}"
            )
        if (
            int(self.plant_substeps) != self.plant_substeps
            or not 1 <= self.plant_substeps <= MAX_SUBSTEPS
        ):
            raise ConfigError(
                f"plant_substeps must be an integer from 1 to {MAX_SUBSTEPS}; "
                f"got {self.plant_substeps!r}"
            )
        steps = self.horizon / self.control_period
        if not steps < 1e15:  # beyond any memory; also keeps round() and int() exact
            raise ConfigError(
                f"horizon / control_period must be a number of samples that fits in memory; "
                f"got {self.horizon!r} s / {self.control_period!r} s = {steps:.3g}"
            )
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ConfigError(
                f"horizon must be a whole number of control periods; got horizon = "
                f"{self.horizon!r} s and control_period = {self.control_period!r} s"
            )

    @property
    def memory_budget(self) -> float:
        """Bytes a run may use: ``max_memory_gb``, else half the physical memory."""
        if self.max_memory_gb is not None:
            return float(self.max_memory_gb) * 1e9
        return MEMORY_FRACTION * physical_memory()

    @property
    def steps(self) -> int:
        """Number of control periods in the horizon."""
        return int(round(self.horizon / self.control_period))
