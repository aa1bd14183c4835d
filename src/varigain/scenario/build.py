"""A validated scenario document built into the objects a run takes (nothing simulated)."""

from __future__ import annotations

import copy
import inspect
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from varigain.analysis import metrics
from varigain.control.controller import Controller
from varigain.control.gains import Gains, constant_gains, kmax_from_eq11, saturating_gains
from varigain.control.impedance import TABLE1, Impedance
from varigain.control.posture import Posture
from varigain.control.room import DriveRoom
from varigain.design.a_max import DesignSpec
from varigain.dynamics import kernels
from varigain.errors import ConfigError, UnreachableError
from varigain.plant import Friction, PlaneContact, Sensor, stiffness
from varigain.plant.plant import Plant
from varigain.robots import SerialChain
from varigain.robots.registry import MODELS, model
from varigain.scenario.overrides import apply_overrides
from varigain.scenario.path import start_and_path, start_only
from varigain.scenario.schema import (
    CONTROLLER_SCHEMA,
    REQUIRED,
    SCHEMA,
    TRAJECTORY_KEYS,
    _check_name,
    _check_table,
    _describe,
    _wrap,
)
from varigain.sim.result import Result
from varigain.sim.settings import MAX_SUBSTEPS, Settings
from varigain.sim.simulate import check_records_fit
from varigain.tasks import POSE, PoseTask, PositionTask, task_on
from varigain.tasks.rotation import rotation_exp
from varigain.trajectories import (
    Trajectory,
    approach,
    circle,
    enveloped_sine,
    hold,
    min_jerk,
    oriented,
)


@dataclass(frozen=True)
class Experiment:
    """A validated scenario, built into the objects the simulation takes."""

    name: str
    description: str
    #: the validated document it was built from (after ``--set``): only for building its
    #: variants (:meth:`with_overrides`, :meth:`with_a_max`, a sweep's points), never read
    #: for a parameter, which is a typed field of its own here
    source: dict[str, Any]
    robot: SerialChain
    #: what every controller tracks (``[task]``; each controller carries it too)
    task: PositionTask
    q0: np.ndarray
    trajectory: Trajectory
    plant: Plant
    controllers: tuple[Controller, ...]
    settings: Settings
    steady_start: float
    settling_band: float
    sweep_scales: tuple[float, ...]
    kmax: dict[str, list[float]]
    xdd0: np.ndarray  # eq. (11)'s bound on |xdd_o| [m/s^2]: the path's peak plus any a_b
    #: controllers whose a_max = "auto" was designed: name -> what the design found
    designs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: what simulates the main runs: "builtin" (the compiled loop) or "mujoco"
    engine: str = "builtin"
    #: the MuJoCo plant's MJCF file, when the scenario gives one of its own
    mjcf: str | None = None
    #: the scenario fixes the plant's step (``plant_step`` or ``plant_substeps``)
    step_fixed: bool = False
    #: ``robot.start``, the path's start [m] (task position rows), and the IK branch
    #: (``robot.arm``, ``robot.elbow``) the start was solved on
    start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    branch: tuple[str, str] = ("right", "up")
    #: ``[design]`` as the design takes it (defaults where absent), and the disturbance bound
    #: a drives law's floor holds (``design.disturbance``; None: the law's own bound)
    design: DesignSpec = field(default_factory=DesignSpec)
    disturbance: Any = None
    #: each controller's a_max as the scenario gives it in numbers [m/s^2], per task axis
    #: (controllers whose a_max is "drives", "auto" or absent are not here)
    a_max_given: dict[str, np.ndarray] = field(default_factory=dict)

    def with_overrides(self, overrides: Sequence[str], only: Sequence[str] | None = None
                       ) -> Experiment:  # fmt: skip
        """This scenario built again with ``--set`` style overrides (``key=value``).

        Args:
            overrides: the overrides, as ``--set`` takes them.
            only: the controllers to keep (None: every one).
        """
        return build(
            apply_overrides(self.source, list(overrides)),
            only=None if only is None else list(only),
        )

    def with_a_max(self, name: str, a_max: object) -> Experiment:
        """This scenario with controller ``name`` alone, its a_max set (and its kmax dropped).

        Args:
            name: the controller.
            a_max: its new a_max [m/s^2], one value per task axis.
        """
        return build(with_a_max(self.source, name, a_max), only=[name])

    def listing(self) -> list[tuple[str, Any]]:
        """Every value of the scenario as run, as (dotted key, value) rows in document order."""
        return _flatten(self.source)

    def settings_for(self, plant: Plant) -> Settings:
        """The settings of a run on ``plant``, another plant than the scenario's own.

        The RK4 steps per period that ``plant``'s own stiffness asks for
        (:func:`plant_stiffness`), as the scenario's plant got them, unless the scenario
        fixes the step: a check that makes the friction ten times steeper must not run it at
        a step where RK4 is no longer stable.

        Args:
            plant: the plant of the run.
        """
        if self.step_fixed:
            return self.settings
        k = plant_stiffness(plant, self.q0, self.settings, self.controllers).substeps
        return replace(self.settings, plant_substeps=k)

    def interaction(self, c: Controller) -> dict[str, np.ndarray | None]:
        """What the interaction metrics of ``c``'s runs compare with: its f_d and the normal.

        Args:
            c: the controller.
        """
        return {"force_target": c.impedance.force_target, "normal": self.plant.contact.normal}

    def summary(self, res: Result, c: Controller) -> dict[str, Any]:
        """:func:`varigain.analysis.metrics.summary` of a run with this scenario's windows.

        Args:
            res: the run.
            c: the controller that ran it (its force target, and the drives law's metrics).
        """
        out = metrics.summary(res, self.steady_start, self.settling_band,
                              **self.interaction(c))  # fmt: skip
        if c.room is not None:
            model = c.model or self.plant.robot
            assert model.drives is not None  # the law was built with them
            out["drives_law"] = metrics.drives_law(res, model.drives, model.gear,
                                                   c.room.utilisation, c.room.floor)  # fmt: skip
        return out


def build(doc: dict[str, Any], only: list[str] | None = None,
          check_path: bool = True) -> Experiment:  # fmt: skip
    """Validate a scenario document and build its objects (nothing is simulated).

    Args:
        doc: the parsed TOML document (after overrides).
        only: controller names to keep (``--controller``); all when None.
        check_path: check the start and the path by inverse kinematics (False: the start's
            IK alone, unchecked; for an experiment whose runs only compile the loop, as
            :func:`varigain.app.background.compile_ahead`'s).

    Raises:
        ConfigError: anything not a valid scenario, ``doc`` not a table included.
    """
    if not isinstance(doc, dict):
        raise ConfigError(f"scenario: expected a table (a dict from the TOML document); got "
                          f"{_describe(doc)}")  # fmt: skip
    if "system" in doc:
        raise ConfigError("this scenario has [system], a system beyond arms: varigain run, "
                          "design, sweep and scenario check take it (varigain.scenario.system "
                          "in Python), varigain paper and the arms' API do not")  # fmt: skip
    if only is not None and (not isinstance(only, list | tuple)
                             or not all(isinstance(c, str) for c in only)):  # fmt: skip
        raise ConfigError(f"only: expected a list of controller names; got {_describe(only)}")
    robot_doc = doc.get("robot", {})
    if not isinstance(robot_doc, dict):
        raise ConfigError(f"robot: expected a table; got {_describe(robot_doc)}")
    robot = _robot(robot_doc)
    task_doc = _check_table(SCHEMA["task"], doc.get("task", {}), "task", 0, 0)
    task = _task(robot, task_doc)
    name = robot.name
    n, m, mp = robot.dof, task.dimension, task.position_rows
    checked = _check_table(SCHEMA, doc, "", m, n, mp)
    if "posture" in checked["robot"]:
        robot = replace(robot, posture=np.array(checked["robot"]["posture"]))
    if task.kind == POSE and "frame" not in task_doc:
        frame = _normal_frame(robot, checked)
        task = _wrap("task", lambda: PoseTask(task.axes, frame).check(robot))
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
    if task.kind == POSE:
        trajectory = _wrap("task", lambda: oriented(
            trajectory, task_doc.get("rotation", (0.0, 0.0, 0.0)),
            task_doc.get("rotation_start", 0.0),
            task_doc.get("rotation_duration", 1.0)))  # fmt: skip
    start = list(checked["robot"]["start"]) + list(trajectory.at(0.0)[0][mp:])  # a pose: r(0)
    if "approach" in checked["trajectory"]:
        trajectory = _wrap("trajectory.approach", lambda: approach(
            trajectory, start, checked["trajectory"]["approach"]))  # fmt: skip
    nyquist = np.pi / settings.control_period
    if trajectory.bandwidth() >= nyquist:
        raise ConfigError(
            f"trajectory: its fastest rate {trajectory.bandwidth():.6g} rad/s must lie below the "
            f"Nyquist rate of the control period, pi / {settings.control_period:g} s = "
            f"{nyquist:.6g} rad/s"
        )
    plant = _plant(robot, task, checked)
    plant.sensor.check(m, settings.control_period, settings.horizon)
    imp = {**TABLE1, **checked.get("impedance", {})}
    inertia, damping, stiffness = (
        np.broadcast_to(np.asarray(imp[k], float), (m,)) if np.ndim(imp[k]) == 0 else imp[k]
        for k in ("inertia", "damping", "stiffness")
    )
    target = _force_target(imp, plant.contact, m)
    # its messages name the matrix: "impedance stiffness K ..."
    impedance = Impedance(inertia, damping, stiffness, imp.get("max_acceleration"), target)

    def own_impedance(cname: str, table: dict[str, Any]) -> Impedance:
        """The scenario's impedance with a controller's own matrices (its outer loop)."""
        if not table:
            return impedance
        mats = {k: np.asarray(v, float) if np.ndim(v) else np.full(m, float(v))
                for k, v in table.items()}  # fmt: skip
        return _wrap(f"controllers.{cname}.impedance",
                     lambda: replace(impedance, **mats))  # fmt: skip

    # eq. (11)'s xdd_0 bounds the reference acceleration xdd_o = xdd_d - xdd_a: the path's peak,
    # plus the impedance filter's bound when it has one (docs/modelling.md §2)
    xdd0 = trajectory.peak_acceleration(settings.horizon)
    if impedance.max_acceleration is not None:
        xdd0 = xdd0 + impedance.max_acceleration
    # the controllers know the robot as given; only a mismatched plant needs them to carry
    # that model (otherwise None: the plant's robot, whatever plant a check or study swaps in)
    known = None if plant.robot.same_data(robot) else robot
    kmax: dict[str, list[float]] = {}
    controllers = []
    posture = _posture(checked.get("null_space", {}), n, m)
    for cname, c in ctrl_checked.items():
        gains = _gains(cname, c, xdd0, m, kmax)
        extra: dict[str, Any] = (
            {"force_feedforward": c["force_feedforward"]} if "force_feedforward" in c else {}
        )
        extra["room"] = _room(cname, c, m, checked.get("design", {}))
        controllers.append(Controller(cname, gains, own_impedance(cname, c.get("impedance", {})),
                                      model=known, posture=posture, task=task,
                                      **extra))  # fmt: skip
    q0 = (
        _checked_path(name, robot, task, checked, trajectory, settings.horizon, start)
        if check_path
        else start_only(robot, task, checked["robot"], start)
    )
    metrics = checked.get("metrics", {})
    steady_start = metrics.get("steady_start", 5.0)
    if steady_start >= settings.horizon:
        raise ConfigError(
            f"metrics.steady_start: expected a time before the end of the run "
            f"(simulation.horizon = {settings.horizon:g} s); got {steady_start:g} s"
        )
    if "plant_step" not in sim and "plant_substeps" not in sim:
        settings = replace(
            settings, plant_substeps=plant_stiffness(plant, q0, settings, controllers).substeps
        )
    sweep = checked.get("sweep", {})
    engine, mjcf = _engine(checked.get("plant", {}), plant, settings, task)
    robot_doc = checked["robot"]
    design = checked.get("design", {})
    numbers = {k: controllers_doc[k]["a_max"] for k in ctrl_checked
               if not isinstance(controllers_doc[k].get("a_max", "absent"), str)}  # fmt: skip
    given = {k: np.broadcast_to(np.asarray(v, float), (m,)).copy() for k, v in numbers.items()}
    return Experiment(
        name=checked.get("name", "scenario"),
        description=checked.get("description", ""),
        source=doc,
        robot=robot,
        task=task,
        q0=q0,
        trajectory=trajectory,
        plant=plant,
        controllers=tuple(controllers),
        settings=settings,
        steady_start=steady_start,
        settling_band=metrics.get("settling_band", 1e-3),
        sweep_scales=tuple(sweep.get("coulomb_scales", ())),
        kmax=kmax,
        xdd0=xdd0,
        engine=engine,
        mjcf=mjcf,
        step_fixed="plant_step" in sim or "plant_substeps" in sim,
        start=np.asarray(robot_doc["start"], dtype=float),
        branch=(robot_doc.get("arm", "right"), robot_doc.get("elbow", "up")),
        design=design_spec(checked),  # its messages name the key: "design.margin must ..."
        disturbance=design.get("disturbance"),
        a_max_given=given,
    )


def with_a_max(doc: dict[str, Any], name: str, a_max: Any) -> dict[str, Any]:
    """A copy of ``doc`` whose controller ``name`` has this a_max (and no kmax)."""
    out = copy.deepcopy(doc)
    c = out["controllers"][name]
    c.pop("kmax", None)
    c["a_max"] = [float(v) for v in a_max]
    return out


def design_spec(doc: dict[str, Any]) -> DesignSpec:
    """The ``[design]`` table of a scenario as a :class:`DesignSpec` (defaults where absent)."""
    d = dict(doc.get("design", {}))
    d.pop("disturbance", None)  # a drives law's floor only (Experiment.disturbance)
    if "max_speed" in d:
        d["max_speed"] = np.asarray(d["max_speed"], dtype=float)
    return DesignSpec(**d)


def _flatten(doc: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in doc.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            rows.extend(_flatten(value, path))
        else:
            rows.append((path, value))
    return rows


def _task(robot: SerialChain, task: dict[str, Any]) -> PositionTask:
    """The task of ``[task]`` (checked) on ``robot``.

    The tool point's position along the axes it moves along, and a pose's orientation.
    """
    if task.get("kind", "position") == "position":
        if task.keys() - {"kind"}:
            raise ConfigError(f"task.{sorted(task.keys() - {'kind'})[0]} applies to a pose task "
                              "only; set task.kind = 'pose' or remove it")  # fmt: skip
        return _wrap("task", lambda: task_on(robot))
    frame = np.array(rotation_exp(*task.get("frame", (0.0, 0.0, 0.0)))).reshape(3, 3)
    return _wrap("task", lambda: PoseTask(robot.workspace_axes, frame).check(robot))


def _normal_frame(robot: SerialChain, checked: dict[str, Any]) -> np.ndarray:
    """A pose's default task frame: the tool normal to the plane, turned as little as can be.

    The tool's orientation where the position task alone starts (``robot.start`` by IK from
    the posture), turned by the least rotation that brings its z axis (the last joint's, the
    flange's normal) along the plane's normal line, on the side it is nearer: so the frame
    is one the arm holds near its posture, and the roll about the normal is the posture's.
    """
    r = checked["robot"]
    try:
        q = task_on(robot).inverse_kinematics(
            robot, np.array(r["start"]), r.get("arm", "right"), r.get("elbow", "up"),
            seed=r.get("posture"))  # fmt: skip
    except UnreachableError as exc:
        raise ConfigError(f"robot.start: {exc}") from None
    R = np.zeros((robot.dof, 3, 3))
    kernels.frames(robot.kernel_data().joints, q, R, np.zeros((robot.dof, 3)))
    tool = R[-1]
    mp = len(robot.workspace_axes)
    normal = np.zeros(3)
    normal[list(robot.workspace_axes)] = checked.get("environment", {}).get(
        "normal", np.eye(mp)[-1]
    )
    normal /= np.linalg.norm(normal)
    z = tool[:, 2]
    target = normal if z @ normal >= 0 else -normal
    axis = np.cross(z, target)
    angle = np.arctan2(np.linalg.norm(axis), z @ target)
    turn = np.eye(3)
    if np.linalg.norm(axis) > 1e-12:
        turn = np.array(rotation_exp(*(angle * axis / np.linalg.norm(axis)))).reshape(3, 3)
    return turn @ tool


def _robot(doc: dict[str, Any]) -> SerialChain:
    """The robot of ``[robot]``: a registered one (``model``) or one from a URDF (``urdf``)."""
    if "urdf" in doc:
        if "model" in doc:
            raise ConfigError("robot: give model (a registered robot) or urdf, not both")
        for key in ("urdf", "tip", "base"):
            if key in doc and not isinstance(doc[key], str):
                raise ConfigError(f"robot.{key}: expected a string; got {_describe(doc[key])}")
        if "tip" not in doc:
            raise ConfigError("robot.tip is required with robot.urdf (the link whose origin "
                              "is the tool point); it is missing")  # fmt: skip
        from varigain.robots.urdf import load_urdf

        locked = doc.get("locked", {})
        if not isinstance(locked, dict) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
            for v in locked.values()
        ):
            raise ConfigError(f"robot.locked: expected a table of joint names and angles "
                              f"[rad]; got {_describe(locked)}")  # fmt: skip
        return load_urdf(doc["urdf"], doc["tip"], doc.get("base"), locked)
    name = doc.get("model")
    if name is None:
        raise ConfigError("robot.model (a registered robot, varigain models) or robot.urdf "
                          "is required; both are missing")  # fmt: skip
    if not isinstance(name, str) or name not in MODELS:
        raise ConfigError(
            f"robot.model: expected one of {', '.join(repr(k) for k in MODELS)} "
            f"(registered robot); got {_describe(name)}"
        )
    return model(name)


def _engine(doc: dict[str, Any], plant: Plant, settings: Settings,
            task: PositionTask) -> tuple[str, str | None]:  # fmt: skip
    """plant.engine and plant.mjcf, checked: MuJoCo installed, the file a model of the robot."""
    engine, mjcf = doc.get("engine", "builtin"), doc.get("mjcf")
    if mjcf is not None and engine != "mujoco":
        raise ConfigError(f"plant.mjcf: a model file is for the MuJoCo plant; set "
                          f"plant.engine = 'mujoco' (it is {engine!r})")  # fmt: skip
    if engine == "mujoco":
        from varigain.sim import mujoco_plant

        _wrap("plant.engine", mujoco_plant.need_mujoco)
        _wrap(
            "plant.mjcf", lambda: mujoco_plant.MujocoPlant(plant, settings, mjcf=mjcf, task=task)
        )
    return engine, mjcf


def plant_stiffness(plant: Plant, q0: np.ndarray, settings: Settings,
                    controllers: Sequence[Controller]) -> stiffness.Stiffness:  # fmt: skip
    """The plant's stiffness at rest at q0 (:mod:`varigain.plant.stiffness`).

    The drag's normal force is the largest the controllers aim at (their force targets along
    the plane's normal), 0 when none presses; the contact's coordinates are their task's (a
    scenario's controllers share one).
    """
    pressing = [abs(float(c.impedance.force_target @ plant.contact.normal))
                for c in controllers if c.impedance.force_target is not None]  # fmt: skip
    task = controllers[0].task if controllers else None
    return stiffness.of_plant(plant, q0, settings.control_period, max(pressing, default=0.0),
                              stiffness.AUTO_MOST, task)  # fmt: skip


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
    given = {k: v for k, v in t.items() if k not in ("kind", "approach")}
    allowed = list(inspect.signature(make).parameters)
    for key in given:
        if key not in allowed:
            raise ConfigError(f"trajectory.{key} does not apply to kind {kind!r}; its keys are: "
                              f"{', '.join(allowed)}")  # fmt: skip
    return _wrap("trajectory", lambda: make(**given))


def _force_target(imp: dict[str, Any], contact: PlaneContact, m: int) -> np.ndarray | None:
    """f_d [N] of ``impedance.force_target`` or ``impedance.normal_force`` (pressing: -F n)."""
    if "force_target" in imp:
        target = np.asarray(imp["force_target"], float)
        if target.shape != (m,) or not np.all(np.isfinite(target)):
            raise ConfigError(f"impedance.force_target must be {m} finite numbers [N] (the "
                              f"task's axes); got {np.ravel(target).tolist()}")  # fmt: skip
        if contact.enabled and float(target @ contact.normal) > 0:
            raise ConfigError(
                f"impedance.force_target {target.tolist()} N pulls away from the plane (its "
                f"normal component is +{float(target @ contact.normal):.6g} N along the "
                "outward normal); the plane only pushes: expected a target that presses, "
                "f_d . n <= 0"
            )
        if "normal_force" in imp:
            raise ConfigError("impedance: give force_target (a vector) or normal_force (along "
                              "the plane's normal), not both")  # fmt: skip
        return target
    if "normal_force" in imp:
        return -float(imp["normal_force"]) * contact.normal
    return None


def _plant(robot: SerialChain, task: PositionTask, checked: dict[str, Any]) -> Plant:
    plant_doc = checked.get("plant", {})
    fr = plant_doc.get("friction", {})
    friction = Friction(**fr)  # the keys are its fields; its defaults are the scenario's
    env = checked.get("environment", {})
    # its keys are PlaneContact's fields and its defaults apply, but for the normal: along the
    # last position axis (z for the PUMA), whatever the task's dimension; a pose's orientation
    # rows have none (PlaneContact.linear_rows)
    m, mp = task.dimension, task.position_rows
    given = {k: v for k, v in env.items() if k != "normal"}
    normal = np.zeros(m)
    normal[:mp] = env.get("normal", np.eye(mp)[-1])
    contact = _wrap("environment", lambda: PlaneContact(normal=normal, linear_rows=mp, **given))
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
    sensor = Sensor(**checked.get("sensor", {}))
    return Plant(real, friction, contact, drives_doc.get("limits", True), sensor)


#: The path checks of recent builds (a sweep builds the same path many times: its IK over the
#: whole path is most of a build's time), by the values they depend on.
_PATHS: dict[str, np.ndarray] = {}
_PATHS_KEPT = 64


def _checked_path(name: str, robot: SerialChain, task: PositionTask, checked: dict[str, Any],
                  trajectory: Trajectory, horizon: float, start: Any) -> np.ndarray:  # fmt: skip
    """:func:`start_and_path`, remembered for the values it depends on (errors are not).

    The task is part of the key: a pose's frame (given, or the default turned normal to the
    plane) changes the IK of every point of the path.
    """
    data = task.data()
    key = json.dumps([name, checked["robot"], checked["trajectory"], horizon, start, data.kind,
                      data.rows.tolist(), data.frame.tolist()],
                     sort_keys=True, default=str)  # fmt: skip
    if key not in _PATHS:
        q0 = start_and_path(robot, task, checked["robot"], trajectory, horizon, start)
        if len(_PATHS) >= _PATHS_KEPT:
            _PATHS.pop(next(iter(_PATHS)))
        _PATHS[key] = q0
    return _PATHS[key].copy()


def _posture(table: dict[str, Any], n: int, m: int) -> Posture:
    """The null-space posture's gains; refused for an arm that has no null space."""
    if table and n == m:
        raise ConfigError(
            f"null_space: expected no table for an arm with as many joints as task rows ({n}); "
            f"got {', '.join(f'null_space.{k}' for k in table)}"
        )
    return Posture(**{k: np.array(v) for k, v in table.items()})


_ROOM_KEYS = ("kmax_cap", "kmax_floor", "room_shape", "rise_dwell", "rise_factor", "rise_budget",
              "observer", "disturbance_bound", "governor", "governor_rate", "governor_floor",
              "governor_margin")  # fmt: skip


def _room(name: str, c: dict[str, Any], m: int, design: dict[str, Any]) -> DriveRoom | None:
    """The drives law of a controller with a_max = "drives" (None for the others)."""
    if c.get("a_max") != "drives":
        given = [k for k in _ROOM_KEYS if k in c]
        if given:
            raise ConfigError(f"controllers.{name}.{given[0]} applies to a_max = 'drives' only; "
                              "remove it or set a_max = 'drives'")  # fmt: skip
        return None
    options = {
        field: c[key]
        for key, field in (("kmax_floor", "floor"), ("rise_dwell", "dwell"),
                           ("rise_factor", "rise"), ("rise_budget", "rise_budget"),
                           ("observer", "observer"),
                           ("disturbance_bound", "disturbance_bound"), ("governor", "governor"),
                           ("governor_rate", "governor_rate"),
                           ("governor_floor", "governor_floor"),
                           ("governor_margin", "governor_margin"))
        if key in c
    }  # fmt: skip
    shape = np.array(c.get("room_shape", np.ones(m)), float)
    return DriveRoom(shape, _kmax_cap(c, m), utilisation=design.get("utilisation", 0.9),
                     **options)  # fmt: skip


def _kmax_cap(c: dict[str, Any], m: int) -> np.ndarray:
    """The drives law's cap on k_max [m/s^2]: ``kmax_cap``, or none (inf)."""
    return np.array(c["kmax_cap"], float) if "kmax_cap" in c else np.full(m, np.inf)


def _gains(
    name: str, c: dict[str, Any], xdd0: np.ndarray, m: int, kmax_out: dict[str, list[float]]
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
    if c.get("a_max") == "auto":
        raise ConfigError(
            f"{path}.a_max = 'auto' must be designed before the scenario is built: the "
            "command line does it (varigain run, paper, design, scenario show); from Python, "
            "varigain.app.auto_design.resolve(doc, print) returns the document with the designed "
            "values"
        )
    if c.get("a_max") == "drives":
        if "kmax" in c:
            raise ConfigError(f"{path}.kmax does not apply with a_max = 'drives', whose k_max "
                              "follows the drives; give kmax_cap to bound it")  # fmt: skip
        if "velocity_scale" in c:
            raise ConfigError(
                f"{path}.velocity_scale does not apply with a_max = 'drives': "
                "v_0 = sqrt(k_max / k_p) follows k_max, so that eq. (11) holds"
            )
        cap = _kmax_cap(c, m)
        gains = saturating_gains(c["kp"], 1.0, c.get("shape", "tanh"))
        label = f"variable-gain PD ({gains.shape}), k_max from the drives"
        # the largest k_max, and its v_0
        return replace(gains, kmax=cap, velocity_scale=np.sqrt(cap / gains.kp), label=label)
    if ("a_max" in c) == ("kmax" in c):
        raise ConfigError(f"{path}: give exactly one of a_max (then eq. 11 gives k_max) or kmax")
    if "kmax" in c:
        kmax = np.array(c["kmax"])
    else:
        kmax = _wrap(f"{path}.a_max", lambda: kmax_from_eq11(c["a_max"], xdd0))
    kmax_out[name] = [float(v) for v in kmax]
    options = {k: c[k] for k in ("shape", "velocity_scale") if k in c}
    return saturating_gains(c["kp"], kmax, **options)
