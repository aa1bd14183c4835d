"""Full garbage collections are held off while numba compiles, and only then."""

import gc

import pytest
from numba import njit
from numba.core import event
from numba.core.errors import TypingError

from varigain import _numba_gc


class _Seen(event.Listener):
    """The collector's thresholds at each compile's start, from inside the compile."""

    def __init__(self):
        self.thresholds = []

    def on_start(self, ev):
        self.thresholds.append(gc.get_threshold())

    def on_end(self, ev):
        pass


@pytest.fixture
def seen():
    import varigain._numerics  # noqa: F401 -- installs the hold-off, as importing varigain does

    listener = _Seen()
    event.register("numba:compile", listener)  # after the hold-off's: sees what it set
    yield listener
    event.unregister("numba:compile", listener)


def test_a_compile_holds_off_full_collections_and_restores_the_thresholds(seen):
    before = gc.get_threshold()

    @njit
    def inner(x):
        return x + 1.0

    @njit
    def outer(x):
        return inner(x) * 2.0  # a compile inside a compile

    assert outer(1.0) == 4.0
    assert len(seen.thresholds) == 2
    assert all(t == (*before[:2], _numba_gc.HELD_OFF) for t in seen.thresholds)
    assert gc.get_threshold() == before


def test_a_failed_compile_restores_the_thresholds(seen):
    before = gc.get_threshold()

    @njit
    def bad(x):
        return x + "a string"

    with pytest.raises(TypingError):
        bad(1.0)
    assert seen.thresholds and seen.thresholds[0][2] == _numba_gc.HELD_OFF
    assert gc.get_threshold() == before
