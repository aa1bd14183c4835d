"""``--set KEY=VALUE`` overrides: dotted key paths checked against the schema; TOML values."""

from __future__ import annotations

import copy
import json
import tomllib
from typing import Any

from varigain.errors import ConfigError
from varigain.scenario.schema import CONTROLLER_SCHEMA, SCHEMA, _lookup


# -- overrides ---------------------------------------------------------------------------------
def toml_value(value: Any) -> str:
    """``value`` (a number, bool, text or list of them) as TOML writes it, for ``KEY=VALUE``.

    Python's repr is TOML for numbers (nan and inf included) but not for booleans (True).
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def apply_overrides(doc: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides (dotted key paths, TOML values) to a copy of ``doc``.

    Args:
        doc: the scenario document (left as it is).
        overrides: ``KEY=VALUE`` items, as ``--set`` takes them.
    """
    out = copy.deepcopy(doc)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set expects KEY=VALUE; got {item!r}")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or any(not p for p in parts):
            raise ConfigError(
                f"--set key must be a dotted path like simulation.horizon; got {key!r}"
            )
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare word, e.g. shape=atan
        _schema_leaf(parts, key, "system" in doc)
        node = out
        for p in parts[:-1]:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {p!r} is a value, not a table")
            node = child
        node[parts[-1]] = value
    return out


def _schema_leaf(parts: list[str], key: str, system: bool = False) -> Any:
    """The schema's entry for ``key``; ``system``: the document is a system beyond arms'."""
    node: Any = SCHEMA
    controllers = CONTROLLER_SCHEMA
    if system or parts[0] == "system":  # a system's tables (varigain.scenario.system)
        from varigain.scenario.system import SYSTEM_CONTROLLER, SYSTEM_TABLE

        node = {"system": SYSTEM_TABLE} if parts[0] == "system" else SCHEMA
        controllers = SYSTEM_CONTROLLER
    for i, p in enumerate(parts):
        if node is SCHEMA and p == "controllers":
            if len(parts) != 3:
                raise ConfigError(f"--set {key}: expected controllers.NAME.KEY")
            return _lookup(controllers, parts[2], f"controllers.{parts[1]}")
        if not isinstance(node, dict):
            raise ConfigError(f"--set {key}: {'.'.join(parts[:i])} is a value, not a table")
        node = _lookup(node, p, ".".join(parts[:i]))
    if isinstance(node, dict):
        raise ConfigError(f"--set {key}: that is a table; set one of its keys")
    return node
