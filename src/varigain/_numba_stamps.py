"""numba's cache of varigain's own kernels checked against the whole package, not one file.

numba keeps a cached kernel as long as its own source file's stamp is unchanged. A kernel
also carries compiled copies of what it calls, so when a callee in another file changes, the
caller still loads its old code, old callee included. Measured with numba 0.68 on two cached
modules, ``g(x) = 2 f(x)`` in one and ``f(x) = x + 1`` in the other: after ``f`` became
``x + 100``, ``g(1.0)`` still gave 4.0 in a new process. In a source checkout, editing
:mod:`varigain.dynamics.kernels` thus left every cached caller in other files running the
old kinematics. The generic loop could not load at all once the law's generated module had a
new name ("No module named 'varigain_generated'").

:func:`apply` adds to the stamp of every kernel defined in a varigain file a digest of all
the package's ``.py`` files, computed once per process. An installed package does not change,
so nothing there recompiles more often than before; in a source checkout any edit recompiles
these kernels at their next call. The generated loop forms live outside the package, under
names that hold their own sources' digest (:mod:`varigain.jit.cache`), so this leaves them
alone.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from numba.core import caching

#: The packages whose files' kernels get the digest: varigain's own (a test adds its own).
ROOTS: list[Path] = [Path(__file__).resolve().parent]
_DIGESTS: dict[Path, str] = {}


def package_digest(root: Path) -> str:
    """SHA-256 of every ``.py`` file under ``root`` (their paths and texts), once per process."""
    found = _DIGESTS.get(root)
    if found is None:
        h = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode() + b"\0")
            h.update(path.read_bytes() + b"\0")
        found = _DIGESTS[root] = h.hexdigest()
    return found


def _root_of(py_file: str) -> Path | None:
    try:
        path = Path(py_file).resolve()
    except OSError:
        return None
    return next((root for root in ROOTS if path.is_relative_to(root)), None)


def apply() -> None:
    """Extend numba's source stamp so (once per process; idempotent)."""
    mixin = caching._SourceFileBackedLocatorMixin
    if getattr(mixin.get_source_stamp, "_varigain", False):
        return
    plain = mixin.get_source_stamp

    def get_source_stamp(self: Any) -> Any:
        stamp = plain(self)
        root = _root_of(self._py_file)
        return stamp if root is None else (stamp, package_digest(root))

    get_source_stamp._varigain = True  # type: ignore[attr-defined]
    mixin.get_source_stamp = get_source_stamp
