"""A scenario of a system beyond arms (:mod:`varigain.systems`): ``[system]``, not ``[robot]``.

The system is a shipped one (``model``) or a model file of the user's (``file``, beside the
scenario; loading it runs it), then the trajectory, impedance, simulation, metrics and
controllers as for an arm, in the output's coordinates and units.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from varigain.control.controller import Controller
from varigain.control.impedance import TABLE1, Impedance
from varigain.errors import ConfigError
from varigain.plant.plant import Plant
from varigain.scenario.build import _ROOM_KEYS, _gains, _room
from varigain.scenario.build import _trajectory as _arm_trajectory
from varigain.scenario.schema import (
    CONTROLLER_SCHEMA,
    SCHEMA,
    _check_name,
    _check_table,
    _describe,
    _wrap,
)
from varigain.sim.result import Result
from varigain.sim.settings import Settings
from varigain.sim.simulate import check_records_fit
from varigain.systems import ActuatorLimits, OutputTask, System, load_file
from varigain.systems.functions import SIGNATURES
from varigain.systems.shipped import SYSTEMS
from varigain.trajectories import Trajectory

_POS, _ANY = "> 0", ""

SYSTEM_TABLE: dict[str, Any] = {
    "model": ("choice", tuple(SYSTEMS), "a shipped system (varigain.systems.shipped)"),
    "file": ("str", _ANY, "a model file of yours (relative: to the scenario's folder); "
             "loading it runs it"),
    "sympy": ("str", _ANY, "a SymPy model file of yours, its model() a dict of expressions or a "
              "Lagrangian (varigain.systems.symbolic); loading it runs it"),
    **{role: ("str", _ANY, f"the name in the file of {sig}") for role, sig in SIGNATURES.items()},
    "params": ("list", _ANY, "the parameter vector p the functions read"),
    "coordinates": ("names", _ANY, "the names of q"),
    "outputs": ("names", _ANY, "the names of y (default: the coordinates)"),
    "input_lower": ("jvector", _ANY, "lower bound of each input u (default: none)"),
    "input_upper": ("jvector", _ANY, "upper bound of each input u (default: none)"),
    "q_lower": ("jvector", _ANY, "lower end of the region where the model holds"),
    "q_upper": ("jvector", _ANY, "upper end of that region"),
    "home": ("jvector", _ANY, "a nominal q, where the model's checks start"),
    "start": ("jvector", _ANY, "the initial q"),
    "start_rate": ("jvector", _ANY, "the initial qd (default: zero)"),
}  # fmt: skip
#: The tables of a system's scenario: an arm's, less what only an arm has.
SYSTEM_SCHEMA: dict[str, Any] = {
    "name": SCHEMA["name"],
    "description": SCHEMA["description"],
    "system": SYSTEM_TABLE,
    "trajectory": {k: v for k, v in SCHEMA["trajectory"].items()
                   if k in ("kind", "point", "start", "goal", "duration", "t0")},
    "impedance": {k: SCHEMA["impedance"][k] for k in ("inertia", "damping", "stiffness")},
    "simulation": {k: v for k, v in SCHEMA["simulation"].items() if k != "plant_step"},
    "metrics": SCHEMA["metrics"],
}  # fmt: skip
SYSTEM_CONTROLLER: dict[str, Any] = {
    k: CONTROLLER_SCHEMA[k]
    for k in ("gains", "kp", "kv", "kmax", "shape", "velocity_scale", "impedance", *_ROOM_KEYS)
}
SYSTEM_CONTROLLER["a_max"] = (
    "vector_or_auto", _POS, "a_max of eq. (11), in the output's units /s^2, or 'drives': k_max "
    "follows the room the input limits leave at each sample")  # fmt: skip
SYSTEM_CONTROLLER["utilisation"] = (
    "float",
    _POS,
    "the fraction of each input's range the drives law may use (default 0.9)",
)


@dataclass(frozen=True)
class SystemExperiment:
    """A validated system scenario, built into what its runs take.

    Attributes:
        name: the scenario's name (its results folder's).
        description: one line.
        source: the validated document.
        system: the model, checked.
        q0: the initial coordinates.
        qd0: their initial rates.
        trajectory: the output's reference.
        plant: the system as the plant (its input limits on).
        controllers: each with its gains and the scenario's impedance.
        settings: sampling and guards.
        steady_start: the steady window's start [s].
        settling_band: the settling band on the output's error.
        xdd0: eq. (11)'s bound on the reference's acceleration.
    """

    name: str
    description: str
    source: dict[str, Any]
    system: System
    q0: np.ndarray
    qd0: np.ndarray
    trajectory: Trajectory
    plant: Plant
    controllers: tuple[Controller, ...]
    settings: Settings
    steady_start: float
    settling_band: float
    xdd0: np.ndarray

    def summary(self, result: Result, controller: Controller | None = None) -> dict[str, Any]:
        """The run's metrics (:func:`varigain.analysis.metrics.summary`), as an arm's.

        Args:
            result: the run.
            controller: unused: a system has no force target (as an arm's scenario's is).
        """
        from varigain.analysis import metrics

        return metrics.summary(result, self.steady_start, self.settling_band)

    # -- what a sweep reads of an arm's experiment (varigain.sweep) ----------------------------
    @property
    def robot(self) -> System:
        """The system, where an arm's experiment has its robot."""
        return self.system

    @property
    def task(self) -> OutputTask:
        """All of the system's outputs."""
        return self.system.default_task()

    def interaction(self, controller: Controller) -> dict[str, Any]:
        """No environment: the metrics' force target and normal are none.

        Args:
            controller: unused (an arm's force target is its controller's).
        """
        return {}


def build_system(doc: dict[str, Any], only: list[str] | None = None) -> SystemExperiment:
    """Validate a system scenario (one with ``[system]``) and build its objects.

    Raises:
        ConfigError: anything not a valid system scenario; ModelError: a model that is not fit.
    """
    for key in doc:
        if key not in SYSTEM_SCHEMA and key != "controllers":
            arm = (
                " (an arm's key: a system's scenario has [system] instead)"
                if key in SCHEMA
                else ""
            )
            raise ConfigError(f"unknown key '{key}' in a system's scenario{arm}; expected "
                              f"{', '.join([*SYSTEM_SCHEMA, 'controllers'])}")  # fmt: skip
    raw = doc["system"]
    if not isinstance(raw, dict):
        raise ConfigError(f"system: expected a table; got {_describe(raw)}")
    system = _system(raw)
    n, m = system.dof, len(system.outputs)
    checked = _check_table(SYSTEM_SCHEMA, doc, "", m, n, m)
    for section in ("trajectory", "simulation"):
        if section not in checked:
            raise ConfigError(f"[{section}] is required; it is missing")
    table = checked["system"]
    if "start" not in table:
        raise ConfigError("system.start is required (the initial q); it is missing")
    name = checked.get("name", system.name)
    _check_name(name, "name")
    sim = checked["simulation"]
    settings = _wrap("simulation", lambda: Settings(**sim))
    _wrap("simulation.horizon", lambda: check_records_fit(settings, n, m))
    trajectory = _trajectory(checked["trajectory"])
    xdd0 = trajectory.peak_acceleration(settings.horizon)
    imp = {**TABLE1, **checked.get("impedance", {})}
    impedance = _wrap("impedance", lambda: Impedance(*(
        np.broadcast_to(np.asarray(imp[k], float), (m,)) if np.ndim(imp[k]) == 0 else imp[k]
        for k in ("inertia", "damping", "stiffness"))))  # fmt: skip
    controllers_doc = doc.get("controllers")
    if not isinstance(controllers_doc, dict) or not controllers_doc:
        raise ConfigError("[controllers] must define at least one controller, e.g. "
                          "[controllers.pd]")  # fmt: skip
    if only:
        unknown = [o for o in only if o not in controllers_doc]
        if unknown:
            raise ConfigError(f"--controller {unknown[0]!r} is not in the scenario; expected one "
                              f"of: {', '.join(controllers_doc)}")  # fmt: skip
    controllers = []
    for cname, cdoc in controllers_doc.items():
        _check_name(cname, f"controllers.{cname}")
        if isinstance(cdoc, dict) and cdoc.get("a_max") == "auto":
            raise ConfigError(f"controllers.{cname}.a_max = 'auto' takes an arm's certified "
                              "design; a system's law takes kmax, a numeric a_max or 'drives' "
                              "(varigain design samples the largest k_max its limits "
                              "allow)")  # fmt: skip
        c = _check_table(SYSTEM_CONTROLLER, cdoc, f"controllers.{cname}", m, n)
        if "utilisation" in c and c.get("a_max") != "drives":
            raise ConfigError(f"controllers.{cname}.utilisation applies to a_max = 'drives' "
                              "only; remove it or set a_max = 'drives'")  # fmt: skip
        if only and cname not in only:
            continue
        own = c.get("impedance", {})
        mats = {k: np.asarray(v, float) if np.ndim(v) else np.full(m, float(v))
                for k, v in own.items()}  # fmt: skip
        ctl_imp = _wrap(f"controllers.{cname}.impedance",
                        lambda mats=mats: Impedance(**{**{"inertia": impedance.inertia,
                                                          "damping": impedance.damping,
                                                          "stiffness": impedance.stiffness},
                                                       **mats}))  # fmt: skip
        # the arms' gains and drives law from a controller's table, the room on the inputs
        # the governor's margin is in m/s^2 by default, an arm's unit: a system's law slows its
        # reference only when asked, with a margin in the output's units
        own_room = {"governor": False, **c} if c.get("a_max") == "drives" else c
        room = _wrap(f"controllers.{cname}", lambda own_room=own_room, c=c, cname=cname: _room(
            cname, own_room, m, {"utilisation": c.get("utilisation", 0.9)}))  # fmt: skip
        if room is not None:
            _wrap(
                f"controllers.{cname}.a_max",
                lambda room=room: room.law_fields(system, settings.control_period),
            )
        controllers.append(Controller(cname, _gains(cname, c, xdd0, m, {}), ctl_imp, room=room))
    metrics = checked.get("metrics", {})
    steady_start = metrics.get("steady_start", 0.5 * settings.horizon)
    if steady_start >= settings.horizon:
        raise ConfigError(f"metrics.steady_start: expected a time before the end of the run "
                          f"(simulation.horizon = {settings.horizon:g} s); got "
                          f"{steady_start:g} s")  # fmt: skip
    q0 = np.array(table["start"])
    inside = (q0 >= system.joint_limits[:, 0]) & (q0 <= system.joint_limits[:, 1])
    if not inside.all():
        j = int(np.argmin(inside))
        raise ConfigError(
            f"system.start: {system.coordinates[j]} = {q0[j]:g} lies outside the "
            f"region where the model holds, {system.joint_limits[j].tolist()}"
        )
    _check_path(system, trajectory, q0, settings)
    return SystemExperiment(
        name=name,
        description=checked.get("description", system.description),
        source=doc,
        system=system,
        q0=q0,
        qd0=np.array(table.get("start_rate", np.zeros(n))),
        trajectory=trajectory,
        plant=system.plant(),
        controllers=tuple(controllers),
        settings=settings,
        steady_start=steady_start,
        settling_band=metrics.get("settling_band", 1e-3),
        xdd0=xdd0,
    )


def _system(raw: dict[str, Any]) -> System:
    """The model of ``[system]``: a shipped one with its defaults, or one from a file."""
    given = [k for k in ("model", "file", "sympy") if k in raw]
    if len(given) != 1:
        raise ConfigError("system: give one of model (a shipped system: "
                          f"{', '.join(SYSTEMS)}), file (a model file of yours) or sympy (a SymPy "
                          f"model file); got {', '.join(given) or 'none'}")  # fmt: skip
    for key in ("coordinates", "outputs"):
        if key in raw and (not isinstance(raw[key], list) or not raw[key]
                           or not all(isinstance(v, str) and v for v in raw[key])):  # fmt: skip
            raise ConfigError(f"system.{key}: expected a list of names; got "
                              f"{_describe(raw[key])}")  # fmt: skip
    if "model" in raw:
        name = raw["model"]
        if not isinstance(name, str) or name not in SYSTEMS:
            raise ConfigError(f"system.model: expected one of {', '.join(map(repr, SYSTEMS))}; "
                              f"got {_describe(name)}")  # fmt: skip
        base = SYSTEMS[name]()
        extra = [k for k in raw if k in ("file", "coordinates", "outputs", *SIGNATURES)]
        if extra:
            raise ConfigError(f"system.{extra[0]} does not apply to a shipped model")
        if "params" in raw:
            base = _wrap("system.params", lambda: base.with_params(_floats("params", raw)))
        return _limited(base, raw)
    key = given[0]
    path = raw[key]
    if not isinstance(path, str):
        raise ConfigError(f"system.{key}: expected a string; got {_describe(path)}")
    if key == "sympy":
        return _limited(_symbolic(raw, Path(path)), raw)
    for key in ("params", "coordinates"):
        if key not in raw:
            raise ConfigError(f"system.{key} is required with system.file; it is missing")
    names = {role: raw[role] for role in SIGNATURES if role in raw}
    for role, fname in names.items():
        if not isinstance(fname, str):
            raise ConfigError(f"system.{role}: expected a function's name; got "
                              f"{_describe(fname)}")  # fmt: skip
    functions = load_file(Path(path), names)
    coords = tuple(raw["coordinates"])
    optional: dict[str, Any] = {}
    region = _region(raw, len(coords))
    if region is not None:
        optional["joint_limits"] = region
    if "home" in raw:
        optional["home"] = np.array(raw["home"], float)
    system = _wrap("system", lambda: System(
        name=Path(path).stem, functions=functions, params=_floats("params", raw),
        coordinates=coords, outputs=tuple(raw.get("outputs", coords)), **optional))  # fmt: skip
    return _limited(system, raw)


def _symbolic(raw: dict[str, Any], path: Path) -> System:
    """The system of ``system.sympy``: its model printed from SymPy, the rest from the table."""
    if "params" not in raw:
        raise ConfigError("system.params is required with system.sympy; it is missing")
    extra = [k for k in raw if k in SIGNATURES]
    if extra:
        raise ConfigError(f"system.{extra[0]} does not apply to a SymPy model (it names its "
                          "functions itself)")  # fmt: skip
    optional: dict[str, Any] = {}
    if "q_lower" in raw or "q_upper" in raw:  # the region needs n: the coordinates' count
        from varigain.systems.symbolic import symbol_names

        n = len(raw["coordinates"]) if "coordinates" in raw else len(symbol_names(path)[0])
        optional["joint_limits"] = _region(raw, n)
    if "home" in raw:
        optional["home"] = np.array(raw["home"], float)
    return _wrap("system", lambda: System.from_sympy(
        path, _floats("params", raw), raw.get("coordinates"), raw.get("outputs"),
        **optional))  # fmt: skip


def _floats(key: str, raw: dict[str, Any]) -> np.ndarray:
    value = raw[key]
    ok = isinstance(value, list) and all(isinstance(v, int | float) and not isinstance(v, bool)
                                         and np.isfinite(v) for v in value)  # fmt: skip
    if not ok:
        raise ConfigError(f"system.{key}: expected a list of finite numbers; got "
                          f"{_describe(value)}")  # fmt: skip
    return np.array(value, dtype=float)


def _region(raw: dict[str, Any], n: int) -> np.ndarray | None:
    if "q_lower" not in raw and "q_upper" not in raw:
        return None
    lo = np.broadcast_to(np.asarray(raw.get("q_lower", -np.inf), float), (n,))
    hi = np.broadcast_to(np.asarray(raw.get("q_upper", np.inf), float), (n,))
    return np.stack([lo, hi], axis=1)


def _limited(system: System, raw: dict[str, Any]) -> System:
    """``system`` with the input limits ``[system]`` gives, if any."""
    if "input_lower" not in raw and "input_upper" not in raw:
        return system
    n, old = system.dof, system.drives
    lo = np.broadcast_to(np.asarray(raw.get("input_lower", old.lower), float), (n,))
    hi = np.broadcast_to(np.asarray(raw.get("input_upper", old.upper), float), (n,))
    return _wrap("system", lambda: replace(system, limits=ActuatorLimits(lo.copy(), hi.copy())))


def _trajectory(t: dict[str, Any]) -> Trajectory:
    """The arms' trajectory builder, for the kinds a system's reference takes."""
    if t["kind"] not in ("hold", "min_jerk"):
        raise ConfigError(f"trajectory.kind: a system's reference is 'hold' or 'min_jerk'; got "
                          f"{t['kind']!r}")  # fmt: skip
    return _arm_trajectory(t)


#: Points of the reference the path check follows, spread over the run.
PATH_POINTS = 200


def _check_path(
    system: System, trajectory: Trajectory, q0: np.ndarray, settings: Settings
) -> None:
    """Refuse a reference the system cannot follow, as an arm's path is refused.

    Each of PATH_POINTS points over the run must be reached, by Newton's steps from the last,
    within the model's region and with J's condition number within
    ``simulation.max_condition``.
    """
    q = q0
    for t in np.linspace(0.0, settings.horizon, PATH_POINTS):
        target = trajectory.at(float(t))[0]
        q = _wrap(
            f"trajectory (at t = {t:.4g} s)",
            lambda target=target, q=q: system.reach(target, q, settings.max_condition),
        )


def build_any(doc: dict[str, Any], only: list[str] | None = None) -> Any:
    """A scenario built whatever it controls: the code that takes either (the sweeps).

    An arm's by :func:`varigain.scenario.build`, a system's (one with ``[system]``) by
    :func:`build_system`.

    Args:
        doc: the scenario document.
        only: controller names to keep; all when None.
    """
    from varigain.scenario.build import build

    if isinstance(doc, dict) and "system" in doc:
        return build_system(doc, only)
    return build(doc, only)
