"""Long series are drawn as their envelope: same extremes, in time order, from the samples."""

import numpy as np

from varigain.output.plots import MAX_POINTS, _envelope


def test_the_envelope_keeps_every_bucket_extreme_in_time_order():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 20.0, 20_001)
    y = np.cumsum(rng.normal(size=t.size))
    y[12_345] += 1e3  # a one-sample spike, as a saturation flag or a contact bounce
    tt, yy = _envelope(t, y)
    assert tt.size <= MAX_POINTS
    assert yy.max() == y.max() and yy.min() == y.min()
    assert np.all(np.diff(tt) >= 0)
    assert np.all(np.isin(tt, t)) and np.array_equal(np.interp(tt, t, y), yy)


def test_short_series_are_drawn_as_they_are():
    t = np.arange(10.0)
    y = t**2
    tt, yy = _envelope(t, y)
    assert tt is t and yy is y
