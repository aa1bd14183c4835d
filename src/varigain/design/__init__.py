"""Designing a_max from the drives, certified over a region of states (:mod:`.a_max`).

The parts: :mod:`.region` (the states the closed loop can visit), :mod:`.interval` (interval
and mean-value arithmetic), :mod:`.bounds` (the drives' demand), :mod:`.certify` (branch and
bound), :mod:`.floor` (the k_p floor around the path) and :mod:`.a_max` (the design itself).
"""

from varigain.design.a_max import METHOD, Design, DesignSpec, NoRoom, Plan, design, plan

__all__ = ["METHOD", "Design", "DesignSpec", "NoRoom", "Plan", "design", "plan"]
