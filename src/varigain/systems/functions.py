"""A user's model functions: found in a file, compiled by numba, registered for the loop.

A system is written as four plain Python functions that fill arrays given to them (the
signatures are :data:`SIGNATURES`). varigain compiles each with numba (not cached: numba would
write its cache beside the user's file), and the loop compiled for the system calls the
compiled ones. That loop is cached (:mod:`varigain.jit.cache`) under a digest of the files the
functions come from, so an edited model never runs stale code.

Loading a model runs its file: it is code, as a scenario's ``[system]`` table says.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import marshal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from numba import njit

from varigain.errors import ModelError

#: The functions of a system and how they are called: p is the parameter vector, q and qd the
#: coordinates and their rates; each fills the arrays after them in place.
SIGNATURES = {
    "inertia": "inertia(p, q, M)",  # M(q), (n, n), symmetric positive definite
    "bias": "bias(p, q, qd, h)",  # h(q, qd), (n,): Coriolis, centrifugal, gravity, springs
    "actuation": "actuation(p, q, G)",  # G(q), (n, n), invertible: M qdd + h = G u
    "output": "output(p, q, qd, y, J, jdqd)",  # y = phi(q), J = dphi/dq, Jdot qd
}
#: The functions a system must have; without ``actuation``, G is the identity.
REQUIRED = ("inertia", "bias", "output")


@dataclass(frozen=True, eq=False)
class Functions:
    """A system's functions: each as written (``python``) and compiled (``compiled``).

    Attributes:
        python: name -> the function as the user wrote it (for the checks and SciPy's run).
        compiled: name -> numba's dispatcher of it.
        digest: a digest of the source files (or code) the functions come from.
        origin: where they come from, for messages ("maglev.py").
    """

    python: dict[str, Callable[..., Any]]
    compiled: dict[str, Any]
    digest: str
    origin: str

    @property
    def actuated(self) -> bool:
        """True when the system has an actuation map G(q) (else G = I)."""
        return "actuation" in self.python


def functions_of(given: dict[str, Callable[..., Any] | None], origin: str) -> Functions:
    """The system's functions from ``given`` (name -> function or None), compiled and registered.

    Args:
        given: the functions of :data:`SIGNATURES` by name; ``actuation`` may be None.
        origin: where they come from, for messages.

    Raises:
        ModelError: a required function is missing, or one is not a function.
    """
    python: dict[str, Callable[..., Any]] = {}
    for name, fn in given.items():
        if name not in SIGNATURES:
            raise ModelError(f"{origin}: unknown model function {name!r}; a system has "
                             f"{', '.join(SIGNATURES)}")  # fmt: skip
        if fn is None:
            continue
        py = getattr(fn, "py_func", fn)  # a numba dispatcher: what it compiles
        if not inspect.isfunction(py):
            raise ModelError(f"{origin}: {name} must be a function {SIGNATURES[name]}; got "
                             f"{type(fn).__name__}")  # fmt: skip
        python[name] = py
    missing = [name for name in REQUIRED if name not in python]
    if missing:
        raise ModelError(f"{origin}: the model has no {', '.join(missing)} function; a system "
                         f"needs {', '.join(SIGNATURES[n] for n in REQUIRED)} (and optionally "
                         f"{SIGNATURES['actuation']})")  # fmt: skip
    compiled = {name: njit(fastmath=False)(fn) for name, fn in python.items()}
    digest = _digest(python)
    functions = Functions(python, compiled, digest, origin)
    with _LOCK:
        _REGISTERED.setdefault(digest, functions)
        return _REGISTERED[digest]


def load_file(path: Path, names: dict[str, str | None] | None = None) -> Functions:
    """The functions of the Python file ``path``, compiled and registered.

    Runs the file as a module of its own (its name is a digest of its text, so two files of
    the same name never meet).

    Args:
        path: the model file.
        names: role (:data:`SIGNATURES`' keys) -> the function's name in the file; a role not
            given is looked up by its own name (``actuation`` only if the file has it).

    Raises:
        ModelError: the file cannot be read or run, or lacks a named function.
    """
    roles = dict(names or {})
    for role in SIGNATURES:
        roles.setdefault(role, role if role in REQUIRED else None)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelError(f"cannot read the model file {path.name}: {exc.strerror}") from None
    module_name = "varigain_model_" + hashlib.sha256(text.encode()).hexdigest()[:16]
    with _LOCK:
        module = sys.modules.get(module_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(module_name, path)
            if spec is None or spec.loader is None:
                raise ModelError(f"the model file {path.name} is not a Python file")
            module = importlib.util.module_from_spec(spec)
            try:
                spec.loader.exec_module(module)
            except Exception as exc:  # noqa: BLE001 -- any failure of the user's code
                raise ModelError(f"the model file {path.name} failed as it was run: "
                                 f"{type(exc).__name__}: {exc}") from None  # fmt: skip
            # the file's own plain functions compiled too (lazily), so that a model function
            # may call helpers of its file as written; the module is varigain's own copy
            for attr, value in list(vars(module).items()):
                if inspect.isfunction(value) and value.__module__ == module_name:
                    setattr(module, attr, njit(value))
            sys.modules[module_name] = module
    given: dict[str, Callable[..., Any] | None] = {}
    for role, name in roles.items():
        if name is None:
            given[role] = getattr(module, role, None) if role == "actuation" else None
            continue
        if not hasattr(module, name):
            raise ModelError(f"the model file {path.name} has no function {name!r} (the "
                             f"system's {SIGNATURES[role]})")  # fmt: skip
        given[role] = getattr(module, name)
    return functions_of(given, path.name)


def registered(digest: str) -> Functions:
    """The functions registered under ``digest``: what a system's compiled loop calls."""
    with _LOCK:
        return _REGISTERED[digest]


_REGISTERED: dict[str, Functions] = {}
_LOCK = threading.RLock()


def _digest(python: dict[str, Callable[..., Any]]) -> str:
    """A digest of the functions' names and of the source files they come from.

    The whole file, not the function alone: a helper it calls lives there too. A function
    without a file (typed at a prompt) counts by its compiled code and constants.
    """
    h = hashlib.sha256()
    files: set[str] = set()
    for name in sorted(python):
        fn = python[name]
        h.update(f"{name}={fn.__module__}.{fn.__qualname__};".encode())
        try:
            files.add(inspect.getfile(fn))
        except TypeError:
            h.update(marshal.dumps(fn.__code__))
    for file in sorted(files):
        try:
            h.update(Path(file).read_bytes())
        except OSError:
            for fn in python.values():
                h.update(marshal.dumps(fn.__code__))
    return h.hexdigest()
