"""A bundle of named tuples as one flat buffer, and compiled code that views it back.

A kernel called from Python at a high rate (the single step) cannot take named tuples of
arrays: numba unboxes every array on every call. So :func:`flatten` lays a bundle out in a
float64 buffer (and an int64 one for index arrays), one row of ``table`` per leaf field
(offset, then its dimensions), and :func:`unpacker` compiles a function that rebuilds the
very same named tuples as views of those buffers inside the kernel. Both walk the named
tuples' own fields and annotations (:data:`varigain.bundles.Vector` ..), so the layout is
never declared a second time: a new field of a bundle is laid out and viewed with no other
edit.

A leaf is an ``int``, a ``float`` or a ``bool`` (kept as a float64), or an array annotated
with its number of dimensions (and its dtype when not float64). A nested bundle may be given
in the place of the one its field declares (a system's :class:`~varigain.bundles.SystemData`
for an arm's :class:`~varigain.bundles.ChainData`): :func:`flatten` lays out the bundle it is
given, and :func:`unpacker` takes the same substitution (``swap``).
"""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba.extending import intrinsic

from varigain.jit.cache import load_generated

#: Rows of the table: offset, then up to three dimensions.
TABLE_COLUMNS = 4


@intrinsic
def c_layout(typingctx, array):  # noqa: ARG001 -- numba's signature for an intrinsic
    """``array`` typed as C-contiguous: for a view whose strides are C's by construction.

    A view made with ``as_strided`` is typed layout "A" whatever its strides, and a kernel
    that takes it compiles again for those types: the law, called by the loop with C arrays,
    compiled a second time for the single step's views. The array is the same struct in every
    layout; only its type changes, and the view gains the reference its caller now owns.
    """
    result = array.copy(layout="C")

    def codegen(context, builder, sig, args):
        context.nrt.incref(builder, sig.args[0], args[0])
        return args[0]

    return result(array), codegen


@dataclass(frozen=True)
class Leaf:
    """One field of a bundle as the buffers hold it.

    Attributes:
        path: the field names from the bundle down to it.
        kind: "int", "float", "bool", or "array".
        ndim: the array's number of dimensions (0 for a scalar).
        integer: the array lives in the int64 buffer.
    """

    path: tuple[str, ...]
    kind: str
    ndim: int = 0
    integer: bool = False


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)  # in the class's own module


def _is_bundle(hint: Any) -> bool:
    return isinstance(hint, type) and issubclass(hint, tuple) and hasattr(hint, "_fields")


Swap = dict[type, type]


def _field_types(cls: type, swap: Swap | None) -> dict[str, Any]:
    """``cls``'s fields' types, the nested bundles of ``swap``'s keys replaced by its values."""
    hints = _hints(cls)
    return {name: (swap or {}).get(hint, hint) for name, hint in hints.items()}


def leaves(cls: type, path: tuple[str, ...] = (), swap: Swap | None = None) -> list[Leaf]:
    """The leaf fields of named-tuple class ``cls``, depth first in field order.

    Args:
        cls: a named tuple of :mod:`varigain.bundles` (bundles may nest).
        path: the field names above ``cls`` (for the recursion and messages).
        swap: nested bundle classes to lay out in the place of those declared.
    """
    out: list[Leaf] = []
    hints = _field_types(cls, swap)
    for name in cls._fields:  # type: ignore[attr-defined]
        hint, here = hints[name], (*path, name)
        if hint in (int, float, bool):
            out.append(Leaf(here, hint.__name__))
        elif _is_bundle(hint):
            out.extend(leaves(hint, here, swap))
        elif typing.get_origin(hint) is typing.Annotated:
            _, ndim, *dtype = typing.get_args(hint)
            out.append(Leaf(here, "array", int(ndim), bool(dtype) and dtype[0] == np.int64))
        else:
            raise TypeError(f"{cls.__name__}.{name}: a flat bundle's field must be int, float, "
                            f"bool, a bundle or an annotated array; got {hint!r}")  # fmt: skip
    return out


@dataclass(frozen=True)
class Flat:
    """A bundle laid out flat (:func:`flatten`).

    Attributes:
        floats: the float64 buffer.
        ints: the int64 buffer (index arrays).
        table: (leaves, 4) int64: each leaf's offset in its buffer, then its dimensions.
        views: the bundle again, every array a view of the buffers (scalars as they were).
    """

    floats: np.ndarray
    ints: np.ndarray
    table: np.ndarray
    views: Any


def _get(bundle: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        bundle = getattr(bundle, name)
    return bundle


def flatten(bundle: NamedTuple) -> Flat:
    """``bundle``'s values copied into fresh buffers, with their table and views.

    Args:
        bundle: an instance of a named tuple of :mod:`varigain.bundles`; a nested bundle
            of another class than its field declares is laid out as it is
            (:func:`swaps`).
    """
    swap = swaps(bundle)
    found = leaves(type(bundle), swap=swap)
    values = [_get(bundle, leaf.path) for leaf in found]
    table = np.zeros((len(found), TABLE_COLUMNS), dtype=np.int64)
    sizes = {False: 0, True: 0}
    for k, (leaf, value) in enumerate(zip(found, values, strict=True)):
        shape = np.shape(value)
        if len(shape) != leaf.ndim:
            raise ValueError(f"{'.'.join(leaf.path)}: expected {leaf.ndim} dimensions; got "
                             f"shape {shape}")  # fmt: skip
        table[k, 0] = sizes[leaf.integer]
        table[k, 1 : 1 + len(shape)] = shape
        sizes[leaf.integer] += int(np.prod(shape)) if leaf.ndim else 1
    floats, ints = np.zeros(sizes[False]), np.zeros(sizes[True], dtype=np.int64)
    views: list[Any] = []
    for k, (leaf, value) in enumerate(zip(found, values, strict=True)):
        buf, start = (ints if leaf.integer else floats), int(table[k, 0])
        if leaf.ndim == 0:
            buf[start] = float(value)
            views.append(value)
            continue
        shape = tuple(int(d) for d in table[k, 1 : 1 + leaf.ndim])
        view = buf[start : start + int(np.prod(shape))].reshape(shape)
        view[...] = value
        views.append(view)
    return Flat(floats, ints, table, _rebuild(type(bundle), iter(views), swap))


def swaps(bundle: Any) -> Swap:
    """The nested bundles of ``bundle`` whose class is not the one their field declares."""
    out: Swap = {}
    for name, hint in _hints(type(bundle)).items():
        value = getattr(bundle, name)
        if _is_bundle(hint):
            if type(value) is not hint:
                out[hint] = type(value)
            out.update(swaps(value))
    return out


def _rebuild(cls: type, values: Any, swap: Swap) -> Any:
    hints = _field_types(cls, swap)
    parts = [_rebuild(hints[name], values, swap) if _is_bundle(hints[name]) else next(values)
             for name in cls._fields]  # type: ignore[attr-defined]  # fmt: skip
    return cls(*parts)


def unpack_source(cls: type, swap: Swap | None = None) -> str:
    """The source of a module whose compiled ``unpack(floats, ints, table)`` returns ``cls``.

    The module imports the named tuples from where they are defined.

    Args:
        cls: a named tuple of :mod:`varigain.bundles` (or of any importable module).
        swap: nested bundle classes in the place of those declared (as :func:`flatten` found).
    """
    found = iter(enumerate(leaves(cls, swap=swap)))

    def expression(c: type) -> str:
        hints, parts = _field_types(c, swap), []
        for name in c._fields:  # type: ignore[attr-defined]
            if _is_bundle(hints[name]):
                parts.append(expression(hints[name]))
                continue
            k, leaf = next(found)
            buf = "ints" if leaf.integer else "floats"
            parts.append({"int": f"int(floats[table[{k}, 0]])",
                          "float": f"floats[table[{k}, 0]]",
                          "bool": f"floats[table[{k}, 0]] != 0.0"}.get(
                              leaf.kind, f"_view{leaf.ndim}({buf}, table, {k})"))  # fmt: skip
        return f"{c.__name__}({', '.join(parts)})"

    modules: dict[str, set[str]] = {}
    for c in _bundles(cls, swap):
        modules.setdefault(c.__module__, set()).add(c.__name__)
    imports = "\n".join(f"from {mod} import {', '.join(sorted(names))}"
                        for mod, names in sorted(modules.items()))  # fmt: skip
    body = expression(cls)
    return f'''"""Written by varigain.sim.flat from {cls.__name__}: not to edit by hand."""

from numba import njit
from numpy.lib.stride_tricks import as_strided

from varigain.sim.flat import c_layout

{imports}


@njit(cache=True, inline="always")
def _view1(buf, table, k):
    o = table[k, 0]
    return buf[o : o + table[k, 1]]


# as_strided, not reshape: numba's reshape costs about 35 ns a view (measured: 58 reshaped
# views 2.3 us a call, 58 strided ones 0.46 us, an empty call 0.33 us)
@njit(cache=True, inline="always")
def _view2(buf, table, k):
    o, cols, size = table[k, 0], table[k, 2], buf.itemsize
    return c_layout(as_strided(buf[o:], shape=(table[k, 1], cols), strides=(cols * size, size)))


@njit(cache=True, inline="always")
def _view3(buf, table, k):
    o, rows, cols, size = table[k, 0], table[k, 2], table[k, 3], buf.itemsize
    return c_layout(as_strided(buf[o:], shape=(table[k, 1], rows, cols),
                               strides=(rows * cols * size, cols * size, size)))


@njit(cache=True, inline="always")
def unpack(floats, ints, table):
    """The {cls.__name__} whose leaves the table places in the buffers, as views."""
    return {body}
'''


def _bundles(cls: type, swap: Swap | None) -> list[type]:
    hints = _field_types(cls, swap)
    return [cls, *(b for name in cls._fields  # type: ignore[attr-defined]
                   if _is_bundle(hints[name]) for b in _bundles(hints[name], swap))]  # fmt: skip


def unpacker(cls: type, swap: Swap | None = None) -> Any:
    """The compiled ``unpack(floats, ints, table)`` of :func:`unpack_source` for ``cls``.

    Args:
        cls: a named tuple of :mod:`varigain.bundles`.
        swap: nested bundle classes in the place of those declared (:func:`swaps`).
    """
    stem = "_".join(
        ["flat", cls.__name__.lower(), *(v.__name__.lower() for v in (swap or {}).values())]
    )
    return load_generated(unpack_source(cls, swap), stem).unpack
