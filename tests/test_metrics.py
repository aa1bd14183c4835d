"""Metrics of a Result, and the same metrics streamed over windows of a run."""

from dataclasses import replace

import numpy as np
import pytest

from varigain.analysis.metrics import streamed_summary, summary
from varigain.sim.simulate import windows


@pytest.mark.parametrize("window", [777, 20001, 5000])
def test_streamed_metrics_equal_those_of_the_full_records(paper, paper_runs, window):
    """A metrics-only run (windows of 777 samples: boundaries everywhere) gives summary()."""
    for c in paper.controllers:
        full = summary(paper_runs[c.name], paper.steady_start, paper.settling_band)
        streamed = streamed_summary(
            windows(paper.plant, c, paper.trajectory, paper.q0, paper.settings, window=window),
            paper.settings.control_period, paper.settings.steps + 1, paper.steady_start,
            paper.settling_band)  # fmt: skip
        assert set(streamed) == set(full)
        for key, value in full.items():
            if key in ("simulation_wall_s", "real_time_factor"):
                continue
            a = np.array([np.nan if v is None else v for v in np.atleast_1d(value)], float)
            b = np.array([np.nan if v is None else v for v in np.atleast_1d(streamed[key])], float)
            assert np.array_equal(np.isnan(a), np.isnan(b)), key
            assert np.allclose(b, a, rtol=1e-12, atol=1e-300, equal_nan=True), (key, a, b)


def test_decimated_records_are_every_kth_sample_of_the_full_run(paper, paper_runs):
    from varigain.sim.simulate import simulate

    c = paper.controllers[1]
    short = replace(paper.settings, horizon=3.0)
    full = simulate(paper.plant, c, paper.trajectory, paper.q0, short)
    every = simulate(paper.plant, c, paper.trajectory, paper.q0, short, every=7)
    assert len(every.t) == len(full.t[::7])
    for key in ("t", "q", "x", "error", "tau", "saturation", "lyapunov"):
        assert np.array_equal(getattr(every, key), getattr(full, key)[::7]), key
