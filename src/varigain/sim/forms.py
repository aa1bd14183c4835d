"""The loop's compiled forms: the generic loop, the loop for a shape, the loop for a robot.

:mod:`varigain.sim.loop` is the template. The generic form is the module itself, compiled
once for every size; the loop for a shape (n joints, m task rows) is its source with the
dimensions and the solver traced for them; the loop for a robot adds the robot's model terms
generated from its data (:mod:`varigain.jit`). Each generated module redefines only the
hooks of the template's marked section (``model_terms`` .. ``dimensions``).
"""

from __future__ import annotations

import hashlib
import inspect
import re
import threading
import time
import types
import warnings
from collections.abc import Callable

from varigain.errors import ConfigError
from varigain.jit import emit
from varigain.jit.cache import load_generated
from varigain.robots import SerialChain
from varigain.sim import loop
from varigain.systems import System
from varigain.tasks import PositionTask, task_on

#: The compiled loops :func:`simulate` can run (its ``kernel`` argument).
KERNELS = ("auto", "robot", "structure", "generic")

#: Calls that wait for another process compiling a loop form into numba's cache, which this
#: one will load instead of compiling it again (:func:`compiled_elsewhere`).
_ELSEWHERE: list[Callable[[], None]] = []
#: Jobs for this process while it waits (:func:`meanwhile`).
_MEANWHILE: list[Callable[[], None]] = []
_WAITED = [0.0]
_ELSEWHERE_LOCK = threading.Lock()


def compiled_elsewhere(wait: Callable[[], None]) -> None:
    """Make the next :func:`loop_module` call ``wait()`` first.

    For a process that compiles a loop form ahead (:func:`varigain.app.background.compile_ahead`):
    numba loads a form from its cache when it meets the form's first call, so this process's
    first run must not start until that compile is written, or both would compile it.
    """
    with _ELSEWHERE_LOCK:
        _ELSEWHERE.append(wait)


def meanwhile(job: Callable[[], None]) -> None:
    """Make the next :func:`wait_elsewhere` run ``job`` first, if there is a compile to wait for.

    For work this process would do later, done while it has nothing else to do. With no
    compile elsewhere registered the job is dropped at once, and that work is done when it
    comes.
    """
    with _ELSEWHERE_LOCK:
        if _ELSEWHERE:
            _MEANWHILE.append(job)


def wait_elsewhere() -> None:
    """Wait for every compile :func:`compiled_elsewhere` registered (each once).

    The jobs of :func:`meanwhile` run before the first wait, outside the lock: a job may
    ask for a loop form itself.
    """
    with _ELSEWHERE_LOCK:
        jobs = _MEANWHILE[:]
        _MEANWHILE.clear()
    for job in jobs:
        job()
    with _ELSEWHERE_LOCK:
        while _ELSEWHERE:
            began = time.perf_counter()
            _ELSEWHERE.pop()()
            _WAITED[0] += time.perf_counter() - began


def waited_elsewhere() -> float:
    """Seconds this process has spent in :func:`wait_elsewhere`'s waits, in all."""
    return _WAITED[0]


def loop_module(
    kernel: str, model: SerialChain, plant: SerialChain, task: PositionTask
) -> types.ModuleType:
    """The compiled loop module for ``kernel`` (:data:`KERNELS`; see :func:`simulate`).

    Args:
        kernel: one of :data:`KERNELS`.
        model: the robot the controller inverts.
        plant: the robot as it really is.
        task: what the controller tracks.
    """
    if kernel not in KERNELS:
        raise ConfigError(f"kernel must be one of {', '.join(KERNELS)}; got {kernel!r}")
    wait_elsewhere()
    if isinstance(model, System) or isinstance(plant, System):
        return system_loop(model, plant)
    if kernel == "auto":
        kernel = "robot" if shipped(model) and shipped(plant) else "structure"
        if model.dof > MAX_UNROLLED_JOINTS:
            warnings.warn(GeneratorFallback(
                f"{model.name!r} has {model.dof} joints, more than the {MAX_UNROLLED_JOINTS} of "
                "the largest arm whose loop is compiled for its size (the Panda's: about 70 s "
                "on a 2-core machine, and the time grows with the chain); it runs the "
                "generic loop, compiled once for every size"), stacklevel=2)  # fmt: skip
            kernel = "generic"
    if kernel == "generic":
        return loop
    if kernel == "robot":
        try:
            return compiled_loop(model, plant, task)
        except Exception as exc:  # noqa: BLE001 -- any generator failure: the structural loop
            warnings.warn(GeneratorFallback(
                f"the loop for {model.name!r} could not be generated ({type(exc).__name__}: "
                f"{exc}); it runs the loop for its shape instead, which is exact but slower "
                "(bench/results.json: about a third of the generated loop's speed on the "
                "paper's PUMA, half on the Panda)"), stacklevel=2)  # fmt: skip
    return structural_loop(model.dof, task.dimension)


#: Chains longer than this run the generic loop under "auto": a loop compiled for its size
#: was measured up to the 7 joints of the Panda (its generated loop: 186 s of compiling here,
#: 175 s with numba's LLVM optimisation off, so the time is numba's own passes over the
#: unrolled code, which grow with the chain; 70 s since the generated terms are inlined by
#: LLVM, :data:`varigain.jit.emit.LINKED`), and none longer ships.
MAX_UNROLLED_JOINTS = 7


class GeneratorFallback(UserWarning):
    """The loop generated for a robot failed; the structural loop runs instead (slower)."""


#: The data key of each registered robot as shipped, by name, as :func:`shipped` needed them.
_SHIPPED: dict[str, str] = {}


def _data_key(*robots: SerialChain, task: PositionTask | None = None) -> str:
    """A digest of the robots' chain data, and of ``task``'s kind and rows if given.

    Not the task's frame: the generated code reads it at run time
    (:func:`varigain.jit.emit.model_source`).
    """
    parts = []
    for r in robots:
        parts += [a.tobytes() for a in r.kernel_data()]
    if task is not None:
        t = task.data()
        parts += [bytes([t.kind]), t.rows.tobytes()]
    return hashlib.sha256(b"".join(parts)).hexdigest()


def shipped(robot: SerialChain) -> bool:
    """True when ``robot`` has the chain data of a registered robot as shipped (any task).

    Only those get a loop generated for their data: a study that varies a robot's data would
    otherwise generate and compile a new module per variant. The task may be any: a pose
    task's frame is a scenario's choice, read at run time by the generated code, so every
    frame shares one module (measured before the frame became data, an
    interleaved A/B of 5 runs each: 186x against 130x real time for the loop of the shape on
    the panda scenario, 335x against 181x on ur5, 329x against 181x on puma6).
    """
    from varigain.robots.registry import MODELS

    key = _data_key(robot)
    with _LOOPS_LOCK:
        # the registered robot of the same name first: the others' URDFs and the check of
        # their inertia (3 s of a cold start, on the path of the loop's compile) only for a
        # robot that is not its namesake as shipped
        names = [robot.name] if robot.name in MODELS else []
        for name in [*names, *MODELS]:
            if name not in _SHIPPED:
                _SHIPPED[name] = _registered_key(MODELS[name])
            if _SHIPPED[name] == key:
                return True
    return False


def _registered_key(make: Callable[[], SerialChain]) -> str:
    """The data key of a registered robot; "" for one of an extra that is not installed."""
    try:
        return _data_key(make())
    except ConfigError:
        return ""


def _shape_hooks(n: int, m: int, decorator: str = emit.INLINED) -> str:
    """The hooks of every form compiled for n joints and m task rows.

    The solve traced for n, a redundant arm's inverse traced for n and m, the dimensions as
    constants, and the law compiled for them (:func:`varigain.sim.law_kernels.law_kernel`).
    """
    return (
        emit.solver_source(n, decorator=decorator)
        + (emit.inverse_source(n, m, decorator=decorator) if n > m else "")
        + "\n\n@njit(cache=True, inline='always')\n"
        + "def dimensions(q0, task):  # noqa: ARG001 -- the generic one's arguments\n"
        + f"    return {n}, {m}\n\n\n"
        + f"sample_law = law_kernel({n}, {m})\n"
    )


def structural_loop(n: int, m: int) -> types.ModuleType:
    """:mod:`varigain.sim.loop` with n joints and m task rows as constants, every datum an array.

    Compiled once per (n, m) and machine: any robot of that shape runs it without compiling.
    """
    key = f"structure-{n}-{m}"
    with _LOOPS_LOCK:
        if key not in _LOOPS:
            source = (
                f"# Generated by varigain: the loop of varigain.sim.loop, {n} joints, {m} task\n"
                "# rows, the robot's data read from arrays. Do not edit; delete to regenerate.\n"
                + inspect.getsource(loop)
                + "\n\n"
                + _shape_hooks(n, m)
            )
            _LOOPS[key] = load_generated(source, f"loop_n{n}_m{m}")
        return _LOOPS[key]


_LOOPS: dict[str, types.ModuleType] = {}
_LOOPS_LOCK = threading.Lock()


def compiled_loop(
    model: SerialChain, plant: SerialChain | None = None, task: PositionTask | None = None
) -> types.ModuleType:
    """The loop module compiled for a controller's ``model``, a ``plant`` robot and ``task``.

    :mod:`varigain.sim.loop` with ``model_terms`` generated from the model's data, ``plant_terms``
    from the plant's (the model's own when ``plant`` is None or has the same data) and the
    dimensions as constants. Memoised on both robots' data and the task's kind and rows, so
    the tracing runs once per pair, task and process. ``task`` None: the tool point's
    position along the model's workspace axes.
    """
    plant = plant or model
    task = task_on(model, task)
    n, m = model.dof, task.dimension
    margs, pargs, task_data = model.kernel_data(), plant.kernel_data(), task.data()
    key = _data_key(model, plant, task=task)
    with _LOOPS_LOCK:
        if key not in _LOOPS:
            which = (f"the robot {model.name!r}" if model.same_data(plant) else
                     f"the model {model.name!r} of a plant {plant.name!r}")  # fmt: skip
            terms = emit.model_source(margs, task_data)
            how = terms.partition("\n")[0]  # the decorator the model's length chose, for all
            source = (
                f"# Generated by varigain for {which}: the loop of\n"
                "# varigain.sim.loop followed by the model kernels, which replace the\n"
                "# generic ones. Do not edit; delete to regenerate.\n"
                + inspect.getsource(loop)
                + "\n\n# -- the models, generated by varigain.jit --\n"
                + terms
                + emit.model_source(pargs, task_data, "plant_terms", skip=("jdqd", "R"),
                                    decorator=how)
                + _shape_hooks(n, m, how)
            )  # fmt: skip
            stem = "loop_" + re.sub(r"\W", "_", model.name)
            _LOOPS[key] = load_generated(source, stem)
        return _LOOPS[key]


def system_loop(model: System, plant: System) -> types.ModuleType:
    """:mod:`varigain.sim.loop` compiled for a controller's ``model`` system and a ``plant`` one.

    The hooks call the systems' own compiled functions (:mod:`varigain.systems.functions`),
    found by the digest of their sources, which the generated source holds: an edited model
    gives a new module, never stale code. The parameters stay data, so one module serves
    every parameter vector of a pair of models.
    """
    if not (isinstance(model, System) and isinstance(plant, System)):
        raise ConfigError(f"a system's loop needs a system as the model and as the plant; got "
                          f"{type(model).__name__} and {type(plant).__name__}")  # fmt: skip
    n, m = model.dof, len(model.outputs)
    if plant.dof != n or plant.outputs != model.outputs:
        raise ConfigError(f"the model {model.name!r} and the plant {plant.name!r} differ in "
                          "their coordinates or outputs")  # fmt: skip
    key = f"system-{model.functions.digest}-{plant.functions.digest}"
    with _LOOPS_LOCK:
        if key not in _LOOPS:
            source = (
                f"# Generated by varigain for the system {model.name!r}: the loop of\n"
                "# varigain.sim.loop with hooks that call the system's functions, registered\n"
                "# under their sources' digests. Do not edit; delete to regenerate.\n"
                + inspect.getsource(loop)
                + "\n\n# -- the system's functions --\n"
                + "from varigain.systems import compiled as _system\n"
                + "from varigain.systems.functions import registered as _registered\n\n"
                + f"_MODEL = _registered({model.functions.digest!r}).compiled\n"
                + f"_PLANT = _registered({plant.functions.digest!r}).compiled\n"
                + _system_hooks(model.functions.actuated, plant.functions.actuated)
                + _shape_hooks(n, m)
            )  # fmt: skip
            _LOOPS[key] = load_generated(source, "loop_system_" + re.sub(r"\W", "_", model.name))
        return _LOOPS[key]


def _system_hooks(model_actuated: bool, plant_actuated: bool) -> str:
    """The hooks of a system's loop: its terms, and its inputs through G(q) (if it has one)."""
    out = []
    for hook, which in (("model_terms", "_MODEL"), ("plant_terms", "_PLANT")):
        for role in ("inertia", "bias", "output", "actuation"):
            out.append(f"{which}_{role} = {which}.get({role!r})\n")
        # the model's G(q) for the drives law's room on the inputs (law.follow_drives)
        own_map = (f"    {which}_actuation(chain.params, q, out.G)\n"
                   if hook == "model_terms" and model_actuated else "")  # fmt: skip
        out.append(
            f"\n\n@njit(cache=True, inline='always')\n"
            f"def {hook}(chain, task, q, qd, ws, out):  # noqa: ARG001\n"
            f"    {which}_inertia(chain.params, q, out.M)\n"
            f"    {which}_bias(chain.params, q, qd, out.c)\n"
            f"    {which}_output(chain.params, q, qd, out.p, out.J, out.jdqd)\n" + own_map + "\n"
        )
    out.append(
        "\n@njit(cache=True, inline='always')\n"
        "def actuation_size(n):  # noqa: ARG001\n"
        + f"    return {'n' if model_actuated else '0'}\n\n"
    )
    # the single step: the system's parameters in the place of a chain's, and its inputs
    out.append(
        "\nfrom varigain.bundles import ChainData as _ChainData\n"
        "from varigain.bundles import SystemData as _SystemData\n\n"
        "_unpack_system_step = flat.unpacker(StepData, {_ChainData: _SystemData})\n\n\n"
        "@njit(cache=True, inline='always')\n"
        "def step_bundles(floats, ints, table):\n"
        "    return _unpack_system_step(floats, ints, table)\n\n\n"
        "@njit(cache=True, inline='always')\n"
        "def to_inputs(terms, tau):  # noqa: ARG001\n"
        + ("    _system.solve_in_place(terms.G, tau)\n" if model_actuated else "    return\n")
    )
    out.append(
        "\n@njit(cache=True, inline='always')\n"
        "def deliver(control, plant, tcmd, q, qd, terms, drive):  # noqa: ARG001\n"
        "    to_inputs(terms, tcmd)\n"
        "    _system.clip_inputs(plant.drives, plant.limits_on, tcmd, drive)\n\n"
    )
    body = ("    _PLANT_actuation(plant.model.params, q, gq)\n"
            "    _system.apply_map(gq, u, out)\n    return out\n") if plant_actuated else (
            "    return u\n")  # fmt: skip
    out.append(
        "\n@njit(cache=True, inline='always')\n"
        "def stage_force(plant, q, u, gq, out):  # noqa: ARG001\n" + body
    )
    return "".join(out)
