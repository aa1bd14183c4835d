"""A sweep's points: grid and random specs over scenario keys, validated, each with its identity.

``--grid KEY=SPEC`` takes a list ``0,0.01,0.05``, a linear range ``start:stop:count`` or a log
range ``log:start:stop:count``; several grids make a full factorial. ``--random KEY=DIST``
takes ``uniform:a:b``, ``normal:mu:sigma`` or ``loguniform:a:b``, drawn ``samples`` times from
one seeded generator, and crossed with the grid. A point is a scenario document with the
values applied as ``--set`` would; its identity is a hash of that document and the
controller, so the same point is the same row whatever command produced it (resume).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from varigain.errors import ConfigError, VarigainError
from varigain.scenario import apply_overrides, file_fingerprints
from varigain.scenario.documents import REFERENCED_FILES
from varigain.scenario.overrides import toml_value
from varigain.scenario.system import build_any
from varigain.sim.settings import physical_memory


@dataclass(frozen=True)
class Point:
    """One scenario of a sweep, for one controller.

    Attributes:
        values: the swept keys and their values (the document is :func:`document` of the
            sweep's base and these: a point stays small, however many there are);
        controller: the controller's name; key: the point's identity (hex);
        invalid: why the document does not build ("" when it does).
    """

    values: dict[str, Any]
    controller: str
    key: str
    invalid: str = ""


#: The peers a sweep's controllers may name beside the scenario's: laws of other libraries
#: behind the same plant, drives and sensor (:func:`varigain.sweep.evaluate.run_peer`).
PEERS = {"tsid": "TSID's task-space inverse-dynamics QP with the drives' torque bounds"}


def is_peer(base: dict[str, Any], name: str) -> bool:
    """Whether ``name`` is a peer of :data:`PEERS` in ``base`` (a controller's name wins)."""
    return name in PEERS and name not in base.get("controllers", {})


def peer_reason(base: dict[str, Any], name: str) -> str:
    """Why peer ``name`` cannot run the scenario ``base`` ("" when it can): checked once."""
    from varigain.peers.tsid_qp import for_experiment, need_tsid

    try:
        for_experiment(build_any(base))
        need_tsid()
    except VarigainError as exc:
        return str(exc)
    return ""


#: The largest sweep varigain runs without being told otherwise (``--max-points``).
MAX_POINTS = 1_000_000
#: What the client holds per point while a sweep runs [bytes]: the list of points and their
#: identities (bench/sweep_memory.json: 2164 bytes a point from 1k to 100k points).
CLIENT_BYTES_PER_POINT = 2200


def _split(item: str, flag: str) -> tuple[str, str]:
    if "=" not in item:
        raise ConfigError(f"{flag} expects KEY=SPEC; got {item!r}")
    key, spec = (s.strip() for s in item.split("=", 1))
    if not key or not spec:
        raise ConfigError(f"{flag} expects KEY=SPEC with both parts; got {item!r}")
    return key, spec


def _numbers(text: str, what: str, count: int) -> list[float]:
    parts = text.split(":")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(f"{what}: expected {count} numbers separated by ':'; got "
                          f"{text!r}") from None  # fmt: skip
    if len(values) != count or not all(np.isfinite(values)):
        raise ConfigError(f"{what}: expected {count} finite numbers separated by ':'; got "
                          f"{text!r}")  # fmt: skip
    return values


def _grid_spec(item: str) -> tuple[str, str, list[float]]:
    """KEY, the form ("log", "range" or "list") and its numbers, checked; nothing expanded."""
    key, spec = _split(item, "--grid")
    what = f"--grid {key}"
    if spec.startswith("log:"):
        lo, hi, n = _numbers(spec[4:], what + " (log:start:stop:count)", 3)
        if lo <= 0 or hi <= 0 or n < 1 or n != int(n):
            raise ConfigError(f"{what}: a log range needs start, stop > 0 and a whole count "
                              f">= 1; got {spec!r}")  # fmt: skip
        return key, "log", [lo, hi, n]
    if ":" in spec:
        lo, hi, n = _numbers(spec, what + " (start:stop:count)", 3)
        if n < 1 or n != int(n):
            raise ConfigError(f"{what}: the count must be a whole number >= 1; got {spec!r}")
        return key, "range", [lo, hi, n]
    try:
        values = [float(v) for v in spec.split(",")]
    except ValueError:
        raise ConfigError(f"{what}: expected numbers separated by ',' (or start:stop:count, "
                          f"log:start:stop:count); got {spec!r}") from None  # fmt: skip
    if not all(np.isfinite(values)):
        raise ConfigError(f"{what}: expected finite numbers; got {spec!r}")
    return key, "list", values


def grid_count(item: str) -> int:
    """How many values ``KEY=SPEC`` gives at most, from the spec alone (nothing expanded)."""
    _, form, numbers = _grid_spec(item)
    return len(set(numbers)) if form == "list" else int(numbers[2])


def grid_values(item: str) -> tuple[str, list[float]]:
    """KEY and its values from ``KEY=a,b,c``, ``KEY=start:stop:count`` or ``KEY=log:a:b:count``.

    A value given twice is one point: duplicates are dropped, the first kept in place.
    """
    key, form, numbers = _grid_spec(item)
    if form == "list":
        values = numbers
    else:
        lo, hi, n = numbers
        space = np.logspace(np.log10(lo), np.log10(hi), int(n)) if form == "log" else (
            np.linspace(lo, hi, int(n)))  # fmt: skip
        values = space.tolist()
    return key, list(dict.fromkeys(values))


def random_values(item: str, samples: int, rng: np.random.Generator) -> tuple[str, list[float]]:
    """KEY and ``samples`` draws of ``uniform:a:b``, ``normal:mu:sigma`` or ``loguniform:a:b``."""
    key, spec = _split(item, "--random")
    kind, _, rest = spec.partition(":")
    what = f"--random {key}"
    if kind not in ("uniform", "normal", "loguniform"):
        raise ConfigError(f"{what}: expected uniform:a:b, normal:mu:sigma or loguniform:a:b; "
                          f"got {spec!r}")  # fmt: skip
    a, b = _numbers(rest, f"{what} ({kind})", 2)
    if kind == "uniform" and not a < b:
        raise ConfigError(f"{what}: uniform:a:b needs a < b; got {spec!r}")
    if kind == "normal" and not b > 0:
        raise ConfigError(f"{what}: normal:mu:sigma needs sigma > 0; got {spec!r}")
    if kind == "loguniform" and not 0 < a < b:
        raise ConfigError(f"{what}: loguniform:a:b needs 0 < a < b; got {spec!r}")
    draw = {
        "uniform": lambda: rng.uniform(a, b, samples),
        "normal": lambda: rng.normal(a, b, samples),
        "loguniform": lambda: np.exp(rng.uniform(np.log(a), np.log(b), samples)),
    }[kind]
    return key, draw().tolist()


def document(base: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """The scenario document of a point: ``base`` with ``values`` set as ``--set`` would."""
    return apply_overrides(base, [f"{k}={toml_value(v)}" for k, v in values.items()])


def identity(doc: dict[str, Any], controller: str, files: dict[str, str] | None = None) -> str:
    """A point's identity: a hash of its scenario document, its files and its controller.

    ``files``: the contents' hashes of the files the document names
    (:func:`varigain.scenario.file_fingerprints`, computed if not given), so that a resumed
    sweep runs a point again once its URDF or MJCF has changed.
    """
    found = file_fingerprints(doc) if files is None else files
    body = {"doc": doc, "controller": controller}
    if found:  # a scenario that names no file keeps the identity it always had
        body["files"] = found
    text = json.dumps(body, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def invalid_reason(base: dict[str, Any], values: dict[str, Any], names: list[str]) -> str:
    """Why the point's document does not build ("" when it does): validated like a scenario.

    With the controllers among ``names``; a peer's point builds every controller (a peer takes
    its gains from them).
    """
    own = [n for n in names if not is_peer(base, n)]
    try:
        build_any(document(base, values), only=own if len(own) == len(names) else None)
    except VarigainError as exc:
        return str(exc)
    return ""


def validate_batch(
    base: dict[str, Any], values: list[dict[str, Any]], names: list[str]
) -> list[str]:
    """A Dask task: :func:`invalid_reason` of each point."""
    return [invalid_reason(base, v, names) for v in values]


def expand(
    base: dict[str, Any],
    grids: list[str],
    randoms: list[str],
    samples: int,
    seed: int,
    controllers: list[str] | None,
    validate: bool = True,
    axes: list[tuple[str, list[Any]]] | None = None,
    max_points: int = MAX_POINTS,
) -> list[Point]:
    """Every point of the sweep given as ``--grid`` and ``--random`` specs; see :func:`combine`.

    ``axes``: more grid keys with their values given whole (a study's ``[values]``). The size
    is checked from the counts alone before anything is expanded: more than ``max_points``
    points is refused (:func:`size_check`).
    """
    size_check(base, grids, randoms, samples, seed, controllers, axes, max_points)
    grid = [grid_values(g) for g in grids] + list(axes or [])
    rng = np.random.default_rng(seed)
    draws = [random_values(r, samples, rng) for r in randoms]
    return combine(base, grid, draws, controllers, validate)


def size_check(
    base: dict[str, Any],
    grids: list[str],
    randoms: list[str],
    samples: int,
    seed: int,
    controllers: list[str] | None,
    axes: list[tuple[str, list[Any]]] | None,
    max_points: int,
) -> int:
    """The number of points (with controllers) the specs give, or ConfigError saying why not.

    Checks ``--samples``, ``--seed``, ``--max-points`` and ``--controller`` first, then
    counts from the specs alone, so an absurd count (1e9, 1e300) is refused before a list of
    that length is made.
    """
    for flag, value, least in (("--samples", samples, 0), ("--seed", seed, 0),
                               ("--max-points", max_points, 1)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ConfigError(f"{flag} must be a whole number >= {least}; got {value!r}")
    for r in randoms:  # each spec checked before the count
        random_values(r, 0, np.random.default_rng(0))
    if randoms and samples < 1:
        raise ConfigError(f"--samples must be a whole number >= 1 with --random; got {samples}")
    known = list(base.get("controllers", {}))
    unknown = [c for c in controllers or [] if c not in known and not is_peer(base, c)]
    if unknown:
        raise ConfigError(f"--controller {unknown[0]}: the scenario has no such controller; "
                          f"it has {', '.join(known) or 'none'} (and the peers "
                          f"{', '.join(PEERS)})")  # fmt: skip
    for name in controllers or []:
        why = peer_reason(base, name) if is_peer(base, name) else ""
        if why:
            raise ConfigError(f"--controller {name}: {why}")
    counts = [grid_count(g) for g in grids] + [len(v) for _, v in axes or []]
    counts += [samples] if randoms else []
    names = len(controllers or known)
    total = math.prod(counts) * names
    if total > max_points:
        shown = " x ".join(f"{c:,}" for c in counts)
        raise ConfigError(
            f"the sweep has {total:.3g} points ({shown} values x {names} controllers), more "
            f"than --max-points {max_points:,}; sweep fewer values, or raise --max-points if "
            "you mean it"
        )
    need = total * CLIENT_BYTES_PER_POINT
    memory = physical_memory()
    if need > memory / 2:
        raise ConfigError(
            f"the sweep's {total:.3g} points would take about {need / 1e9:.3g} GB of the "
            f"client's memory ({CLIENT_BYTES_PER_POINT} bytes a point, bench/sweep_memory.json), "
            f"more than half of this machine's {memory / 1e9:.3g} GB; sweep fewer points"
        )
    return total


def combine(
    base: dict[str, Any],
    axes: list[tuple[str, list[Any]]],
    draws: list[tuple[str, list[Any]]],
    controllers: list[str] | None,
    validate: bool = True,
) -> list[Point]:
    """The full factorial of ``axes`` crossed with the rows of ``draws``, for each controller.

    ``validate``: build each point's scenario now and note why it does not build (else the
    caller validates them, as :func:`varigain.sweep.sweep` does on its cluster).
    """
    keys = [k for k, _ in axes] + [k for k, _ in draws]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"a key is swept twice: {', '.join(keys)}")
    if not keys:
        raise ConfigError("varigain sweep needs at least one --grid KEY=SPEC or --random KEY=DIST")
    combos = itertools.product(*[v for _, v in axes])
    random_rows = list(zip(*[v for _, v in draws], strict=True)) if draws else [()]
    names = controllers or list(base.get("controllers", {}))
    points = []
    hashed: dict[str, dict[str, str]] = {}  # each file read once, not once a point
    for g in combos:
        for r in random_rows:
            values = dict(zip(keys, [*g, *r], strict=True))
            try:
                doc = document(base, values)
            except VarigainError as exc:
                why, doc = str(exc), {"unset": values}
            else:
                why = invalid_reason(base, values, names) if validate else ""
            named = json.dumps([doc.get(t, {}).get(k) if isinstance(doc.get(t), dict) else None
                                for t, k in REFERENCED_FILES])  # fmt: skip
            if named not in hashed:
                hashed[named] = file_fingerprints(doc)
            for name in names:
                points.append(Point(values, name, identity(doc, name, hashed[named]), why))
    return points
