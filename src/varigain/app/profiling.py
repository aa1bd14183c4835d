"""``--profile``: where a command's time goes, measured while it runs.

Each progress line gets the seconds since the command started, and the command ends with a
short account: its wall time; the CPU time of this process and of the processes it forked
and has waited for (the loop compiled ahead, the checks run apart, the figures' workers),
and so how many cores it kept busy; what numba compiled in this process (each top-level
compile with its seconds, a kernel's callees within its own; a form loaded from numba's
cache is not a compile); and how long this process waited for a loop form compiled in
another (:func:`varigain.sim.forms.wait_elsewhere`). Nothing here starts a thread: one more
thread would keep the checks from running in processes of their own
(:func:`varigain.app.background.can_fork`).
"""

from __future__ import annotations

import os
import time
from typing import Any

from numba.core import event

#: How many of the longest compiles the account names.
LONGEST = 5


class Profile:
    """The measurements of one command, from its creation to :meth:`account`."""

    def __init__(self) -> None:
        """Start the clock and the count of numba's compiles in this process."""
        from varigain.sim import forms

        self.start = time.perf_counter()
        self.cpu = _cpu()
        self.waited = forms.waited_elsewhere()
        self._listener = _Listener()
        event.register("numba:compile", self._listener)

    def stamp(self, text: str) -> str:
        """``text`` after the seconds since the start."""
        return f"{time.perf_counter() - self.start:7.1f} s  {text}"

    def account(self) -> list[str]:
        """The account's lines; stops counting compiles."""
        from varigain.sim import forms

        event.unregister("numba:compile", self._listener)
        wall = time.perf_counter() - self.start
        own, children = (now - then for now, then in zip(_cpu(), self.cpu, strict=True))
        compiles = self._listener.compiles
        compiled = sum(seconds for _, seconds in compiles)
        waited = forms.waited_elsewhere() - self.waited
        lines = [
            f"profile: {wall:.1f} s wall; CPU {own:.1f} s in this process and {children:.1f} s "
            f"in the processes it forked, {(own + children) / wall:.2f} of "
            f"{os.cpu_count() or 1} cores on average",
            f"  numba compiled {len(compiles)} kernel(s) in this process in {compiled:.1f} s"
            + ("" if not compiles else ", the longest:"),
        ]
        for name, seconds in sorted(compiles, key=lambda c: -c[1])[:LONGEST]:
            lines.append(f"    {seconds:6.1f} s  {name}")
        if waited >= 0.05:  # shown to a tenth of a second
            lines.append(f"  waited {waited:.1f} s for the loop compiled ahead in another process")
        return lines


class _Listener(event.Listener):
    """numba's compile events: the top-level compiles' names and seconds."""

    def __init__(self) -> None:
        self.compiles: list[tuple[str, float]] = []
        self._open: list[float] = []  # numba compiles under one lock: open compiles nest

    def on_start(self, ev: Any) -> None:
        self._open.append(time.perf_counter())

    def on_end(self, ev: Any) -> None:
        began = self._open.pop()
        if not self._open:
            func = ev.data["dispatcher"].py_func
            self.compiles.append((f"{func.__module__}.{func.__qualname__}",
                                  time.perf_counter() - began))  # fmt: skip


def _cpu() -> tuple[float, float]:
    """CPU seconds (user and system) of this process, and of its children waited for."""
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system
