"""Scenario documents: embedded scenarios by name, files by path, TOML parsing."""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from varigain.errors import ConfigError


def embedded_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files("varigain") / "scenarios"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def embedded_text(name: str) -> str:
    """The TOML text of an embedded scenario."""
    if name not in embedded_names():
        raise ConfigError(
            f"unknown scenario {name!r}; expected a file path or one of: "
            f"{', '.join(embedded_names())}"
        )
    return (resources.files("varigain") / "scenarios" / f"{name}.toml").read_text()


def is_path(source: str) -> bool:
    """True when ``source`` names a file: it ends in .toml or contains a path separator."""
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return source.endswith(".toml") or any(sep in source for sep in seps)


def describe_source(source: str) -> str:
    """'the embedded scenario NAME' or 'the file PATH': what :func:`load_document` read."""
    return f"the file {source}" if is_path(source) else f"the embedded scenario {source!r}"


def load_document(source: str) -> tuple[dict[str, Any], str]:
    """Parse an embedded scenario name or a TOML file path; returns (document, its text).

    A source is a file only when it is clearly a path (:func:`is_path`); otherwise it is an
    embedded scenario's name, so a file or folder called ``paper`` in the current folder
    never shadows the embedded ``paper``.
    """
    if not is_path(source):
        if source not in embedded_names():
            raise ConfigError(
                f"unknown scenario {source!r}; expected an embedded scenario "
                f"({', '.join(embedded_names())}) or a file path ending in .toml or containing /"
            )
        return parse(embedded_text(source), source), embedded_text(source)
    path = Path(source)
    if not path.is_file():
        why = "is a folder" if path.is_dir() else "does not exist"
        raise ConfigError(f"scenario file {source} {why}; expected a TOML file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read scenario file {source}: {exc}") from None
    return parse(text, source), text


def parse(text: str, source: str = "<scenario>") -> dict[str, Any]:
    """TOML text to a document, with TOML syntax errors as ConfigError."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from None
