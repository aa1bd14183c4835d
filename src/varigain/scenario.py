"""Scenarios as TOML documents: schema, validation, ``--set`` overrides and embedded files.

A scenario names the robot, the trajectory, the environment, the impedance, the plant's
friction and drives, one or more controllers, the simulation settings, the metric windows and
the friction sweep. Everything is validated before any simulation; every message names the key
path, what was expected and what came.
"""

from __future__ import annotations

import copy
import difflib
import inspect
import math
import os
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from varigain.control.gains import SHAPES, Gains, constant_gains, kmax_from_eq11, saturating_gains
from varigain.control.impedance import TABLE1, Impedance
from varigain.errors import ConfigError, UnreachableError
from varigain.models import SerialChain
from varigain.models.registry import MODELS, model
from varigain.numerics import rounded
from varigain.plant import Friction, PlaneContact
from varigain.simulate import (
    MAX_SUBSTEPS,
    Controller,
    Plant,
    Settings,
    check_records_fit,
)
from varigain.trajectories import Trajectory, circle, enveloped_sine, hold, min_jerk

# -- the schema --------------------------------------------------------------------------------
# A leaf is (kind, constraint, help): kind in str, float, int, bool, vector, matrix, choice;
# "vector" is one finite number per task axis (a scalar is broadcast); "matrix" is (m, m) or
# its diagonal. Keys marked optional may be absent.
_POS, _NONNEG, _ANY = "> 0", ">= 0", ""

TRAJECTORY_KINDS = ("enveloped_sine", "hold", "min_jerk", "circle")
#: The path is checked by IK at least every this many seconds before a run [s], and at least
#: PATH_CHECK_PER_PERIOD times per period of the trajectory's fastest rate.
PATH_CHECK_STEP = 0.02
PATH_CHECK_PER_PERIOD = 50
#: More IK solves than this for the path check is a trajectory too fast to check (or track).
PATH_CHECK_MAX_POINTS = 2_000_000
#: Names become file names: at most this many characters, and no path syntax.
MAX_NAME = 100
GAIN_KINDS = ("constant", "saturating")

SCHEMA: dict[str, Any] = {
    "name": ("str", _ANY, "scenario name"),
    "description": ("str", _ANY, "one line"),
    "robot": {
        "model": ("choice", tuple(MODELS), "registered robot"),
        "start": ("vector", _ANY, "start position [m]"),
        "arm": ("choice", ("right", "left"), "IK branch"),
        "elbow": ("choice", ("up", "down"), "IK branch"),
    },
    "trajectory": {
        "kind": ("choice", TRAJECTORY_KINDS, "trajectory kind"),
        "centre": ("vector", _ANY, "centre [m]"),
        "amplitude": ("vector", _ANY, "amplitude [m]"),
        "rate": ("float", _POS, "envelope rate"),
        "power": ("float", _POS, "envelope power"),
        "frequency": ("float", _ANY, "angular frequency [rad/s]"),
        "point": ("vector", _ANY, "hold point [m]"),
        "start": ("vector", _ANY, "start of the move [m]"),
        "goal": ("vector", _ANY, "goal [m]"),
        "duration": ("float", _POS, "move duration [s]"),
        "t0": ("float", _NONNEG, "move start [s]"),
        "radius": ("float", _POS, "radius [m]"),
        "u": ("vector", _ANY, "first in-plane unit vector"),
        "v": ("vector", _ANY, "second in-plane unit vector"),
        "phase": ("float", _ANY, "phase [rad]"),
    },
    "environment": {
        "enabled": ("bool", _ANY, "contact on"),
        "normal": ("vector", _ANY, "outward normal"),
        "height": ("float", _ANY, "plane offset along the normal [m]"),
        "stiffness": ("float", _NONNEG, "K_m [N/m]"),
        "damping": ("float", _NONNEG, "D_m [N s/m]"),
        "friction": ("float", _NONNEG, "tangential friction coefficient"),
    },
    "impedance": {
        "inertia": ("matrix", _POS, "A [kg]"),
        "damping": ("matrix", _POS, "B [N s/m]"),
        "stiffness": ("matrix", _POS, "K [N/m]"),
    },
    "plant": {
        "friction": {
            "coulomb_scale": ("float", _NONNEG, "Coulomb friction factor"),
            "viscous_scale": ("float", _NONNEG, "viscous friction factor"),
            "velocity_scale": ("float", _POS, "smooth-sign velocity scale [rad/s]"),
            "direction": ("choice", ("motor", "joint"), "which way picks Tc+ or Tc-"),
        },
        "mismatch": {
            "payload": ("float", _NONNEG, "point mass at the tool the model lacks [kg]"),
            "payload_offset": ("xyz", _ANY, "payload position from the tool point [m]"),
            "link_mass_scale": ("jvector", _POS, "factor on each link's mass and inertia"),
        },
        "drives": {
            "limits": ("bool", _ANY, "clip current and voltage"),
            "voltage_limit": ("jvector", _POS, "supply limit per joint [V]"),
            "current_limit": ("jvector", _POS, "current limit per joint [A]"),
            "resistance": ("jvector", _POS, "armature resistance per joint [ohm]"),
        },
    },
    "simulation": {
        "horizon": ("float", _POS, "simulated time [s]"),
        "control_period": ("float", _POS, "control sample time [s]"),
        "plant_substeps": ("int", _POS, "Runge-Kutta steps per control period"),
        "plant_step": ("float", _POS, "Runge-Kutta step [s], instead of plant_substeps"),
        "max_condition": ("float", _POS, "condition-number guard"),
        "joint_limit_guard": ("bool", _ANY, "stop at joint limits"),
        "max_joint_speed": ("float", _POS, "divergence guard on joint speeds [rad/s]"),
        "max_memory_gb": ("float", _POS, "memory budget of the run [GB]"),
    },
    "metrics": {
        "steady_start": ("float", _NONNEG, "start of the steady window [s]"),
        "settling_band": ("float", _POS, "settling band [m]"),
    },
    "sweep": {"coulomb_scales": ("list", _NONNEG, "Coulomb scales of the sweep")},
}
CONTROLLER_SCHEMA: dict[str, Any] = {
    "gains": ("choice", GAIN_KINDS, "gain law"),
    "kp": ("vector", _POS, "k_p [1/s^2]"),
    "kv": ("vector", _POS, "K_v [1/s] (constant gains; default 2 sqrt(k_p))"),
    "a_max": ("vector", _POS, "a_max [m/s^2] of eq. (11)"),
    "kmax": ("vector", _POS, "k_max [m/s^2] given directly instead of eq. (11)"),
    "shape": ("choice", tuple(SHAPES), "shape function of Remark 1"),
    "velocity_scale": ("vector", _POS, "v_0 of eq. (10) [m/s] (default sqrt(k_max / k_p))"),
    "force_feedforward": ("bool", _ANY, "add J^T f_m"),
}
REQUIRED = {
    "robot": ("model", "start"),
    "trajectory": ("kind",),
    "simulation": ("horizon", "control_period"),
}
TRAJECTORY_KEYS = {
    "enveloped_sine": ("centre", "amplitude"),
    "hold": ("point",),
    "min_jerk": ("start", "goal", "duration"),
    "circle": ("centre", "radius", "frequency"),
}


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


# -- overrides ---------------------------------------------------------------------------------
def apply_overrides(doc: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides (dotted key paths, TOML values) to a copy of ``doc``."""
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
        _schema_leaf(parts, key)
        node = out
        for p in parts[:-1]:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {p!r} is a value, not a table")
            node = child
        node[parts[-1]] = value
    return out


def _schema_leaf(parts: list[str], key: str) -> Any:
    node: Any = SCHEMA
    for i, p in enumerate(parts):
        if node is SCHEMA and p == "controllers":
            if len(parts) != 3:
                raise ConfigError(f"--set {key}: expected controllers.NAME.KEY")
            return _lookup(CONTROLLER_SCHEMA, parts[2], f"controllers.{parts[1]}")
        if not isinstance(node, dict):
            raise ConfigError(f"--set {key}: {'.'.join(parts[:i])} is a value, not a table")
        node = _lookup(node, p, ".".join(parts[:i]))
    if isinstance(node, dict):
        raise ConfigError(f"--set {key}: that is a table; set one of its keys")
    return node


def _lookup(table: dict[str, Any], name: str, where: str) -> Any:
    if name in table:
        return table[name]
    path = f"{where}.{name}" if where else name
    close = difflib.get_close_matches(name, list(table), n=1)
    hint = f"; did you mean '{f'{where}.' if where else ''}{close[0]}'?" if close else ""
    raise ConfigError(f"unknown key '{path}'{hint}")


# -- validation --------------------------------------------------------------------------------
def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check_leaf(spec: tuple[str, Any, str], value: Any, path: str, m: int, n: int) -> Any:
    kind, constraint, help_ = spec

    def fail(expected: str) -> ConfigError:
        return ConfigError(f"{path}: expected {expected} ({help_}); got {_describe(value)}")

    def bound(x: float) -> bool:
        return (constraint != _POS or x > 0) and (constraint != _NONNEG or x >= 0)

    word = (
        {_POS: " > 0", _NONNEG: " >= 0"}.get(constraint, "") if isinstance(constraint, str) else ""
    )
    if kind == "str":
        if not isinstance(value, str):
            raise fail("a string")
        return value
    if kind == "choice":
        if not isinstance(value, str) or value not in constraint:
            raise fail("one of " + ", ".join(repr(c) for c in constraint))
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise fail("true or false")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or not bound(value):
            raise fail(f"an integer{word}")
        return value
    if kind == "float":
        if not _finite(value) or not bound(float(value)):
            raise fail(f"a finite number{word}")
        if 0 < abs(value) < sys.float_info.min:
            raise fail(f"a finite number{word} of normal size (this one is subnormal)")
        return float(value)
    if kind in ("vector", "jvector", "xyz"):
        size = {"vector": m, "jvector": n, "xyz": 3}[kind]
        if _finite(value):
            value = [value] * size
        if (
            not isinstance(value, list)
            or len(value) != size
            or not all(_finite(v) and bound(float(v)) for v in value)
        ):
            raise fail(f"a list of {size} finite numbers{word} (or one number for all)")
        if any(0 < abs(v) < sys.float_info.min for v in value):
            raise fail(f"finite numbers{word} of normal size (one is subnormal)")
        return [float(v) for v in value]
    if kind == "list":
        if not isinstance(value, list) or not all(_finite(v) and bound(v) for v in value):
            raise fail(f"a list of finite numbers{word} (empty: no sweep)")
        return [float(v) for v in value]
    # matrix: (m, m) or its diagonal; definiteness is checked when it is built
    if _finite(value):
        value = [value] * m
    if isinstance(value, list) and len(value) == m and all(_finite(v) for v in value):
        return [float(v) for v in value]
    if (
        isinstance(value, list)
        and len(value) == m
        and all(isinstance(r, list) and len(r) == m and all(_finite(v) for v in r) for r in value)
    ):
        return [[float(v) for v in r] for r in value]
    raise fail(f"a {m}x{m} matrix of finite numbers or its diagonal of {m}")


def _check_table(schema: dict[str, Any], doc: Any, path: str, m: int, n: int) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise ConfigError(f"{path or 'scenario'}: expected a table; got {_describe(doc)}")
    out: dict[str, Any] = {}
    for key, value in doc.items():
        where = f"{path}.{key}" if path else key
        if not path and key == "controllers":
            continue
        spec = _lookup(schema, key, path)
        if isinstance(spec, dict):
            out[key] = _check_table(spec, value, where, m, n)
        else:
            out[key] = _check_leaf(spec, value, where, m, n)
    for key in REQUIRED.get(path, ()):
        if key not in out:
            raise ConfigError(f"{path}.{key} is required ({schema[key][2]}); it is missing")
    return out


@dataclass(frozen=True)
class Experiment:
    """A validated scenario, built into the objects the simulation takes."""

    name: str
    description: str
    document: dict[str, Any]
    robot: SerialChain
    q0: np.ndarray
    trajectory: Trajectory
    plant: Plant
    controllers: tuple[Controller, ...]
    settings: Settings
    steady_start: float
    settling_band: float
    sweep_scales: tuple[float, ...]
    kmax: dict[str, list[float]]


def build(doc: dict[str, Any], only: list[str] | None = None) -> Experiment:
    """Validate a scenario document and build its objects (nothing is simulated).

    Args:
        doc: the parsed TOML document (after overrides).
        only: controller names to keep (``--controller``); all when None.
    """
    robot_doc = doc.get("robot", {})
    if not isinstance(robot_doc, dict):
        raise ConfigError(f"robot: expected a table; got {_describe(robot_doc)}")
    name = robot_doc.get("model", "puma560")
    if not isinstance(name, str) or name not in MODELS:
        raise ConfigError(
            f"robot.model: expected one of {', '.join(repr(k) for k in MODELS)} "
            f"(registered robot); got {_describe(name)}"
        )
    robot = model(name)
    n = m = robot.dof
    checked = _check_table(SCHEMA, doc, "", m, n)
    for section in REQUIRED:
        if section not in checked:
            raise ConfigError(f"[{section}] is required; it is missing")
    controllers_doc = doc.get("controllers")
    if not isinstance(controllers_doc, dict) or not controllers_doc:
        raise ConfigError(
            "[controllers] must define at least one controller, e.g. [controllers.pd]"
        )
    ctrl_checked = {}
    _check_name(checked.get("name", "scenario"), "name")
    for cname, cdoc in controllers_doc.items():
        _check_name(cname, f"controllers.{cname}")
        ctrl_checked[cname] = _check_table(CONTROLLER_SCHEMA, cdoc, f"controllers.{cname}", m, n)
    if only:
        for o in only:
            if o not in ctrl_checked:
                raise ConfigError(
                    f"--controller {o!r} is not in the scenario; expected one of: "
                    f"{', '.join(ctrl_checked)}"
                )
        ctrl_checked = {k: v for k, v in ctrl_checked.items() if k in only}

    sim = checked["simulation"]
    settings = _wrap(
        "simulation",
        # the keys are Settings' fields (plant_step becomes plant_substeps): its defaults apply
        lambda: Settings(
            **{k: v for k, v in sim.items() if k not in ("plant_step", "plant_substeps")},
            plant_substeps=_substeps(sim),
        ),  # fmt: skip
    )
    _wrap("simulation.horizon", lambda: check_records_fit(settings, n, m))
    trajectory = _trajectory(checked["trajectory"])
    nyquist = np.pi / settings.control_period
    if trajectory.bandwidth() >= nyquist:
        raise ConfigError(
            f"trajectory: its fastest rate {trajectory.bandwidth():.6g} rad/s must lie below the "
            f"Nyquist rate of the control period, pi / {settings.control_period:g} s = "
            f"{nyquist:.6g} rad/s"
        )
    plant = _plant(robot, checked)
    imp = {**TABLE1, **checked.get("impedance", {})}
    impedance = Impedance(  # its messages name the matrix: "impedance stiffness K ..."
        *(np.broadcast_to(np.asarray(imp[k], float), (m,)) if np.ndim(imp[k]) == 0 else imp[k]
          for k in ("inertia", "damping", "stiffness"))
    )  # fmt: skip
    kmax: dict[str, list[float]] = {}
    controllers = []
    for cname, c in ctrl_checked.items():
        gains = _gains(cname, c, trajectory, settings.horizon, m, kmax)
        extra = {"force_feedforward": c["force_feedforward"]} if "force_feedforward" in c else {}
        controllers.append(Controller(cname, gains, impedance, model=robot, **extra))
    start = robot_doc["start"]
    q0 = _start_and_path(robot, checked["robot"], trajectory, settings.horizon, start)
    metrics = checked.get("metrics", {})
    steady_start = metrics.get("steady_start", 5.0)
    if steady_start >= settings.horizon:
        raise ConfigError(
            f"metrics.steady_start: expected a time before the end of the run "
            f"(simulation.horizon = {settings.horizon:g} s); got {steady_start:g} s"
        )
    sweep = checked.get("sweep", {})
    return Experiment(
        name=checked.get("name", "scenario"),
        description=checked.get("description", ""),
        document=doc,
        robot=robot,
        q0=q0,
        trajectory=trajectory,
        plant=plant,
        controllers=tuple(controllers),
        settings=settings,
        steady_start=steady_start,
        settling_band=metrics.get("settling_band", 1e-3),
        sweep_scales=tuple(sweep.get("coulomb_scales", ())),
        kmax=kmax,
    )


def _check_name(name: str, key: str) -> None:
    """Names become file and folder names: refuse anything that is not one plain name."""
    bad = next((c for c in name if ord(c) < 32 or ord(c) == 127), None)
    why = (
        "it is empty" if not name
        else f"it has {len(name)} characters" if len(name) > MAX_NAME
        else "it contains a path separator" if "/" in name or "\\" in name
        else "it contains '..'" if ".." in name
        else f"it contains the control character {bad!r}" if bad is not None
        else "it is '.'" if name == "."
        else ""
    )  # fmt: skip
    if why:
        raise ConfigError(
            f"{key}: expected a name usable as a file name (1 to {MAX_NAME} characters, no "
            f"path separators, no '..', no control characters); got {_describe(name)}: {why}"
        )


def _substeps(sim: dict[str, Any]) -> int:
    if "plant_step" not in sim:
        return int(sim.get("plant_substeps", 1))
    if "plant_substeps" in sim:
        raise ConfigError("give plant_step or plant_substeps, not both")
    period, step = sim["control_period"], sim["plant_step"]
    ratio = period / step
    if not ratio <= MAX_SUBSTEPS:
        raise ConfigError(
            f"simulation.plant_step: expected a step of at least control_period / {MAX_SUBSTEPS} "
            f"= {period / MAX_SUBSTEPS:.3g} s; got {step!r} s"
        )
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ConfigError(
            f"simulation.plant_step: expected a step that divides the control period "
            f"{period!r} s into a whole number of steps; got {step!r} s"
        )
    return int(round(ratio))


def _wrap(path: str, make: Any) -> Any:
    try:
        return make()
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _trajectory(t: dict[str, Any]) -> Trajectory:
    kind = t["kind"]
    for key in TRAJECTORY_KEYS[kind]:
        if key not in t:
            raise ConfigError(f"trajectory.{key} is required for kind {kind!r}; it is missing")
    # each kind's function takes its keys by name, with its own defaults for those not given
    makers: dict[str, Callable[..., Trajectory]] = {
        "enveloped_sine": enveloped_sine,
        "hold": hold,
        "min_jerk": min_jerk,
        "circle": circle,
    }
    make = makers[kind]  # fmt: skip
    given = {k: v for k, v in t.items() if k != "kind"}
    allowed = list(inspect.signature(make).parameters)
    for key in given:
        if key not in allowed:
            raise ConfigError(f"trajectory.{key} does not apply to kind {kind!r}; its keys are: "
                              f"{', '.join(allowed)}")  # fmt: skip
    return _wrap("trajectory", lambda: make(**given))


def _plant(robot: SerialChain, checked: dict[str, Any]) -> Plant:
    plant_doc = checked.get("plant", {})
    fr = plant_doc.get("friction", {})
    friction = Friction(**fr)  # the keys are its fields; its defaults are the scenario's
    env = checked.get("environment", {})
    # its keys are PlaneContact's fields and its defaults apply, but for the normal: along the
    # last task axis (z for the PUMA), whatever the task's dimension
    normal = list(np.eye(len(robot.task_axes))[-1])
    contact = _wrap("environment", lambda: PlaneContact(**{"normal": normal, **env}))
    drives_doc = plant_doc.get("drives", {})
    if robot.drives is None:
        raise ConfigError(f"robot.model {robot.name!r} has no drive data")
    drives = replace(
        robot.drives,
        **{k: np.array(drives_doc[k]) for k in ("voltage_limit", "current_limit", "resistance")
           if k in drives_doc},
    )  # fmt: skip
    # the plant is the robot as it really is: the scenario's robot with its mismatch, which
    # the controllers' model (the robot as given) does not know
    mis = plant_doc.get("mismatch", {})
    real = _wrap("plant.mismatch", lambda: replace(robot, drives=drives).with_mismatch(
        mis.get("payload", 0.0), mis.get("payload_offset", (0.0, 0.0, 0.0)),
        mis.get("link_mass_scale")))  # fmt: skip
    return Plant(real, friction, contact, drives_doc.get("limits", True))


def _gains(
    name: str,
    c: dict[str, Any],
    trajectory: Trajectory,
    horizon: float,
    m: int,
    kmax_out: dict[str, list[float]],
) -> Gains:
    path = f"controllers.{name}"
    if "gains" not in c:
        raise ConfigError(f"{path}.gains is required ('constant' or 'saturating'); it is missing")
    if "kp" not in c:
        raise ConfigError(f"{path}.kp is required (k_p [1/s^2]); it is missing")
    if c["gains"] == "constant":
        for key in ("a_max", "kmax", "shape", "velocity_scale"):
            if key in c:
                raise ConfigError(f"{path}.{key} applies to saturating gains only; remove it")
        return constant_gains(c["kp"], c.get("kv"))
    if "kv" in c:
        raise ConfigError(f"{path}.kv applies to constant gains only; eq. (10) defines K_v")
    if ("a_max" in c) == ("kmax" in c):
        raise ConfigError(f"{path}: give exactly one of a_max (then eq. 11 gives k_max) or kmax")
    if "kmax" in c:
        kmax = np.array(c["kmax"])
    else:
        xdd0 = trajectory.peak_acceleration(horizon)
        kmax = _wrap(f"{path}.a_max", lambda: kmax_from_eq11(c["a_max"], xdd0))
    kmax_out[name] = [float(v) for v in kmax]
    options = {k: c[k] for k in ("shape", "velocity_scale") if k in c}
    return saturating_gains(c["kp"], kmax, **options)


def _start_and_path(
    robot: SerialChain, r: dict[str, Any], traj: Trajectory, horizon: float, start: Any
) -> np.ndarray:
    """IK of the start and of the path, against limits and singularity.

    The path is sampled densely enough for its own rate (module constants), so that it cannot
    leave the workspace between two checked points unnoticed.
    """
    arm, elbow = r.get("arm", "right"), r.get("elbow", "up")
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]

    def solve(x: np.ndarray, what: str) -> np.ndarray:
        try:
            q = robot.inverse_kinematics(x, arm, elbow)
        except UnreachableError as exc:
            raise ConfigError(f"{what}: {exc}") from None
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise ConfigError(
                f"{what}: x = {rounded(x)} m needs joint {j + 1} at "
                f"{np.degrees(q[j]):.2f} deg, outside its limits [{np.degrees(lo[j]):.1f}, "
                f"{np.degrees(hi[j]):.1f}] deg ({arm} arm, elbow {elbow})"
            )
        cond = np.linalg.cond(robot.jacobian(q), "fro")
        if cond > 1e4:
            raise ConfigError(
                f"{what}: x = {rounded(x)} m is too close to a singularity "
                f"(condition number of J {cond:.3g} > 1e4)"
            )
        return q

    q0 = solve(np.array(start, dtype=float), "robot.start")
    rate = traj.bandwidth()
    step = PATH_CHECK_STEP if rate == 0 else min(
        PATH_CHECK_STEP, 2 * np.pi / rate / PATH_CHECK_PER_PERIOD)  # fmt: skip
    if horizon / step > PATH_CHECK_MAX_POINTS:
        raise ConfigError(
            f"trajectory: checking the path every {step:.3g} s ({PATH_CHECK_PER_PERIOD} points "
            f"per period of its fastest rate, {rate:.6g} rad/s) over {horizon:g} s needs more "
            f"than {PATH_CHECK_MAX_POINTS} points; slow the trajectory or shorten the horizon"
        )
    times = np.arange(0.0, horizon + 1e-12, step)
    positions = traj.sample(times)[0]
    for t, x in zip(times, positions, strict=True):
        solve(x, f"trajectory at t = {t:.2f} s")
    return q0
