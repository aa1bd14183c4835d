"""``varigain sweep``: a scenario over a grid or random sample of its values, on Dask.

Points (:mod:`.points`) are validated, then the ones not yet in the store are batched into
tasks of about :data:`TASK_SECONDS` of work and run on a Dask cluster: a ``LocalCluster`` of
this machine's cores by default, or the scheduler at ``--scheduler``. Every finished task's
rows go to the store (:mod:`.store`) at once, so an interrupted sweep loses only the tasks in
flight, and running the same command again computes only the missing points.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from varigain.errors import ConfigError, VarigainError
from varigain.sweep.points import Point, document, expand
from varigain.sweep.report import redraw
from varigain.sweep.store import Store

#: Seconds of work a task should hold (the Dask docs advise against tasks under ~10 ms, and
#: each task's rows are written as one chunk).
TASK_SECONDS = 2.0
#: What one point costs [s], for the batch size: a build and a 20 s run, metrics only
#: (34 ms a paper point on a 2-core machine, bench/sweep.py).
POINT_SECONDS = 0.04


@dataclass(frozen=True)
class Outcome:
    """What a sweep did: points in all, already stored, run now, failed, invalid."""

    total: int
    stored: int
    ran: int
    failed: int
    invalid: list[Point]
    store: Store


def run_point(base: dict[str, Any], point: Point) -> dict[str, Any]:
    """One point's row: its values and every metric of its run, or the error that stopped it."""
    from varigain import checks
    from varigain.scenario import build

    row: dict[str, Any] = {"key": point.key, "controller": point.controller, **point.values}
    try:
        exp = build(document(base, point.values), only=[point.controller])
        (c,) = exp.controllers
        s = checks.streamed(exp, exp.plant, c, exp.settings)
    except VarigainError as exc:
        return {**row, "status": "failed", "error": str(exc)}
    return {**row, "status": "ok", "error": "", **flatten(s)}


def flatten(summary: dict[str, Any]) -> dict[str, float]:
    """Metrics as flat columns: a per-axis or per-joint list becomes NAME_0, NAME_1, ..."""
    out: dict[str, float] = {}
    for k, v in summary.items():
        if isinstance(v, list):
            for i, x in enumerate(v):
                out[f"{k}_{i}"] = math.nan if x is None else float(x)
        elif isinstance(v, bool | int | float) or v is None:
            out[k] = math.nan if v is None else float(v)
    return out


def run_batch(base: dict[str, Any], points: list[Point]) -> list[dict[str, Any]]:
    """A task: its points' rows."""
    return [run_point(base, p) for p in points]


def need_extra() -> None:
    """A clear message, not a traceback, when the ``sweep`` extra is not installed."""
    import importlib.util

    missing = [m for m in ("distributed", "pyarrow", "pandas", "tqdm")
               if importlib.util.find_spec(m) is None]  # fmt: skip
    if missing:
        raise ConfigError(
            f"varigain sweep needs {', '.join(missing)}: pip install 'varigain[sweep]' "
            "(Dask's distributed, pyarrow, pandas, tqdm)"
        )


def _client(scheduler: str | None, workers: int | None) -> Any:
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=50)  # fmt: skip
    return Client(cluster)


def sweep(
    base: dict[str, Any],
    out: str | os.PathLike[str],
    grids: list[str],
    randoms: list[str] | None = None,
    samples: int = 0,
    seed: int = 0,
    controllers: list[str] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    command: str = "",
    progress: Callable[[str], None] = print,
    batch: int | None = None,
) -> Outcome:
    """Run the sweep of the module doc into the store at ``out``; see :class:`Outcome`.

    ``batch``: points per task (default: about TASK_SECONDS of work). The store's report.md
    and figures are renewed at the end (:func:`redraw`); ``Outcome.store.frame()`` is the
    result as a pandas DataFrame.
    """
    need_extra()
    if batch is not None and batch < 1:
        raise ConfigError(f"--batch must be a whole number >= 1; got {batch}")
    points = expand(base, grids, randoms or [], samples, seed, controllers)
    invalid = [p for p in points if p.invalid]
    valid = [p for p in points if not p.invalid]
    if not valid:
        first = invalid[0]
        raise ConfigError(f"every point of the sweep is invalid, e.g. {first.values}: "
                          f"{first.invalid}")  # fmt: skip
    store = Store.open(Path(out), command)
    done = store.keys(include_failed=not retry_failed)
    todo = [p for p in valid if p.key not in done]
    progress(f"sweep: {len(points)} points, {len(valid) - len(todo)} already stored, "
             f"{len(todo)} to run, {len(invalid)} invalid")  # fmt: skip
    failed = 0
    store.write_invalid(invalid)
    if todo:
        failed = _run(base, todo, store, scheduler, workers, progress, batch)
    redraw(store.path)
    return Outcome(len(points), len(valid) - len(todo), len(todo), failed, invalid, store)


def _run(base: dict[str, Any], todo: list[Point], store: Store, scheduler: str | None,
         workers: int | None, progress: Callable[[str], None],
         batch: int | None) -> int:  # fmt: skip
    from distributed import as_completed

    size = batch or max(1, int(TASK_SECONDS / POINT_SECONDS))
    batches = [todo[i : i + size] for i in range(0, len(todo), size)]
    client = _client(scheduler, workers)
    failed = 0
    bar = _bar(len(todo))
    try:
        shared = client.scatter(base, broadcast=True)
        futures = [client.submit(run_batch, shared, b, pure=False) for b in batches]
        for fut in as_completed(futures):
            rows = fut.result()
            store.append(rows)
            failed += sum(r["status"] == "failed" for r in rows)
            bar.update(len(rows))
            bar.set_postfix(failed=failed)
    finally:
        bar.close()
        client.close()
        if not scheduler and client.cluster is not None:
            client.cluster.close()
    progress(f"sweep: {len(todo)} points run, {failed} failed")
    return failed


def _bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="point", disable=not sys.stderr.isatty(), file=sys.stderr)


__all__ = ["Outcome", "Point", "Store", "redraw", "sweep"]
