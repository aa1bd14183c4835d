"""Numbers and axes in the words of the reports: one format for every table and sentence."""

from __future__ import annotations

import math
from typing import Any

from varigain.scenario import Experiment


def axes(exp: Experiment) -> str:
    """'(x, y, z)' for the task axes of the experiment's robot (a pose's: rx, ry, rz too)."""
    return "(" + ", ".join(exp.task.labels) + ")"


def fmt(v: Any, unit_scale: float = 1.0, digits: int = 3) -> str:
    """``v`` times ``unit_scale`` to ``digits`` significant digits.

    "never" for None (a time that never came), "failed" for NaN (a run that failed).
    """
    if v is None:
        return "never"
    if isinstance(v, float) and math.isnan(v):
        return "failed"
    return f"{v * unit_scale:.{digits}g}"


def vec(values: list[Any], scale: float = 1.0, digits: int = 3) -> str:
    """:func:`fmt` of each value, comma-separated."""
    return ", ".join(fmt(v, scale, digits) for v in values)
