"""Robots by name, for scenarios and the command line."""

from __future__ import annotations

from collections.abc import Callable

from varigain.errors import ConfigError
from varigain.models.chain import SerialChain
from varigain.models.planar2 import planar2
from varigain.models.puma560 import puma560

MODELS: dict[str, Callable[[], SerialChain]] = {"puma560": puma560, "planar2": planar2}


def model(name: str) -> SerialChain:
    """The registered robot called ``name``."""
    try:
        factory = MODELS[name]
    except KeyError:
        known = ", ".join(sorted(MODELS))
        raise ConfigError(f"unknown robot model {name!r}; expected one of: {known}") from None
    return factory()
