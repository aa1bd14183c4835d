"""What a sweep does with a point: validate it, run it, reduce it to a row of metrics.

The same functions serve both engines: Dask tasks (:mod:`varigain.sweep`, a study of
thousands of points) and :func:`in_threads` (the handful of points of a check inside one job,
such as the paper's Coulomb sweep), so a point means the same thing wherever it runs.

A point's controller is one of the scenario's, or a peer of :data:`PEERS` that the scenario
does not name as a controller: a law of another library behind the same plant, drives and
sensor (:func:`run_peer`), for the side-by-side comparisons of the report and the studies.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

from varigain.analysis import metrics
from varigain.control.controller import Controller
from varigain.errors import VarigainError
from varigain.plant.plant import Plant
from varigain.scenario import Experiment
from varigain.scenario.system import build_any
from varigain.sim.result import Result
from varigain.sim.settings import Settings
from varigain.sim.simulate import simulate, windows
from varigain.sweep.points import PEERS, Point, document, is_peer


def streamed(
    exp: Experiment, plant: Plant, c: Controller, settings: Settings, keys: tuple[str, ...] = ()
) -> dict[str, Any]:
    """One simulation reduced to its metrics window by window (:func:`metrics.streamed_summary`).

    It never holds more than a window of records. ``keys`` keeps only those metrics.
    """
    s = metrics.streamed_summary(
        windows(plant, c, exp.trajectory, exp.q0, settings, qd0=getattr(exp, "qd0", None)),
        settings.control_period,
        settings.steps + 1, exp.steady_start, exp.settling_band,
        **exp.interaction(c))  # fmt: skip
    return {k: s[k] for k in keys} if keys else s


def run_peer(exp: Experiment, name: str) -> Result:
    """Peer ``name``'s run of ``exp``, through the external-plant path.

    Raises ConfigError where the peer does not apply to the scenario or is not installed,
    SimulationError where its run fails (as a law's would).
    """
    from varigain.peers.tsid_qp import for_experiment, need_tsid
    from varigain.sim.external import SteppedPlant, simulate_external

    assert name in PEERS, name
    peer = for_experiment(exp)
    need_tsid()
    return simulate_external(SteppedPlant(exp.plant, exp.settings.plant_substeps, exp.task),
                             exp.plant.robot, peer, exp.trajectory, exp.q0, exp.settings,
                             drive_limits=exp.plant.drive_limits,
                             sensor=exp.plant.sensor)  # fmt: skip


def peer_summary(exp: Experiment, res: Result) -> dict[str, Any]:
    """A peer's metrics, with the scenario's windows and its force target."""
    return metrics.summary(res, exp.steady_start, exp.settling_band,
                           **exp.interaction(exp.controllers[0]))  # fmt: skip


def evaluate(base: dict[str, Any], point: Point, records: bool = False) -> dict[str, Any]:
    """A point's outcome: {"status": "ok", "summary": metrics} or {"status": "failed", "error"}.

    ``records``: run with the full records and add them as ``"npz"`` (the bytes of
    :meth:`varigain.sim.result.Result.save`), for ``varigain sweep --records``.
    """
    if is_peer(base, point.controller):
        return _evaluate_peer(base, point, records)
    try:
        doc = document(base, point.values)
        exp = build_any(doc, only=[point.controller])
        (c,) = exp.controllers
        if not records:
            return {"status": "ok", "summary": streamed(exp, exp.plant, c, exp.settings)}
        res = simulate(
            exp.plant, c, exp.trajectory, exp.q0, exp.settings, qd0=getattr(exp, "qd0", None)
        )  # a system's may start moving
    except VarigainError as exc:
        return {"status": "failed", "error": str(exc)}
    return {"status": "ok", "summary": exp.summary(res, c), **_records(res, doc)}


def _evaluate_peer(base: dict[str, Any], point: Point, records: bool) -> dict[str, Any]:
    try:
        doc = document(base, point.values)
        exp = build_any(doc)
        res = run_peer(exp, point.controller)
    except VarigainError as exc:
        return {"status": "failed", "error": str(exc)}
    out: dict[str, Any] = {"status": "ok", "summary": peer_summary(exp, res)}
    return {**out, **_records(res, doc)} if records else out


def _records(res: Result, doc: dict[str, Any]) -> dict[str, Any]:
    """A point's records: the run (``"npz"``) and the scenario it ran (``"document"``).

    The document (JSON) is what ``varigain view STORE --point KEY`` rebuilds the robot and
    the plane from.
    """
    return {"npz": _npz(res), "document": json.dumps(doc)}


def _npz(res: Result) -> bytes:
    """The bytes of :meth:`varigain.sim.result.Result.save` of ``res``."""
    buf = io.BytesIO()
    res.save(buf)
    return buf.getvalue()


def row(point: Point, outcome: dict[str, Any]) -> dict[str, Any]:
    """The store's row of a point: its identity, values, status, error and flat metrics."""
    head = {"key": point.key, "controller": point.controller, **_cells(point.values)}
    if outcome["status"] != "ok":
        return {**head, "status": "failed", "error": outcome["error"]}
    return {**head, "status": "ok", "error": "", **flatten(outcome["summary"])}


def _cells(values: dict[str, Any]) -> dict[str, Any]:
    """Swept values as columns: a number as itself, a vector as its text (a label to group by)."""
    return {k: v if isinstance(v, int | float) else label(v) for k, v in values.items()}


def label(value: Any) -> str:
    """A swept value as a short text: a vector's numbers to 3 significant digits."""
    if isinstance(value, list | tuple):
        return "[" + ", ".join(label(v) for v in value) + "]"
    return f"{value:.3g}" if isinstance(value, int | float) else str(value)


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


def run_point(base: dict[str, Any], point: Point) -> dict[str, Any]:
    """One point's row (metrics only)."""
    return row(point, evaluate(base, point))


def run_batch(
    base: dict[str, Any], points: list[Point], records: bool = False
) -> list[dict[str, Any]]:
    """A Dask task: its points' rows, each with ``"npz"`` beside it when ``records``."""
    out = []
    for p in points:
        o = evaluate(base, p, records)
        r = row(p, o)
        for k in ("npz", "document"):
            if k in o:
                r[k] = o[k]
        out.append(r)
    return out


def in_threads(
    base: dict[str, Any], points: Sequence[Point], workers: int | None = None
) -> list[dict[str, Any]]:
    """Each point's :func:`evaluate`, in order, on this process's cores.

    The compiled loop releases the GIL, so threads use every core for the few points of a check
    without a cluster's start-up. On an interrupt the points not yet started are cancelled.
    """
    pool = ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1)
    try:
        return list(pool.map(partial(evaluate, base), points))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
