"""Scenarios as TOML documents: schema, validation, ``--set`` overrides and embedded files.

A scenario names the robot, the trajectory, the environment, the impedance, the plant's
friction, drives and mismatch, one or more controllers, the simulation settings, the metric
windows and the friction sweep. Everything is validated before any simulation; every message
names the key path, what was expected and what came.

The package by concern: :mod:`.schema` (keys, kinds, validation), :mod:`.documents` (embedded
names and files), :mod:`.overrides` (``--set``), :mod:`.build` (the objects of a run) and
:mod:`.path` (the start and the path by inverse kinematics).
"""

from varigain.scenario.build import Experiment, build
from varigain.scenario.documents import (
    describe_source,
    embedded_names,
    embedded_text,
    file_fingerprints,
    is_path,
    load_document,
    parse,
)
from varigain.scenario.overrides import apply_overrides
from varigain.scenario.schema import CONTROLLER_SCHEMA, SCHEMA

__all__ = [
    "CONTROLLER_SCHEMA",
    "SCHEMA",
    "Experiment",
    "apply_overrides",
    "build",
    "describe_source",
    "embedded_names",
    "embedded_text",
    "file_fingerprints",
    "is_path",
    "load_document",
    "parse",
]
