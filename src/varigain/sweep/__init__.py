"""``varigain sweep``: a scenario over a grid or random sample of its values, on Dask.

The parts: :mod:`.points` (expanding and validating points), :mod:`.evaluate` (running a
batch), :mod:`.study` (the shipped studies), :mod:`.store` (the resumable Parquet store),
:mod:`.report` (the sweep's report) and :mod:`.engine` (the Dask engine that ties them).
"""

from varigain.sweep.engine import Outcome, need_extra, sweep
from varigain.sweep.store import Store

__all__ = ["Outcome", "Store", "need_extra", "sweep"]
