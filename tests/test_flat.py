"""Bundles laid out flat (varigain.sim.flat): derived from the named tuples, and exact."""

from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from varigain.bundles import Indices, Matrix, Stack, StepData, Vector
from varigain.sim import flat


class Inner(NamedTuple):
    """A nested bundle with every kind of leaf."""

    count: int
    gain: float
    on: bool
    rows: Indices
    v: Vector


class Outer(NamedTuple):
    """A bundle declared here, that nothing in varigain knows: its layout is derived."""

    m: Matrix
    inner: Inner
    s: Stack
    scale: float


def _outer():
    return Outer(np.arange(6.0).reshape(2, 3), Inner(3, 0.25, True, np.array([2, 0, 1]),
                                                       np.array([1.5, -2.0])),
                 np.arange(24.0).reshape(2, 3, 4), -7.0)  # fmt: skip


def _leaves_equal(a, b):
    for x, y in zip(a, b, strict=True):
        if isinstance(x, tuple):
            _leaves_equal(x, y)
        else:
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True), (x, y)
            assert type(x) is type(y) or isinstance(x, np.ndarray)


def test_a_new_bundle_is_laid_out_and_viewed_back_with_no_other_declaration():
    """What a new field of a bundle costs: the field. The compiled views equal the values and
    write into the same buffers as the Python views."""
    value = _outer()
    laid = flat.flatten(value)
    _leaves_equal(laid.views, value)
    assert laid.floats.size == 6 + 1 + 1 + 1 + 2 + 24 + 1 and laid.ints.size == 3
    unpack = flat.unpacker(Outer)

    @njit
    def poke(floats, ints, table):
        b = unpack(floats, ints, table)
        b.s[1, 2, 3] = -1.0
        b.inner.v[0] = 9.0
        return b.inner.count, b.inner.gain, b.inner.on, b.inner.rows.sum(), b.m[1, 2], b.scale

    assert poke(laid.floats, laid.ints, laid.table) == (3, 0.25, True, 3, 5.0, -7.0)
    assert laid.views.s[1, 2, 3] == -1.0 and laid.views.inner.v[0] == 9.0


class Other(NamedTuple):
    """Another bundle, given in the place of Inner (as a system's data for a chain's)."""

    w: Matrix
    k: float


def test_a_nested_bundle_of_another_class_is_laid_out_as_given():
    value = Outer(np.zeros((2, 3)), Other(np.arange(4.0).reshape(2, 2), 2.5), np.zeros((1, 1, 1)),
                  1.0)  # fmt: skip
    laid = flat.flatten(value)
    assert flat.swaps(value) == {Inner: Other}
    _leaves_equal(laid.views, value)
    unpack = flat.unpacker(Outer, {Inner: Other})

    @njit
    def read(floats, ints, table):
        b = unpack(floats, ints, table)
        return b.inner.w[1, 0], b.inner.k, b.scale

    assert read(laid.floats, laid.ints, laid.table) == (2.0, 2.5, 1.0)


def test_a_field_without_its_dimensions_is_refused_by_name():
    class Bare(NamedTuple):
        x: np.ndarray

    with pytest.raises(TypeError, match=r"Bare\.x: a flat bundle's field must be .*annotated"):
        flat.leaves(Bare)


def test_the_steps_bundle_round_trips_through_its_buffers(paper):
    """The single step's data are the loop's own bundles, every leaf as built."""
    from varigain.sim.step import step_data

    c = paper.controllers[-1]
    data = step_data(paper.robot, c, paper.trajectory, paper.settings.control_period,
                     paper.q0)  # fmt: skip
    laid = flat.flatten(data)
    _leaves_equal(laid.views, data)
    names = {".".join(leaf.path) for leaf in flat.leaves(StepData)}
    assert {"control.law.governor_margin", "control.task.rows", "work.rule"} <= names


def test_the_compiled_views_are_typed_c_contiguous_and_hold_their_buffer():
    """``as_strided`` types a view layout "A" whatever its strides; the views are typed "C"
    (their strides are C's by construction), the types the loop gives the kernels both call.
    A view holds a reference of its own: it outlives the function that made its buffer, and
    the buffer is freed with the last view (numba's allocation counts)."""
    from numba.core.runtime import _nrt_python, rtsys
    from numpy.lib.stride_tricks import as_strided

    laid = flat.flatten(_outer())
    unpack = flat.unpacker(Outer)

    @njit
    def views(floats, ints, table):
        b = unpack(floats, ints, table)
        return b.m, b.s, b.inner.v

    m, s, v = views(laid.floats, laid.ints, laid.table)
    assert [t.layout for t in views.nopython_signatures[0].return_type] == ["C", "C", "C"]
    assert np.array_equal(m, _outer().m) and np.array_equal(s, _outer().s)

    @njit
    def made_here():
        buf = np.arange(24.0)
        return flat.c_layout(as_strided(buf, shape=(4, 6), strides=(48, 8)))

    made_here()
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        view = made_here()
        held = rtsys.get_allocation_stats()
        assert np.array_equal(view, np.arange(24.0).reshape(4, 6))
        del view
        after = rtsys.get_allocation_stats()
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()
    assert held.alloc - held.free == before.alloc - before.free + 1  # the buffer, alive
    assert after.alloc - after.free == before.alloc - before.free  # freed with the view
