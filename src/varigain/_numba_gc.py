"""Python's full garbage collections held off while numba compiles (a new loop form in 0.8x).

While numba compiles a function it builds a large heap of objects (IR, types, LLVM values:
1.9 million of them stay alive through the paper's loop form). CPython runs a full collection
(its oldest generation) whenever the objects that survived the younger ones have grown by a
quarter, and each full collection walks every object of the process: a compile keeps that
growth going, so the compile pays for full collections again and again. Measured on this
project's 2-core machine with cold caches:

* the paper PUMA's loop form, twice each, interleaved: 16.0-16.2 s with full collections,
  12.6-12.9 s without, at 476 MB of peak memory against 423 MB;
* the Panda's, once each: 25.4 s against 19.7 s, at 595 MB against 478 MB.

The younger generations are still collected, so the cycles numba leaves behind are freed as
before; with the collector off altogether the compiles were no faster, and took 135 MB (PUMA)
and 245 MB (Panda) more. :func:`install` registers a listener of numba's compile events:
the outermost compile raises the oldest generation's threshold out of reach, and its end
(also when it fails) puts the thresholds back as they were.
"""

from __future__ import annotations

import gc
from typing import Any

from numba.core import event

#: The oldest generation's threshold while numba compiles: never reached.
HELD_OFF = 1 << 30


class _HoldOff(event.Listener):
    """Full collections held off from the outermost compile's start to its end."""

    def __init__(self) -> None:
        self.depth = 0  # numba compiles under one lock: open compiles nest
        self.saved: tuple[int, int, int] | None = None

    def on_start(self, ev: Any) -> None:
        self.depth += 1
        if self.depth == 1:
            self.saved = gc.get_threshold()
            gc.set_threshold(self.saved[0], self.saved[1], HELD_OFF)

    def on_end(self, ev: Any) -> None:
        self.depth -= 1
        if self.depth == 0 and self.saved is not None:
            gc.set_threshold(*self.saved)
            self.saved = None


_INSTALLED: list[_HoldOff] = []


def install() -> None:
    """Hold off full collections during every numba compile of this process (once)."""
    if not _INSTALLED:
        listener = _HoldOff()
        event.register("numba:compile", listener)
        _INSTALLED.append(listener)
