"""``controllers.NAME.a_max = "auto"``: the design of ``varigain design``, run before the build.

:func:`resolve` returns the scenario document with every such a_max replaced by the designed
value, and what each design found (for the report and ``scenario show``). Designs are cached
by the scenario's values: the key is a hash of the whole document (the controller's a_max
still "auto"), the controller's name, the package version and :data:`FORMAT`, so any change of
robot, path, drives, gains or design inputs designs afresh. The cache is varigain's own folder
(``$VARIGAIN_DESIGN_CACHE``, else ``designs`` in the folder of varigain's generated code,
:func:`varigain.models.codegen.cache_dir`): one JSON file per design, written whole (a
temporary file, then renamed); nothing else is touched.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from varigain import __version__, checks, outputs
from varigain.design_job import run_design, spec_of, with_a_max
from varigain.errors import ConfigError
from varigain.models import codegen
from varigain.scenario import Experiment, build
from varigain.simulate import simulate

#: Bumped whenever a cached design's meaning or content changes.
FORMAT = 1
#: The a_max an "auto" controller is built with while another one is designed: any value
#: above xdd_0 lets the scenario build; the balanced objective does not read it.
PLACEHOLDER = 1.0e6


def cache_dir() -> Path:
    """Where designs are cached."""
    if os.environ.get("VARIGAIN_DESIGN_CACHE"):
        return Path(os.environ["VARIGAIN_DESIGN_CACHE"])
    return codegen.cache_dir() / "designs"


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


def _key(doc: dict[str, Any], name: str) -> str:
    text = json.dumps({"doc": doc, "controller": name, "version": __version__,
                       "format": FORMAT}, sort_keys=True, default=str)  # fmt: skip
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _read(path: Path) -> dict[str, Any] | None:
    try:
        found = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return found if isinstance(found, dict) and "a_max_m_s2" in found else None


def _write(path: Path, record: dict[str, Any], progress: Callable[[str], None]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(outputs.strict_json(record))
        os.replace(tmp, path)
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
    whether it came from the cache. The other saturating controllers' a_max (or ``given``,
    by name) are judged on the same certificate, so that the report can set them side by
    side.
    """
    names = autos(doc, only)
    if not names:
        return doc, {}
    out = copy.deepcopy(doc)
    designs: dict[str, dict[str, Any]] = {}
    for name in names:
        if spec_of(doc).objective != "balanced":
            raise ConfigError(
                f"controllers.{name}.a_max = 'auto' designs with design.objective = "
                f"'balanced'; 'ratio' needs a_max's ratio, which 'auto' does not give"
            )
        judged = {k: np.asarray(v, float).tolist() for k, v in (given or {}).items()}
        path = cache_dir() / f"{_key({'doc': doc, 'given': judged}, name)}.json"
        record = _read(path)
        if record is None:
            progress(f"designing controllers.{name}.a_max from the drives (cached afterwards)")
            d, check, _ = run_design(build(placeholders(doc)), name, progress, given)
            record = {**d.as_dict(), "check": check}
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
    resolved, designs = redesigned(exp.document, name, progress)
    designed = build(resolved, only=[name])
    (c,) = designed.controllers
    progress(f"  {name} with its a_max designed from the drives ...")
    res = simulate(designed.plant, c, designed.trajectory, designed.q0, designed.settings)
    run = designed.summary(res, c)
    sweep = checks.coulomb_sweep(designed, progress) if designed.sweep_scales else {}
    return {name: {**designs[name], "run": run, "sweep": sweep}}
