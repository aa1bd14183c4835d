"""The scenario schema and its validation: every key, its kind, bound and help.

Every message names the key path, what was expected and what came.
"""

from __future__ import annotations

import difflib
import math
import sys
from typing import Any

from varigain.control.gains import SHAPES
from varigain.errors import ConfigError
from varigain.robots.registry import MODELS

# -- the schema --------------------------------------------------------------------------------
# A leaf is (kind, constraint, help): kind in str, float, int, bool, vector, matrix, choice;
# "vector" is one finite number per task axis (a scalar is broadcast), "pvector" one per
# position axis (a pose task's rows without its orientation's); "matrix" is (m, m) or its
# diagonal. Keys marked optional may be absent.
_POS, _NONNEG, _ANY = "> 0", ">= 0", ""

TRAJECTORY_KINDS = ("enveloped_sine", "hold", "min_jerk", "circle")
#: Names become file names: at most this many characters, and no path syntax.
MAX_NAME = 100
GAIN_KINDS = ("constant", "saturating")

SCHEMA: dict[str, Any] = {
    "name": ("str", _ANY, "scenario name"),
    "description": ("str", _ANY, "one line"),
    "robot": {
        "model": ("choice", tuple(MODELS), "registered robot"),
        "urdf": (
            "str",
            _ANY,
            "a URDF file, instead of a registered robot (relative: to the scenario file's folder)",
        ),
        "tip": ("str", _ANY, "the URDF link whose origin is the tool point"),
        "base": ("str", _ANY, "the URDF link whose frame is the base frame"),
        "locked": ("floats", _ANY, "URDF joints held fixed: name = value [rad]"),
        "posture": ("jvector", _ANY, "home posture [rad] where numerical IK starts"),
        "start": ("pvector", _ANY, "start position [m]"),
        "arm": ("choice", ("right", "left"), "IK branch"),
        "elbow": ("choice", ("up", "down"), "IK branch"),
    },
    "task": {  # what the law controls (varigain.tasks)
        "kind": ("choice", ("position", "pose"), "the tool point, or the tool's pose"),
        "frame": (
            "xyz",
            _ANY,
            "a pose's task frame R_f, the orientation held, as a rotation vector in the "
            "base frame [rad] (default: the tool at the start turned normal to the plane)",
        ),
        "rotation": (
            "xyz",
            _ANY,
            "slerp of the orientation from R_f to R_f exp(rotation), a rotation vector "
            "in R_f [rad] (default: held)",
        ),
        "rotation_start": ("float", _NONNEG, "start of the slerp [s]"),
        "rotation_duration": ("float", _POS, "duration of the slerp [s]"),
    },
    "trajectory": {
        "kind": ("choice", TRAJECTORY_KINDS, "trajectory kind"),
        "centre": ("pvector", _ANY, "centre [m]"),
        "amplitude": ("pvector", _ANY, "amplitude [m]"),
        "rate": ("float", _POS, "envelope rate"),
        "power": ("float", _POS, "envelope power"),
        "frequency": ("float", _ANY, "angular frequency [rad/s]"),
        "point": ("pvector", _ANY, "hold point [m]"),
        "start": ("pvector", _ANY, "start of the move [m]"),
        "goal": ("pvector", _ANY, "goal [m]"),
        "duration": ("float", _POS, "move duration [s]"),
        "t0": ("float", _NONNEG, "move start [s]"),
        "radius": ("float", _POS, "radius [m]"),
        "u": ("pvector", _ANY, "first in-plane unit vector"),
        "v": ("pvector", _ANY, "second in-plane unit vector"),
        "phase": ("float", _ANY, "phase [rad]"),
        "approach": ("float", _POS, "a planned min-jerk approach from the start [s]"),
    },
    "environment": {
        "enabled": ("bool", _ANY, "contact on"),
        "normal": ("pvector", _ANY, "outward normal"),
        "height": ("float", _ANY, "plane offset along the normal [m]"),
        "stiffness": ("float", _NONNEG, "K_m [N/m]"),
        "damping": ("float", _NONNEG, "D_m [N s/m]"),
        "friction": ("float", _NONNEG, "tangential (Coulomb) friction coefficient mu [-]"),
        "slip_velocity": ("float", _POS, "sliding speed of the smoothed drag's knee [m/s]"),
    },
    "impedance": {
        "inertia": ("matrix", _POS, "A [kg]"),
        "damping": ("matrix", _POS, "B [N s/m]"),
        "stiffness": ("matrix", _POS, "K [N/m]"),
        "max_acceleration": ("vector", _POS, "bound on |xdd_a| [m/s^2] (default: none)"),
        "force_target": ("vector", _ANY, "desired contact force f_d [N], task frame"),
        "normal_force": ("float", _NONNEG, "f_d pressing along the plane's normal [N]"),
    },
    "plant": {
        "engine": (
            "choice",
            ("builtin", "mujoco"),
            "what simulates the robot: varigain's "
            "compiled plant, or MuJoCo (varigain.sim.mujoco_plant)",
        ),
        "mjcf": (
            "str",
            _ANY,
            "an MJCF file of your own for the MuJoCo plant (default: one "
            "built from the robot's data; relative: to the scenario file's folder)",
        ),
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
    "sensor": {  # the force sensor (varigain.plant.sensor); the plant feels the true force
        "noise": ("vector", _NONNEG, "standard deviation of its white noise [N]"),
        "bias": ("vector", _ANY, "constant bias [N]"),
        "cutoff": ("float", _POS, "first-order low-pass cut-off [Hz] (default: none)"),
        "delay": ("float", _NONNEG, "sample delay [s], whole control periods"),
        "seed": ("int", _NONNEG, "seed of the noise"),
    },
    "null_space": {  # an arm with more joints than task rows (varigain.control.posture)
        "kp": ("jvector", _POS, "k_p,n of the posture's saturating gains [1/s^2]"),
        "kmax": ("jvector", _POS, "k_max,n of the posture's saturating gains [rad/s^2]"),
    },
    "metrics": {
        "steady_start": ("float", _NONNEG, "start of the steady window [s]"),
        "settling_band": ("float", _POS, "settling band [m]"),
    },
    "sweep": {"coulomb_scales": ("list", _NONNEG, "Coulomb scales of the sweep")},
    "design": {  # varigain design (docs/modelling.md §9)
        "margin": ("float", _POS, "region half-width around path and start segment [m]"),
        "utilisation": ("float", _POS, "fraction of the current and voltage limits"),
        "max_speed": ("vector", _POS, "task speeds of the region [m/s] (default: a run's)"),
        "max_force": ("float", _NONNEG, "contact force the drives must hold [N]"),
        "friction_allowance": ("float", _NONNEG, "extra torque per joint [N m]"),
        "tolerance": ("float", _POS, "certificate within this fraction of the samples"),
        "disturbance": (
            "vector",
            _NONNEG,
            "|d^| a drives law's floor holds [m/s^2] (default: its disturbance_bound)",
        ),
        "max_boxes": ("int", _POS, "box budget of the certificate"),
        "objective": (
            "choice",
            ("balanced", "ratio"),
            "equal margins above xdd_0, or a_max's ratio",
        ),
    },
}
CONTROLLER_SCHEMA: dict[str, Any] = {
    "gains": ("choice", GAIN_KINDS, "gain law"),
    "kp": ("vector", _POS, "k_p [1/s^2]"),
    "kv": ("vector", _POS, "K_v [1/s] (constant gains; default 2 sqrt(k_p))"),
    "a_max": (
        "vector_or_auto",
        _POS,
        "a_max [m/s^2] of eq. (11), 'auto': designed from the drives (varigain design), or "
        "'drives': k_max follows the drives' room at each sample",
    ),
    "kmax": ("vector", _POS, "k_max [m/s^2] given directly instead of eq. (11)"),
    "kmax_cap": ("vector", _POS, "the drives law's largest k_max [m/s^2] (default: none)"),
    "kmax_floor": ("float", _POS, "the drives law's smallest k_max [m/s^2] (default 1e-3)"),
    "room_shape": ("vector", _POS, "the drives law's box shape w [-] (default: balanced, ones)"),
    "rise_dwell": ("float", _POS, "the drives law: k* above (1 + delta) k_max this long [s]"),
    "rise_factor": ("float", _POS, "the drives law's delta of the rise rule [-] (default 0.05)"),
    "rise_budget": ("float", _POS, "the drives law's log rise of k_max per axis [-] (default 10)"),
    "observer": ("float", _NONNEG, "the drives law's disturbance observer bandwidth [rad/s]"),
    "disturbance_bound": ("float", _POS, "bound on that observer's estimate [m/s^2] (default 3)"),
    "governor": ("bool", _ANY, "the drives law slows the reference's clock where its room ends"),
    "governor_rate": ("float", _POS, "how fast that clock's rate may change [1/s] (default 1)"),
    "governor_floor": ("float", _POS, "the slowest rate of that clock [-] (default 0.05)"),
    "governor_margin": ("float", _POS, "the room below which it slows [m/s^2] (default 1)"),
    "shape": ("choice", tuple(SHAPES), "shape function of Remark 1"),
    "velocity_scale": ("vector", _POS, "v_0 of eq. (10) [m/s] (default sqrt(k_max / k_p))"),
    "force_feedforward": ("bool", _ANY, "add J^T f_m"),
}
# a controller's own impedance (its outer loop): the filter's matrices; the force target and
# the acceleration bound stay the scenario's, so that eq. (11)'s xdd_0 is one for all
CONTROLLER_SCHEMA["impedance"] = {
    k: SCHEMA["impedance"][k] for k in ("inertia", "damping", "stiffness")
}
REQUIRED = {
    "robot": ("start",),
    "trajectory": ("kind",),
    "simulation": ("horizon", "control_period"),
}
TRAJECTORY_KEYS = {
    "enveloped_sine": ("centre", "amplitude"),
    "hold": ("point",),
    "min_jerk": ("start", "goal", "duration"),
    "circle": ("centre", "radius", "frequency"),
}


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


def _check_leaf(
    spec: tuple[str, Any, str], value: Any, path: str, m: int, n: int, mp: int | None = None
) -> Any:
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
    if kind == "vector_or_auto":
        if value in ("auto", "drives"):
            return value
        if isinstance(value, str):
            raise fail(f"'auto', 'drives' or a list of {m} finite numbers{word}")
        kind = "vector"
    if kind in ("vector", "jvector", "xyz", "pvector"):
        size = {"vector": m, "jvector": n, "xyz": 3, "pvector": m if mp is None else mp}[kind]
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
    if kind == "floats":
        if not isinstance(value, dict) or not all(
            isinstance(k, str) and _finite(v) for k, v in value.items()
        ):
            raise fail("a table of names and finite numbers")
        return {k: float(v) for k, v in value.items()}
    if kind == "names":
        if (
            not isinstance(value, list)
            or not value
            or not all(isinstance(v, str) and v for v in value)
        ):
            raise fail("a list of names")
        return list(value)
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


def _check_table(
    schema: dict[str, Any], doc: Any, path: str, m: int, n: int, mp: int | None = None
) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise ConfigError(f"{path or 'scenario'}: expected a table; got {_describe(doc)}")
    out: dict[str, Any] = {}
    for key, value in doc.items():
        where = f"{path}.{key}" if path else key
        if not path and key == "controllers":
            continue
        spec = _lookup(schema, key, path)
        if isinstance(spec, dict):
            out[key] = _check_table(spec, value, where, m, n, mp)
        else:
            out[key] = _check_leaf(spec, value, where, m, n, mp)
    for key in REQUIRED.get(path, ()):
        if key not in out:
            raise ConfigError(f"{path}.{key} is required ({schema[key][2]}); it is missing")
    return out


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


def _wrap(path: str, make: Any) -> Any:
    try:
        return make()
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
