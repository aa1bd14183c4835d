"""``varigain sweep``: a scenario over a grid or random sample of its values, on Dask.

Points (:mod:`.points`) are validated, then the ones not yet in the store are batched into
tasks of about :data:`TASK_SECONDS` of work and run on a Dask cluster: a ``LocalCluster`` of
this machine's cores by default, or the scheduler at ``--scheduler``. Every finished task's
rows go to the store (:mod:`.store`) at once, so an interrupted sweep loses only the tasks in
flight, and running the same command again computes only the missing points.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from varigain.errors import ConfigError, OutputError, SimulationError
from varigain.output import files
from varigain.output.folders import lock_beside
from varigain.sweep.evaluate import run_batch
from varigain.sweep.points import MAX_POINTS, Point, expand, is_peer, validate_batch
from varigain.sweep.report import redraw
from varigain.sweep.store import Store

#: Seconds of work a task should hold (the Dask docs advise against tasks under ~10 ms, and
#: each task's rows are written as one chunk).
TASK_SECONDS = 2.0
#: Tasks kept on the cluster per worker thread: enough that no worker waits for the next.
IN_FLIGHT = 4
#: Times a task whose future the cluster cancelled (a worker lost with its result, or with the
#: scattered scenario) is submitted again before the sweep gives up on the cluster.
RESUBMITS = 3
#: What one point costs [s], for the batch size: a build and a 20 s run, metrics only
#: (27 ms a paper point on one core of a 2-core machine, bench/sweep.py).
POINT_SECONDS = 0.03
#: What a peer's point costs [s]: TSID's Python loop on the paper's 20 s (2.9 s measured on one
#: core of a 2-core machine, varigain.app.checks.peers_check's run).
PEER_SECONDS = 3.0


@dataclass(frozen=True)
class Outcome:
    """What a sweep did: points in all, already stored, run now, failed, invalid."""

    total: int
    stored: int
    ran: int
    failed: int
    invalid: list[Point]
    store: Store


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


#: Memory a local worker may take [bytes]: a process with numpy, numba's compiled loops and a
#: batch of runs' records (about 0.5 GB measured for the paper's points; 1 GiB of headroom).
WORKER_BYTES = 1 << 30


def _workers(workers: int | None, progress: Callable[[str], None]) -> int:
    """The local workers to start: ``--workers`` checked, at most the cores and the memory."""
    from varigain.sim.settings import physical_memory

    cores = os.cpu_count() or 1
    memory = physical_memory()
    cap = max(1, min(cores, memory // WORKER_BYTES))
    if workers is None:
        return cap
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers must be a whole number >= 1; got {workers!r}")
    if workers > cap:
        progress(f"--workers {workers}: capped at {cap} ({cores} cores, "
                 f"{memory / 2**30:.0f} GiB of memory at {WORKER_BYTES / 2**30:.0f} GiB a "
                 "worker)")  # fmt: skip
        return cap
    return workers


#: Seconds to wait for a scheduler's answer, and for its first worker.
PROBE_SECONDS = 10.0


def _probe(address: str) -> None:
    """Refuse ``--scheduler`` unless a Dask scheduler with a worker answers there in time.

    A Dask client waits without end for a server that accepts the connection and never
    speaks the protocol (a plain TCP or HTTP server), so the scheduler is asked for its
    identity first, within :data:`PROBE_SECONDS`.
    """
    import asyncio
    import time

    from distributed.core import rpc

    async def identity() -> Any:
        r = rpc(address, timeout=PROBE_SECONDS / 2)
        try:
            return await r.identity()
        finally:
            await r.close_rpc()

    deadline = time.monotonic() + PROBE_SECONDS
    while True:
        try:
            who = asyncio.run(asyncio.wait_for(identity(), max(1.0, deadline - time.monotonic())))
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            why = f"{type(exc).__name__}: {exc or 'no answer in time'}"
            raise ConfigError(
                f"--scheduler {address}: no Dask scheduler answers there ({why})"
            ) from None
        if not isinstance(who, dict) or who.get("type") != "Scheduler":
            raise ConfigError(f"--scheduler {address}: what answers there is not a Dask "
                              "scheduler")  # fmt: skip
        if who.get("workers"):
            return
        if time.monotonic() >= deadline:
            raise ConfigError(f"--scheduler {address}: the Dask scheduler there has no workers "
                              f"(none joined within {PROBE_SECONDS:g} s); start some with "
                              f"`dask worker {address}`")  # fmt: skip
        time.sleep(0.5)


def _client(scheduler: str | None, workers: int | None) -> Any:
    from distributed import Client, LocalCluster

    if scheduler:
        _probe(scheduler)
        try:
            return Client(scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there "
                              f"({exc})") from None  # fmt: skip
    n = workers or os.cpu_count() or 1
    # ":0": the scheduler's HTTP server on a free port (None still takes 8787, and another
    # cluster there would make it warn or fail)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=50)  # fmt: skip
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
    axes: list[tuple[str, list[Any]]] | None = None,
    records: bool = False,
    max_points: int = MAX_POINTS,
) -> Outcome:
    """Run the sweep of the module doc into the store at ``out``; see :class:`Outcome`.

    The points not yet stored are validated on the cluster before any of them runs; the store
    is made only once one of them is valid. The store's report.md, report.html and figures are
    renewed at the end (:func:`redraw`); ``Outcome.store.frame()`` is the result as a pandas
    DataFrame. Everything the user gave is checked before a cluster starts.

    Args:
        base: the scenario document every point starts from.
        out: the store's folder (made, or resumed when it is a store already).
        grids: ``KEY=SPEC`` of the full-factorial keys (``--grid``).
        randoms: ``KEY=DIST`` of the randomly drawn keys (``--random``).
        samples: how many draws of ``randoms``.
        seed: the seed of the draws.
        controllers: the laws to run (default all of the scenario's), a peer such as
            "tsid" included.
        scheduler: an existing Dask scheduler's address; None: a local cluster.
        workers: the local cluster's workers (default: the cores).
        retry_failed: run the stored failed points again.
        command: the command line, for the store's manifest and report.
        progress: where progress lines go.
        batch: points per task (default: about TASK_SECONDS of work).
        axes: more grid keys with their values given directly (any value ``--set`` takes, a
            vector too; a study's).
        records: keep each run's full records and scenario in the store's ``records/``.
        max_points: larger sweeps are refused from their counts, before anything is built.
    """
    need_extra()
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise ConfigError(f"--batch must be a whole number >= 1; got {batch!r}")
    workers = _workers(workers, progress) if not scheduler else workers
    points = expand(base, grids, randoms or [], samples, seed, controllers, False, axes,
                    max_points)  # fmt: skip
    path = Path(out)
    with _store_lock(path):
        return _sweep_locked(base, path, points, controllers, scheduler, workers,
                             retry_failed, command, progress, batch, records)  # fmt: skip


@contextlib.contextmanager
def _store_lock(path: Path) -> Iterator[None]:
    """The store's lock (``.NAME.varigain-lock`` beside it): one sweep on a store at a time."""
    made = not path.parent.exists()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, lock = lock_beside(path, ": another varigain sweep is writing this store")
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot take the store: {exc.strerror or exc}") from None
    try:
        yield
    finally:
        files.unlock(fd, lock)
        if made:
            with contextlib.suppress(OSError):
                path.parent.rmdir()  # only if nothing was written there


def _sweep_locked(
    base: dict[str, Any],
    path: Path,
    points: list[Point],
    controllers: list[str] | None,
    scheduler: str | None,
    workers: int | None,
    retry_failed: bool,
    command: str,
    progress: Callable[[str], None],
    batch: int | None,
    records: bool,
) -> Outcome:
    """:func:`sweep` once the store's lock is held."""
    total, invalid = len(points), [p for p in points if p.invalid]
    done: set[str] = set()
    if Store.check(path):
        Store(path).set_aside_damaged(progress)
        done = Store(path).keys(include_failed=not retry_failed)
    todo = [p for p in points if p.key not in done and not p.invalid]
    del points  # the client keeps one list of the points, however many there are
    if records and todo:
        _records_fit(base, path, len(todo))
    try:
        client = _client(scheduler, workers) if todo else None
    except BaseException:  # an interrupt while the cluster starts: no Dask traceback at exit
        _abandon_clusters()
        raise
    try:
        shared = _scatter(client, base) if client else None
        if client is not None:
            reasons = _validate(client, shared, base, todo, controllers, progress)
            why = [reasons[_values_id(p.values)] for p in todo]
            invalid += [replace(p, invalid=w) for p, w in zip(todo, why, strict=True) if w]
            todo = [p for p, w in zip(todo, why, strict=True) if not w]
        if not todo and not done:
            first = invalid[0]
            raise ConfigError(f"every point of the sweep is invalid, e.g. {first.values}: "
                              f"{first.invalid}")  # fmt: skip
        store = Store.open(path, command, controllers or list(base.get("controllers", {})),
                           _error_unit(base))  # fmt: skip
        stored = total - len(todo) - len(invalid)
        progress(f"sweep: {total} points, {stored} already stored, {len(todo)} to run, "
                 f"{len(invalid)} invalid")  # fmt: skip
        store.write_invalid(invalid)
        failed = _sample(base, todo, store, records, progress, _cores(client)) if todo else 0
        rest = todo[SAMPLE_POINTS:]
        if rest:
            failed += _run(client, (base, shared), rest, store, progress, batch, records)
    except BaseException:
        if client is not None:
            _close(client, scheduler)
        raise
    # the cluster shuts down while the report is drawn: both take about a second, and neither
    # needs the other
    closer = threading.Thread(target=_close, args=(client, scheduler)) if client else None
    if closer is not None:
        closer.start()
    try:
        redraw(store.path, progress)
    finally:
        if closer is not None:
            closer.join()
    return Outcome(total, stored, len(todo), failed, invalid, store)


def _error_unit(base: dict[str, Any]) -> str:
    """The unit of the stored errors: an arm's m, a system's output's (from its model)."""
    if "system" not in base:
        return "m"
    from varigain.scenario.system import build_system

    return build_system(base).system.units.get("output", "-")


def _records_fit(base: dict[str, Any], path: Path, points: int) -> None:
    """Refuse ``--records`` when ``points`` runs of ``base`` keep more than the free disk."""
    import shutil

    from varigain.scenario.system import build_any
    from varigain.sim.simulate import record_bytes

    exp = build_any(base)
    each = record_bytes(exp.settings.steps, exp.robot.dof, exp.task.dimension)
    where = path if path.exists() else path.parent
    free = shutil.disk_usage(where).free
    if points * each > free:
        raise OutputError(
            f"--records: {points} runs keep about {points * each / 1e9:.3g} GB of records "
            f"({each / 1e6:.3g} MB each, at the base scenario's horizon), and {where} has "
            f"{free / 1e9:.3g} GB free; sweep fewer points, a shorter horizon, or no --records"
        )


def _validate(
    client: Any,
    shared: Any,
    base: dict[str, Any],
    todo: list[Point],
    controllers: list[str] | None,
    progress: Callable[[str], None],
) -> dict[str, str]:
    """Why each of ``todo``'s scenarios does not build ("" if it does), by :func:`_values_id`.

    Built on the cluster, each scenario once for all its controllers.
    """
    from distributed import wait

    names = controllers or list(base.get("controllers", {}))
    groups: dict[str, dict[str, Any]] = {}
    for p in todo:
        groups.setdefault(_values_id(p.values), p.values)
    ids, vals = list(groups), list(groups.values())
    parts = max(1, _cores(client)) * 4
    size = max(1, -(-len(vals) // parts))
    futures = [client.submit(validate_batch, shared, vals[i : i + size], names, pure=False)
               for i in range(0, len(vals), size)]  # fmt: skip
    wait(futures)
    reasons = dict(zip(ids, [r for f in futures for r in f.result()], strict=True))
    progress(f"sweep: {len(vals)} scenarios validated")
    return reasons


def _values_id(values: dict[str, Any]) -> str:
    return json.dumps(values, sort_keys=True, default=str)


def _cores(client: Any) -> int:
    return sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())


def _abandon_clusters() -> None:
    """Close the local clusters a start left half made, quietly, and drop Dask's exit hook.

    An interrupt while ``LocalCluster`` starts leaves it registered for Dask's own clean-up
    at exit, which then fails on its half-started workers with a traceback (measured: an
    AssertionError on ``Status.init``).
    """
    import atexit
    import logging

    from distributed.deploy import spec

    atexit.unregister(spec.close_clusters)
    logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)
    for cluster in list(spec.SpecCluster._instances):
        with contextlib.suppress(BaseException):
            cluster.close(timeout=2)


def _close(client: Any, scheduler: str | None) -> None:
    cluster = client.cluster
    client.close()
    if not scheduler and cluster is not None:
        cluster.close()


#: Points run in the client before the cluster's, to time a point (the first may compile).
SAMPLE_POINTS = 2


def _sample(base: dict[str, Any], todo: list[Point], store: Store, records: bool,
            progress: Callable[[str], None], cores: int) -> int:  # fmt: skip
    """Run the first points here, store them, and say how long the rest will take."""
    import time

    seconds, failed = [], 0
    for p in todo[:SAMPLE_POINTS]:
        start = time.perf_counter()
        rows = run_batch(base, [p], records)
        seconds.append(time.perf_counter() - start)
        store.append(rows)
        failed += sum(r["status"] == "failed" for r in rows)
    left = len(todo) - len(seconds)
    if left:
        each = seconds[-1]
        # the rest by the cost model, scaled by the last point's time (a peer's costs more)
        cost = _costs(base, todo)
        eta = each * sum(cost[len(seconds) :]) / cost[len(seconds) - 1] / max(1, cores)
        when = f"{eta:.0f} s" if eta < 120 else f"{eta / 60:.0f} min"
        first = (f"; the first took {seconds[0]:.1f} s, compiling"
                 if seconds[0] > 5 * each and seconds[0] > 1 else "")  # fmt: skip
        progress(f"sweep: a point takes about {each:.2g} s here{first}; the other {left} "
                 f"points about {when} on {cores} worker{'s' if cores != 1 else ''}")  # fmt: skip
    return failed


def _run(client: Any, data: tuple[dict[str, Any], Any], todo: list[Point], store: Store,
         progress: Callable[[str], None], batch: int | None, records: bool) -> int:  # fmt: skip
    """Run ``todo`` on the cluster in a bounded window of tasks; returns the failed points.

    ``data``: the base scenario and its scattered copy. A task the cluster cancels (a worker
    killed with the only copy of its result, or of the scattered scenario) is submitted again,
    the scenario scattered again if no worker holds it, up to RESUBMITS times per task.
    """
    from concurrent.futures import CancelledError

    from distributed import as_completed

    base, shared = data
    cores = max(1, _cores(client))
    batches = _batches(todo, _costs(base, todo), batch, cores)
    failed = 0
    bar = _bar(len(todo))
    tasks: dict[str, tuple[list[Point], int]] = {}  # future key: its points, times submitted

    def submit(points: list[Point] | None, times: int = 0) -> bool:
        nonlocal shared
        if points is not None:
            if times and shared.status != "finished":
                shared = _scatter(client, base)
            fut = client.submit(run_batch, shared, points, records, pure=False)
            tasks[fut.key] = (points, times + 1)
            running.add(fut)
        return points is not None

    # a bounded window of tasks on the cluster, so that its memory (task specs and results
    # waiting to be read) does not grow with the number of points
    running = as_completed()
    kept = 0
    try:
        for _ in range(IN_FLIGHT * cores):
            if not submit(next(batches, None)):
                break
        for fut in running:
            points, times = tasks.pop(fut.key)
            try:
                rows = fut.result()
            except CancelledError:
                if times > RESUBMITS:
                    raise SimulationError(
                        f"sweep: the cluster cancelled a task of {len(points)} points "
                        f"{times} times (workers lost?); {kept} points are kept in the store "
                        f"{store.path}, and the same command runs the rest"
                    ) from None
                submit(points, times)
                continue
            fut.release()
            submit(next(batches, None))
            store.append(rows)
            kept += len(rows)
            failed += sum(r["status"] == "failed" for r in rows)
            bar.update(len(rows))
            bar.set_postfix(failed=failed)
    except BaseException as exc:  # an interrupt: what is kept, for the one line the CLI prints
        exc.kept = (f"{kept} of the {len(todo)} points run are kept in the store "  # type: ignore[attr-defined]
                    f"{store.path}; the same command runs the rest")  # fmt: skip
        raise
    finally:
        bar.close()
    progress(f"sweep: {len(todo)} points run, {failed} failed")
    return failed


def _scatter(client: Any, base: dict[str, Any]) -> Any:
    """The base scenario on every worker, as one future under a key of its own.

    Scattered as a list of one: a dict would be scattered value by value under its own keys
    ("robot", "controllers", ...), which are global on a scheduler, so two sweeps on one
    cluster would read each other's scenario.
    """
    return client.scatter([base], broadcast=True, hash=False)[0]


def _costs(base: dict[str, Any], todo: list[Point]) -> list[float]:
    """What each point costs [s], by the model of POINT_SECONDS and PEER_SECONDS."""
    return [PEER_SECONDS if is_peer(base, p.controller) else POINT_SECONDS for p in todo]


def _batches(todo: list[Point], seconds: list[float], size: int | None,
             cores: int) -> Iterator[list[Point]]:  # fmt: skip
    """Tasks of ``size`` points, or (``size`` None) of about TASK_SECONDS of work each.

    ``seconds``: what each point costs. By cost, a task also holds at most a quarter of the
    work left per worker, so that no worker idles long while another finishes its last task.
    """
    i = 0
    left = sum(seconds)
    while i < len(todo):
        if size is not None:
            n = size
        else:
            budget = min(TASK_SECONDS, left / (4 * cores))
            n, cost = 1, seconds[i]
            while i + n < len(todo) and cost + seconds[i + n] <= budget:
                cost += seconds[i + n]
                n += 1
        left -= sum(seconds[i : i + n])
        yield todo[i : i + n]
        i += n


def _bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="point", disable=not sys.stderr.isatty(), file=sys.stderr)


__all__ = ["Outcome", "Point", "Store", "redraw", "sweep"]
