"""The inliner's linear-time copy (varigain._numba_inline): in place, and the same code."""

import numba
import numpy as np
import pytest
from numba import njit
from numba.core import inline_closurecall

from varigain import _numba_inline as numba_inline


@njit(inline="always")
def _leaf(x, k):
    s = 0.0
    for i in range(k):  # blocks of its own: the copy runs over several
        s += x[i] * x[i] if x[i] > 0.0 else -x[i]
    return s


@njit(inline="always")
def _middle(x, k):
    a = _leaf(x, k)
    b = _leaf(x[::-1], k)
    return a - 2.0 * b if a > b else a + b


def _outer(x):
    return _middle(x, 3) + _middle(x, x.shape[0]) * _leaf(x, 2)


def test_the_patch_is_in_place_for_the_numba_it_was_written_for():
    """Numba 0.68's inliner is the one rewritten; on another version the test says so."""
    if not numba.__version__.startswith("0.68."):
        pytest.skip(f"numba {numba.__version__}: check numba_inline's rewrite against its source")
    assert numba_inline.apply() is True
    assert inline_closurecall.InlineWorker.inline_ir.__code__.co_filename == (
        inline_closurecall.__file__
    )
    nested = [c for c in inline_closurecall.InlineWorker.inline_ir.__code__.co_consts
              if hasattr(c, "co_varnames") and c.co_name == "copy_ir"]  # fmt: skip
    assert len(nested) == 1 and "memo" in nested[0].co_varnames


def test_nested_inlining_compiles_the_same_function_as_numbas_own_inliner():
    """The same IR, so the same results and the same number of IR statements."""
    patched = inline_closurecall.InlineWorker.inline_ir
    x = np.array([0.5, -1.25, 2.0, -0.125, 3.5])
    runs = {}
    for name, inliner in (("numba's", numba_inline._ORIGINAL[0]), ("patched", patched)):
        inline_closurecall.InlineWorker.inline_ir = inliner
        try:
            f = njit(_outer)
            value = f(x)
        finally:
            inline_closurecall.InlineWorker.inline_ir = patched
        (ir,) = f.overloads.values()
        runs[name] = (value, sum(len(b.body) for b in ir.type_annotation.blocks.values()))
    assert runs["patched"] == runs["numba's"]
    assert runs["patched"][0] == _outer(x)  # the helpers called out of line, from Python
