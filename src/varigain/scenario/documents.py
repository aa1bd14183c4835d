"""Scenario documents: embedded scenarios by name, files by path, TOML parsing."""

from __future__ import annotations

import hashlib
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

    Args:
        source: an embedded scenario's name (``paper``), or a path to a TOML file.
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
    return _beside(parse(text, source), path.parent), text


def _beside(doc: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``doc`` with the relative file paths it names taken from ``folder`` (the file's own).

    A scenario file and its URDF or MJCF travel together, so ``urdf = "arm.urdf"`` means the
    file beside the scenario, wherever the command runs (a path given by ``--set`` is the
    command line's, relative to the current folder).
    """
    for table, key in REFERENCED_FILES:
        section = doc.get(table)
        value = section.get(key) if isinstance(section, dict) else None
        if isinstance(value, str) and value and not os.path.isabs(value):
            section[key] = os.path.normpath(os.path.join(folder, value))  # type: ignore[index]
    return doc


def parse(text: str, source: str = "<scenario>") -> dict[str, Any]:
    """TOML text to a document, with TOML syntax errors as ConfigError."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from None


#: The keys whose value names a file the scenario's results depend on.
REFERENCED_FILES = (("robot", "urdf"), ("plant", "mjcf"), ("system", "file"), ("system", "sympy"))


def file_fingerprints(doc: dict[str, Any]) -> dict[str, str]:
    """The SHA-256 of every file ``doc`` refers to, by key (``robot.urdf``, ``plant.mjcf``).

    What a result depends on is in its identity: a design cached for a URDF, or a sweep's
    stored point, is found again only while the file's contents are the same. A file that
    cannot be read has its reason in place of a hash (the build then names the fault).
    """
    found: dict[str, str] = {}
    for table, key in REFERENCED_FILES:
        section = doc.get(table)
        value = section.get(key) if isinstance(section, dict) else None
        if not isinstance(value, str):
            continue
        try:
            digest = "sha256:" + hashlib.sha256(Path(value).read_bytes()).hexdigest()
        except OSError as exc:
            digest = f"unreadable: {exc.strerror or exc}"
        found[f"{table}.{key}"] = digest
    return found
