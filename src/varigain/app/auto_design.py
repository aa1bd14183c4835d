"""``controllers.NAME.a_max = "auto"``: the design of ``varigain design``, run before the build.

:func:`resolve` returns the scenario document with every such a_max replaced by the designed
value, and what each design found (for the report and ``scenario show``). Designs are cached
by the scenario's values: the key is a hash of the whole document (the controller's a_max
still "auto"), of the contents of every file it refers to (a URDF, an MJCF), the controller's
name, varigain's own sources, the package version and :data:`FORMAT`, so an edit of the
code, any change of robot, path, drives, gains, design inputs or robot file designs afresh.
An entry is served only after it has been checked (:func:`inconsistency`: its integrity hash,
its key, its files, and a_max, k_max, the scale and xdd_0 consistent with each other and with
the scenario); any other is ignored with a warning that names the file, and designed again.
The cache is varigain's own folder (``$VARIGAIN_DESIGN_CACHE``, else ``designs`` in the folder
of varigain's generated code, :func:`varigain.jit.cache.cache_dir`): one JSON file per
design, written whole (a temporary file, then renamed); nothing else is touched.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from varigain import __version__
from varigain.app import checks
from varigain.app.design_job import run_design
from varigain.control.gains import kmax_from_eq11
from varigain.errors import ConfigError
from varigain.jit import cache as generated
from varigain.output import files, folders
from varigain.scenario import Experiment, build, file_fingerprints
from varigain.scenario.build import design_spec, with_a_max
from varigain.sim.simulate import simulate

#: Bumped whenever a cached design's meaning or content changes.
FORMAT = 2
#: The a_max an "auto" controller is built with while another one is designed: any value
#: above xdd_0 lets the scenario build; the balanced objective does not read it.
PLACEHOLDER = 1.0e6


def cache_dir() -> Path:
    """Where designs are cached."""
    if os.environ.get("VARIGAIN_DESIGN_CACHE"):
        return Path(os.environ["VARIGAIN_DESIGN_CACHE"])
    return generated.cache_dir() / "designs"


def autos(doc: dict[str, Any], only: list[str] | None = None) -> list[str]:
    """The controllers of ``doc`` (among ``only``, if given) whose a_max is "auto"."""
    ctrls = doc.get("controllers", {})
    if not isinstance(ctrls, dict):
        return []
    return [
        name for name, c in ctrls.items()
        if isinstance(c, dict) and c.get("a_max") == "auto" and (not only or name in only)
    ]  # fmt: skip


def placeholders(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with every "auto" a_max a placeholder: enough to validate and build it."""
    out = copy.deepcopy(doc)
    for name in autos(doc):
        out["controllers"][name]["a_max"] = PLACEHOLDER  # a number is every axis's
    return out


@functools.cache
def _sources() -> str:
    """A hash of this module's source and of every varigain file it can reach by imports.

    A design is a computation's outcome (its region comes from the law's own run), so a
    change of the code that computes it designs afresh: the version alone served designs that
    a changed integrator no longer gives (measured: the polish scenario's). The same import
    closure as a generated loop's (:func:`varigain.jit.cache.source_fingerprint`): an edit of a
    module it cannot reach (the CLI, the runner) keeps the cache.
    """
    own = Path(__file__).read_text()
    return hashlib.sha256(own.encode() + generated.source_fingerprint(own)).hexdigest()


def _key(doc: dict[str, Any], given: dict[str, list[float]], name: str,
         files: dict[str, str] | None = None) -> str:  # fmt: skip
    """The cache key; ``files``: :func:`file_fingerprints` of ``doc`` if already computed."""
    files = file_fingerprints(doc) if files is None else files
    text = json.dumps({"doc": {"doc": doc, "given": given}, "files": files,
                       "controller": name, "sources": _sources(),
                       "version": __version__, "format": FORMAT}, sort_keys=True,
                      default=str)  # fmt: skip
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _canonical(record: dict[str, Any]) -> str:
    """The record as the cache file holds it (non-finite numbers null), keys sorted."""
    return json.dumps(json.loads(folders.strict_json(record)), sort_keys=True)


def _integrity(record: dict[str, Any]) -> str:
    body = {k: v for k, v in record.items() if k != "integrity"}
    return "sha256:" + hashlib.sha256(_canonical(body).encode()).hexdigest()


def _vector(record: dict[str, Any], key: str, m: int) -> np.ndarray:
    value = record.get(key)
    if not (
        isinstance(value, list)
        and len(value) == m
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise ValueError(f"{key} is not a list of {m} numbers")  # fmt: skip
    arr = np.asarray(value, float)
    if not np.isfinite(arr).all():
        raise ValueError(f"{key} is not finite")
    return arr


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(a, b, rtol=1e-9, atol=1e-12))


def inconsistency(record: Any, key: str, doc: dict[str, Any], exp: Experiment,
                  files: dict[str, str] | None = None) -> str:  # fmt: skip
    """Why a cached design may not be served for ``doc`` ("" when it may).

    The entry must be intact (its integrity hash over its own content), made for this key and
    these files, and self-consistent: xdd_0 the scenario's, a_max = xdd_0 + s (1, .., 1) with
    0 < s <= the certified scale, k_max from eq. (11), the design inputs the scenario's.
    ``files``: :func:`file_fingerprints` of ``doc`` if already computed.
    """
    if not isinstance(record, dict):
        return "it is not a JSON object"
    if record.get("integrity") != _integrity(record):
        return "its integrity hash does not match its content (edited or damaged)"
    if record.get("key") != key:
        return "it was written for another scenario (its key differs from its file name)"
    if record.get("files") != (file_fingerprints(doc) if files is None else files):
        return "the files it was designed from (URDF, MJCF) have changed since"
    m = exp.xdd0.shape[0]
    try:
        a_max, k_max = _vector(record, "a_max_m_s2", m), _vector(record, "k_max_m_s2", m)
        xdd0, ratio = _vector(record, "xdd0_m_s2", m), _vector(record, "ratio", m)
        used, certified = (float(record["scale"][k]) for k in ("used", "certified"))
        spec = record["spec"]
    except (ValueError, TypeError, KeyError) as exc:
        return f"it is malformed ({str(exc) or type(exc).__name__})"
    want = design_spec(doc)
    inputs = {"margin_m": want.margin, "utilisation": want.utilisation,
              "max_force_N": want.max_force, "friction_allowance_N_m": want.friction_allowance,
              "tolerance": want.tolerance}  # fmt: skip
    if not isinstance(spec, dict) or any(spec.get(k) != v for k, v in inputs.items()):
        return "its design inputs ([design]) are not the scenario's"
    if not _close(xdd0, exp.xdd0):
        return "its xdd_0 is not the scenario's bound on the reference acceleration"
    if not (np.isfinite(used) and 0 < used <= certified * (1 + 1e-12)):
        return f"its scale {used!r} is not within (0, the certified {certified!r}]"
    if not (_close(ratio, np.ones(m)) and _close(a_max, xdd0 + used * ratio)):
        return "its a_max is not xdd_0 plus its scale on every axis"
    if not _close(k_max, kmax_from_eq11(a_max, xdd0)):
        return "its k_max does not follow from its a_max by eq. (11)"
    if not isinstance(record.get("check"), dict):
        return "it has no check by simulation"
    return ""


def _read(path: Path, key: str, doc: dict[str, Any], exp: Experiment,
          progress: Callable[[str], None],
          files: dict[str, str] | None = None) -> dict[str, Any] | None:  # fmt: skip
    """The cached design at ``path`` if it may be served; None (with a warning) if not."""
    try:
        found = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        why = f"it cannot be read as JSON ({getattr(exc, 'strerror', None) or exc})"
    else:
        why = inconsistency(found, key, doc, exp, files)
        if not why:
            return dict(found)
    progress(f"warning: the cached design {path} is ignored: {why}; designing afresh")
    return None


def _write(path: Path, record: dict[str, Any], progress: Callable[[str], None]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        files.replace(path, folders.strict_json(record))
    except OSError as exc:  # a read-only home: the design stands, uncached
        progress(f"  (the design is not cached: {exc.strerror or exc})")


def resolve(
    doc: dict[str, Any],
    progress: Callable[[str], None],
    only: list[str] | None = None,
    given: dict[str, np.ndarray] | None = None,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``doc`` with each "auto" a_max (of the controllers in ``only``) designed, and the designs.

    Each design is what ``varigain design`` writes to design.json, with ``cached`` saying
    whether it came from the cache (served only after :func:`inconsistency` found nothing
    wrong with it), ``files`` the hashes of the files it was designed from. The other
    saturating controllers' a_max (or ``given``, by name) are judged on the same certificate,
    so that the report can set them side by side.
    """
    names = autos(doc, only)
    if not names:
        return doc, {}
    out = copy.deepcopy(doc)
    designs: dict[str, dict[str, Any]] = {}
    exp = build(placeholders(doc))
    files = file_fingerprints(doc)  # each file read once
    for name in names:
        if design_spec(doc).objective != "balanced":
            raise ConfigError(
                f"controllers.{name}.a_max = 'auto' designs with design.objective = "
                f"'balanced'; 'ratio' needs a_max's ratio, which 'auto' does not give"
            )
        judged = {k: np.asarray(v, float).tolist() for k, v in (given or {}).items()}
        key = _key(doc, judged, name, files)
        path = cache_dir() / f"{key}.json"
        record = _read(path, key, doc, exp, progress, files)
        if record is None:
            progress(f"designing controllers.{name}.a_max from the drives (cached afterwards)")
            d, check, _ = run_design(exp, name, progress, given)
            record = {**d.as_dict(), "check": check, "key": key, "files": files}
            record["integrity"] = _integrity(record)
            _write(path, record, progress)
            record = {**record, "cached": False}
        else:
            record = {**record, "cached": True}
        out = with_a_max(out, name, record["a_max_m_s2"])
        designs[name] = record
    return out, designs


def redesigned(
    doc: dict[str, Any], name: str, progress: Callable[[str], None]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``doc`` with controller ``name``'s a_max designed from the drives, and the design.

    Its own a_max (if a vector) is judged on the same certificate. The paper report's design
    check and a study's ``"auto"`` value ask the same question, so they share the cache.
    """
    doc = copy.deepcopy(doc)
    own = doc["controllers"][name].get("a_max")
    doc["controllers"][name].pop("kmax", None)
    doc["controllers"][name]["a_max"] = "auto"
    given = {name: np.asarray(own, float)} if isinstance(own, list) else None
    return resolve(doc, progress, only=[name], given=given)


def study_values(
    base: dict[str, Any], axes: list[tuple[str, list[Any]]], progress: Callable[[str], None]
) -> list[tuple[str, list[Any]]]:
    """A study's ``[values]`` with each ``"auto"`` a_max designed for ``base`` (the nominal plant).

    Only ``controllers.NAME.a_max`` takes "auto"; any other key's "auto" is left for the
    point's validation to name.
    """
    out = []
    for key, values in axes:
        parts = key.split(".")
        auto = len(parts) == 3 and parts[0] == "controllers" and parts[2] == "a_max"
        if auto and "auto" in values:
            if parts[1] not in base.get("controllers", {}):
                raise ConfigError(f"[values] {key}: no controller {parts[1]!r} in the scenario")
            resolved, _ = redesigned(base, parts[1], progress)
            a_max = np.asarray(resolved["controllers"][parts[1]]["a_max"], float).tolist()
            values = [a_max if v == "auto" else v for v in values]
        out.append((key, values))
    return out


def designed_check(
    exp: Experiment, name: str, progress: Callable[[str], None]
) -> dict[str, dict[str, Any]]:
    """The paper report's design section: controller ``name``'s a_max designed, and run.

    The design of ``name`` with its a_max set to "auto" (cached like any), a run of the
    designed law with its metrics, and the scenario's Coulomb sweep with it: does the
    variable law's advantage survive to higher friction with an a_max the drives can
    guarantee? Returns {name: the design, with "run" (its metrics) and "sweep"}, for
    ``Experiment.designs``.
    """
    resolved, designs = redesigned(exp.source, name, progress)
    designed = build(resolved, only=[name])
    (c,) = designed.controllers
    progress(f"  {name} with its a_max designed from the drives ...")
    res = simulate(designed.plant, c, designed.trajectory, designed.q0, designed.settings)
    run = designed.summary(res, c)
    sweep = checks.coulomb_sweep(designed, progress) if designed.sweep_scales else {}
    return {name: {**designs[name], "run": run, "sweep": sweep}}
