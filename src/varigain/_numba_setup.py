"""numba made to compile varigain's kernels faster and reload them only fresh, installed once.

Installed before any kernel compiles. Each speed-up keeps numba's results and is measured in
its own module: the inliner's copies (:mod:`._numba_inline`), the SSA and liveness passes
(:mod:`._numba_passes`) in linear time, each call's typing found once for its argument types
(:mod:`._numba_typing`), and no full garbage collection in the middle of a compile
(:mod:`._numba_gc`). The fifth is for correctness: a cached kernel checked against the whole
package's sources, not its own file's alone (:mod:`._numba_stamps`). The modules whose
kernels compile first import this one (:mod:`varigain._numerics`, :mod:`varigain.trajectories`).
"""

from __future__ import annotations

from varigain import _numba_gc, _numba_inline, _numba_passes, _numba_stamps, _numba_typing


def install() -> None:
    """Install the five in this process (each only once, and only on the numba it fits)."""
    _numba_inline.apply()
    _numba_passes.apply()
    _numba_typing.apply()
    _numba_gc.install()
    _numba_stamps.apply()
