"""numba's typing of a call to a built-in function, remembered for the arguments' types.

numba types each call in a function by asking the callee's type for a signature
(``BaseFunction.get_call_type``), and that tries the function's templates in order until one
matches. ``operator.mul`` has dozens of templates (numbers, arrays through NumPy's ufunc
loops, tuples, lists, strings, ...); the ones that fail build an error message each, with
colour markup. Nothing is remembered between two calls with the same types, so the generated
straight-line terms (thousands of ``a * b`` on two floats) pay the whole search every time:
the paper's PUMA loop form asks 10,347 times for 289 different calls.

A signature is a function of the callee's type (its templates are part of it: a function
that gains templates is another type), the typing context, the target and the arguments'
types (literal values included, keyword arguments too): the search over the same templates
with the same types finds the same one. So the first signature found is kept under exactly
that key and returned again, and with it the implementation key that the search records on
the callee's type for lowering. A search that fails is not kept: it runs (and raises) again.

numba also builds an error for every float constant (typing and lowering ask for a literal first,
and a float has none) and for every template that does not match, each message wrapped in
terminal markup through colorama: 92,204 markups in the Panda's loop form, 3.7 s of its
compile under the profiler. Unless the user chose a colour scheme (``NUMBA_COLOR_SCHEME``),
:func:`apply` makes numba's messages plain text, as its own switch
``NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING`` does: the same words, without the escape codes
for bold.

Measured on this project's 2-core machine, the loop form compiled in a new process with cold
caches, this module's two changes against numba as it is, interleaved: the paper's PUMA
15.7-19.2 s against 20.6-24.4 s (one pair 23.0 s each, in a noisy hour), the Panda's
25.1-26.2 s against 35.8-36.5 s; the search alone, on the PUMA, 16.0-16.3 s against
18.8-18.9 s.

:func:`apply` installs this when the installed numba's function is the one it was written
against (its source compared); otherwise numba is left as it is. The tests compare every
answer with numba's own search on a kernel's compile.
"""

from __future__ import annotations

import os
from typing import Any

from varigain._numba_passes import source_digest

#: sha256 of the source of numba 0.68's ``BaseFunction.get_call_type``.
_GET_CALL_TYPE = "6559c167bfc0ad36ab4af049ed2f2b9ddc28ce1eedbc2e3462b69b62079e850e"

_APPLIED: list[bool] = []
#: numba's own search, kept for the tests that compare it with the remembered one.
ORIGINAL: dict[str, Any] = {}
#: (callee type, context, target, argument types, keyword types) -> (signature, impl key)
_FOUND: dict[tuple[Any, ...], tuple[Any, Any]] = {}


def _make_get_call_type(search: Any, local_target: Any) -> Any:
    def get_call_type(self: Any, context: Any, args: Any, kws: Any) -> Any:
        """``BaseFunction.get_call_type``, its first answer for these types kept."""
        try:
            key = (self, context, local_target(context), tuple(args), tuple(sorted(kws.items())))
            found = _FOUND.get(key)
        except TypeError:  # a type that cannot be hashed: numba's search, every time
            return search(self, context, args, kws)
        if found is not None:
            sig, impl = found
            self._impl_keys[sig.args] = impl  # as the search sets it, for lowering
            return sig
        sig = search(self, context, args, kws)
        if sig is not None:
            _FOUND[key] = (sig, self._impl_keys[sig.args])
        return sig

    return get_call_type


#: The colour scheme's methods that wrap a message in markup.
_MARKUPS = ("code", "errmsg", "filename", "indicate", "highlight", "reset")


def _plain(msg: str) -> str:
    return msg


def plain_messages() -> None:
    """Make numba's messages plain text, unless ``NUMBA_COLOR_SCHEME`` asks for it."""
    from numba.core import errors

    if "NUMBA_COLOR_SCHEME" not in os.environ:
        scheme = errors.termcolor()  # one instance, which numba's modules keep
        for name in _MARKUPS:
            setattr(scheme, name, _plain)


def apply() -> bool:
    """Install the remembered search once per process; True when it is in place.

    numba's messages are made plain (:func:`plain_messages`) whatever its version.
    """
    if _APPLIED:
        return _APPLIED[0]
    plain_messages()
    from numba.core.target_extension import get_local_target
    from numba.core.types import functions

    search = functions.BaseFunction.get_call_type
    try:
        same = source_digest(search) == _GET_CALL_TYPE
    except (OSError, TypeError):  # no source to read (a frozen install): leave numba alone
        same = False
    if not same:
        _APPLIED.append(False)
        return False
    ORIGINAL["get_call_type"] = search
    remembered = _make_get_call_type(search, get_local_target)
    functions.BaseFunction.get_call_type = remembered  # type: ignore[method-assign]
    _APPLIED.append(True)
    return True
