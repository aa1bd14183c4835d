"""Studies: a sweep written down as a file, shipped by name (``varigain sweep --study NAME``).

A study names its scenario, its controllers, its ``grid`` specs (as ``--grid`` takes them) and
``[values]``: keys with their values given whole, a vector or ``"auto"`` too (an a_max
designed from the drives for the study's base scenario, resolved once before the sweep, since
a designer designs for the nominal plant and then asks how the design fares off it).
``[set]`` edits the scenario before the sweep, as ``--set`` does (which comes after it): a
table of scenario keys, nested tables allowed, so a study can add the controllers it
compares (``[set.controllers.clipped]``). Its controllers may name a peer as well
(:data:`varigain.sweep.points.PEERS`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from varigain.errors import ConfigError
from varigain.scenario.overrides import toml_value

KEYS = {"description", "scenario", "controllers", "grid", "random", "samples", "seed", "values",
        "set"}  # fmt: skip


@dataclass(frozen=True)
class Study:
    """A study's sweep: see the module doc."""

    name: str
    scenario: str
    description: str = ""
    controllers: list[str] | None = None
    grid: list[str] = field(default_factory=list)
    random: list[str] = field(default_factory=list)
    samples: int = 0
    seed: int = 0
    values: list[tuple[str, list[Any]]] = field(default_factory=list)
    set: list[str] = field(default_factory=list)  # KEY=VALUE, as --set takes them


def names() -> list[str]:
    """The studies shipped with the package."""
    folder = resources.files("varigain") / "studies"
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir()
                  if p.name.endswith(".toml"))  # fmt: skip


def load(source: str) -> Study:
    """The study named ``source`` (shipped) or in the TOML file ``source``."""
    if source.endswith(".toml") or "/" in source:
        try:
            text = Path(source).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--study {source}: cannot read the file ({exc})") from None
    elif source in names():
        text = (resources.files("varigain") / "studies" / f"{source}.toml").read_text()
    else:
        raise ConfigError(f"--study {source}: unknown study; expected one of "
                          f"{', '.join(names())} or a TOML file")  # fmt: skip
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--study {source} is not valid TOML: {exc}") from None
    return parse(doc, source)


def parse(doc: dict[str, Any], source: str) -> Study:
    """A study document checked key by key."""
    where = f"--study {source}"
    unknown = sorted(set(doc) - KEYS)
    if unknown:
        expected = ", ".join(sorted(KEYS))
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; expected {expected}")
    if not isinstance(doc.get("scenario"), str):
        raise ConfigError(f"{where}: 'scenario' must name a scenario (text); "
                          f"got {doc.get('scenario')!r}")  # fmt: skip
    for key in ("grid", "random", "controllers"):
        v = doc.get(key, [])
        if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise ConfigError(f"{where}: {key!r} must be a list of texts; got {v!r}")
    for key in ("samples", "seed"):
        v = doc.get(key, 0)
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
            raise ConfigError(f"{where}: {key!r} must be a whole number >= 0; got {v!r}")
    values = doc.get("values", {})
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: [values] must be a table of KEY = [values]; got {values!r}")
    axes = []
    for key, v in values.items():
        if not (isinstance(v, list) and v):
            raise ConfigError(f"{where}: values.{key!r} must be a non-empty list; got {v!r}")
        axes.append((key, v))
    edits = doc.get("set", {})
    if not isinstance(edits, dict):
        raise ConfigError(f"{where}: [set] must be a table of scenario keys; got {edits!r}")
    return Study(
        name=source, scenario=doc["scenario"], description=str(doc.get("description", "")),
        controllers=doc.get("controllers") or None, grid=doc.get("grid", []),
        random=doc.get("random", []), samples=doc.get("samples", 0), seed=doc.get("seed", 0),
        values=axes, set=_overrides(edits),
    )  # fmt: skip


def _overrides(table: dict[str, Any], prefix: str = "") -> list[str]:
    """A nested table of scenario keys as ``KEY=VALUE`` overrides (values in TOML's syntax)."""
    out = []
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out += _overrides(value, path + ".")
        else:
            out.append(f"{path}={toml_value(value)}")
    return out
