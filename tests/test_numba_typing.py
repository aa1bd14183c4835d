"""numba's call typing remembered per argument types (varigain._numba_typing): numba's answers."""

import operator

import numba
import pytest
from fresh_compile import chain_terms_compiled_afresh_match_the_cached_kernel
from numba import njit
from numba.core import errors, types
from numba.core.types import functions

from varigain import _numba_typing as typing_memo


def _text_times(x):
    """A call numba cannot type: str * float."""
    return "text" * x


def test_the_memo_is_in_place_for_the_numba_it_was_written_for():
    if not numba.__version__.startswith("0.68."):
        pytest.skip(f"numba {numba.__version__}: check numba_typing against its source")
    assert typing_memo.apply() is True
    assert functions.BaseFunction.get_call_type is not typing_memo.ORIGINAL["get_call_type"]


def test_every_signature_while_a_kernel_compiles_is_numbas_own(monkeypatch):
    """Each call's answer, remembered or found, against numba's search for the same call.

    The generic chain kernel compiled afresh: loops, branches, arrays, tuples and thousands
    of arithmetic calls, most of them answered from the memo; the signature and the
    implementation key lowering uses must be the search's, and the kernel's numbers the same.
    """
    if not typing_memo.apply():
        pytest.skip("numba_typing is not in place for this numba")
    remembered = functions.BaseFunction.get_call_type
    search = typing_memo.ORIGINAL["get_call_type"]
    calls = {"all": 0, "hits": 0}

    def both(self, context, args, kws):
        before = len(typing_memo._FOUND)
        ours = remembered(self, context, args, kws)
        calls["all"] += 1
        calls["hits"] += len(typing_memo._FOUND) == before
        impl = self._impl_keys[ours.args]
        self._impl_keys.pop(ours.args)  # the search must set it again by itself
        theirs = search(self, context, args, kws)
        assert ours == theirs and ours.return_type == theirs.return_type, (self, args)
        assert self._impl_keys[theirs.args] == impl
        return ours

    monkeypatch.setattr(functions.BaseFunction, "get_call_type", both)
    chain_terms_compiled_afresh_match_the_cached_kernel()
    assert calls["all"] >= 500 and calls["hits"] >= calls["all"] // 2, calls


def test_a_call_that_cannot_be_typed_is_refused_every_time_and_never_kept():
    if not typing_memo.apply():
        pytest.skip("numba_typing is not in place for this numba")

    size = len(typing_memo._FOUND)
    for _ in range(2):
        with pytest.raises(errors.TypingError, match="mul"):
            njit(_text_times)(1.5)
    kept = [args for callee, _, _, args, _ in list(typing_memo._FOUND)[size:]
            if callee.typing_key is operator.mul]  # fmt: skip
    assert not [a for a in kept if types.unliteral(a[0]) == types.unicode_type], kept


def test_numbas_messages_are_plain_text_unless_a_colour_scheme_is_chosen(monkeypatch):
    typing_memo.apply()

    with pytest.raises(errors.TypingError) as caught:
        njit(_text_times)(2.5)
    assert "\x1b[" not in str(caught.value) and "mul" in str(caught.value)
    scheme = errors.termcolor()
    monkeypatch.setenv("NUMBA_COLOR_SCHEME", "dark_bg")
    for name in typing_memo._MARKUPS:
        monkeypatch.delattr(scheme, name)  # the scheme's own methods again
    typing_memo.plain_messages()
    assert "\x1b[" in scheme.errmsg("words")  # the user's choice is left alone
