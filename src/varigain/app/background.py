"""Jobs of a run that go on beside the main runs and the compiled checks.

:func:`beside` runs a job in a thread: right for compiled code, which releases the GIL, and
for a job that must share the run's objects. :func:`apart` runs a check in a forked process
of its own: right for a check that is Python through and through, such as TSID's peer, whose
QP loop held the GIL against the design's certificate in a thread, and whose kernels compiled
one after the other with the loop's. Forked from a process with no other thread, the child
has the run's experiment without pickling it; it sends its progress lines and its result
back through a pipe. :func:`compile_ahead` compiles the loop form of a scenario's runs in a
forked process while the command builds the scenario, and :func:`rehearse_meanwhile` has the
command compile what it needs later while it waits for that.
"""

from __future__ import annotations

import copy
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import Any

from varigain.errors import VarigainError
from varigain.scenario import Experiment

Progress = Callable[[str], None]
Check = Callable[[Experiment, Progress], dict[str, Any]]


def beside(job: Callable[[], Any]) -> Callable[[], Any]:
    """Start ``job`` in a daemon thread; returns the call that waits for its result.

    A daemon, so that an interrupt of the command does not wait for the job to finish (a
    pool's worker would be joined at exit: 12 s of TSID's loop after a Ctrl-C).
    """
    box: list[Any] = []
    thread = threading.Thread(target=lambda: box.append(job()), daemon=True)
    thread.start()

    def result() -> Any:
        thread.join()
        return box[0]

    return result


class CheckFailed(VarigainError):
    """A check that ran apart raised; the message is what the run's report says of it."""


def failure(exc: Exception) -> str:
    """What the report says of a check that raised ``exc``.

    A varigain error's own message; any other exception's, with its type.
    """
    return str(exc) if isinstance(exc, VarigainError) else f"{type(exc).__name__}: {exc}"


def quiet_child() -> None:
    """Set a forked child's signals: SIGINT ignored, SIGTERM and SIGHUP at their defaults.

    The parent handles an interrupt (it ends its children on the way out), and SIGTERM or
    SIGHUP, whose handlers the child inherited from the command, just end the child, with no
    traceback.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def can_fork() -> bool:
    """Whether :func:`apart` may fork here: Linux, two cores or more, no thread but this one.

    A fork copies only the calling thread: a lock another thread holds would stay locked in
    the child for ever. On one core a process apart would only take turns with the run.
    """
    return (sys.platform.startswith("linux") and (os.cpu_count() or 1) > 1
            and threading.active_count() == 1)  # fmt: skip


class Apart:
    """A check running in a forked daemon process (:func:`apart`)."""

    def __init__(self, check: Check, exp: Experiment, progress: Progress) -> None:
        """Fork the child and a thread that relays its progress lines; :func:`can_fork`."""
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        self._receive, send = ctx.Pipe(duplex=False)
        self._child = ctx.Process(target=_child, args=(check, exp, send), daemon=True)
        self._child.start()
        send.close()  # the child's end: the parent's copy would keep the pipe open for ever
        self._box: list[tuple[str, Any]] = []
        self._progress = progress
        self._reader = threading.Thread(target=self._relay, daemon=True)
        self._reader.start()

    def _relay(self) -> None:
        while True:
            try:
                kind, payload = self._receive.recv()
            except (EOFError, OSError):
                return
            if kind != "say":
                self._box.append((kind, payload))
                return
            self._progress(payload)

    def result(self) -> dict[str, Any]:
        """Wait for the check; :class:`CheckFailed` with its error, or if it left none."""
        self._reader.join()
        self._child.join()
        self._receive.close()
        if not self._box:
            raise CheckFailed(
                f"its process ended without a result (exit code {self._child.exitcode})"
            )
        kind, payload = self._box[0]
        if kind == "error":
            raise CheckFailed(payload)
        return payload

    def stop(self) -> None:
        """End the child if it still runs (the run failed before it needed the result)."""
        if self._child.is_alive():
            self._child.terminate()
        self._child.join()


def apart(check: Check, exp: Experiment, progress: Progress) -> Apart:
    """Start ``check(exp, ...)`` in a forked daemon process (:func:`can_fork` must hold).

    Its progress lines reach ``progress`` as they come; :meth:`Apart.result` waits for what
    it returns.
    """
    return Apart(check, exp, progress)


def _child(check: Check, exp: Experiment, send: Any) -> None:
    quiet_child()
    try:
        out: tuple[str, Any] = ("ok", check(exp, lambda line: send.send(("say", line))))
    except Exception as exc:  # the report names it, as a check's in a thread
        out = ("error", failure(exc))
    send.send(out)
    send.close()


#: The longest wait for a loop compiled ahead [s]: the Panda's took 70-120 s here; a child
#: that has not finished by then is ended, and the run compiles the loop itself.
AHEAD_WAIT = 600.0


def compile_ahead(doc: dict[str, Any]) -> None:
    """Compile the loop form of scenario ``doc``'s runs in a forked process, now.

    ``doc``: the scenario document, overrides applied and any ``a_max = "auto"`` a number
    (:func:`varigain.app.auto_design.placeholders`: the loop's types do not depend on it).

    The command's own process meanwhile builds the scenario (the path check's inverse
    kinematics, whose kernels compile too: 8.5 s of a cold paper run); its first run then
    waits for the child (:func:`varigain.sim.forms.compiled_elsewhere`) and loads the form
    from numba's cache. The child builds the scenario as :func:`ahead_experiment` does and
    runs one period of its first controller; it says nothing, and whatever fails in it (bad
    input, a guard at its unchecked start) the command's own build and runs meet and report.
    Only where :func:`can_fork` holds, and only for the built-in plant (MuJoCo's runs
    compile no loop).
    """
    if can_fork() and doc.get("plant", {}).get("engine", "builtin") == "builtin":
        fork_ahead(partial(_one_period, doc))


def rehearse_meanwhile(exp: Experiment) -> None:
    """Have this process :func:`rehearse` ``exp`` while its loop compiles ahead, if it does.

    Run by the first loop form this process asks for (:func:`varigain.sim.forms.meanwhile`),
    which then waits for the compile ahead: the time is this process's own, spent idle
    otherwise.
    """
    from varigain.sim import forms

    forms.meanwhile(partial(rehearse, exp))


def rehearse(exp: Experiment) -> None:
    """Compile now the kernels that ``exp``'s run would compile after its loop.

    The Lyapunov function (after each run's loop, in this process), the streamed metrics
    (this process's checks), the design's kernels (its search and certificate run in a
    process forked after the main runs, which inherits them) and the figures' kinematics
    (their forked workers). In a cold ``varigain paper`` they compiled on paths the run
    waits for: 4.7 s on this project's 2-core machine in a slow hour. Each is called on
    stand-ins with a run's types (:func:`varigain.sim.simulate.blank`); nothing is kept but
    numba's compiled code, and what fails here the real calls meet and report.
    """
    import numpy as np

    from varigain.analysis import metrics
    from varigain.control import law
    from varigain.design import bounds, interval
    from varigain.output import pictures
    from varigain.sim.simulate import blank, blank_records, loop_arguments

    robot, q0 = exp.robot, exp.q0[None, :]
    n, m = robot.dof, exp.task.dimension
    try:
        # V after every run's loop (varigain.sim.loop.run_loop), for its law's data
        bundles, _ = loop_arguments(exp.plant, exp.controllers[0], exp.trajectory,
                                    exp.settings, exp.q0, np.zeros(n))  # fmt: skip
        laws, records = bundles[1].law, blank_records(2, n, m)
        law.lyapunov_records(laws.gain_kind, laws.shape, laws.gains, laws.follows_drives,
                             records["cart"], records["lyapunov"], 2)  # fmt: skip
        metrics.streamed_summary([blank(2, n, m)], exp.settings.control_period, 2)
        interval.next_down(np.zeros(1))
        bounds.sampled(robot, q0, np.zeros_like(q0))
        pictures.body_poses(robot, q0)
    except Exception:  # noqa: BLE001,S110 -- a rehearsal: the real calls report their errors
        pass


def ahead_experiment(doc: dict[str, Any]) -> Experiment:
    """``doc`` built for compiling its loop: no path check, one Runge-Kutta step a period.

    Neither changes the loop's types (tested: the bundles of every embedded arm's runs have
    the types of this experiment's), and both save what the child would spend before it
    reaches the compile (the path check's kernels, the stiffness's).
    """
    from varigain import scenario

    quick = copy.deepcopy(doc)
    sim = quick.setdefault("simulation", {})
    if "plant_step" not in sim:
        sim["plant_substeps"] = 1
    return scenario.build(quick, check_path=False)


def _one_period(doc: dict[str, Any]) -> None:
    from varigain.control import law
    from varigain.sim.simulate import simulate

    # the loop's form is what the command waits for; V's kernel, which every run calls after
    # its loop, the command compiles itself meanwhile (rehearse): this throwaway child skips it
    law.lyapunov_records = lambda *args: None
    exp = ahead_experiment(doc)
    law_beside(exp)
    simulate(exp.plant, exp.controllers[0], exp.trajectory, exp.q0,
             replace(exp.settings, horizon=exp.settings.control_period))  # fmt: skip


def law_beside(exp: Experiment) -> None:
    """Compile the law of ``exp``'s loop form in a forked process, where that pays.

    numba compiles the samples' callees one after the other, as its typing of the samples
    reaches each call. A six- or seven-joint arm's form calls its generated terms out of line
    (:data:`varigain.jit.emit.LINKED`), and they come before the law: the Panda's model,
    plant and task inverse took 5.5 s of its 18.5 s, and its law 5.4 s (numba's compile
    events, this project's 2-core machine). So the law compiles here in a process of its
    own, with the types the samples give it (the single step's, tested as the same), into
    numba's cache, and this process's compile of the law, when its samples reach it, waits
    for that process and loads what it wrote. A form that inlines its terms (the paper's
    PUMA) reaches its law at once, and would only wait: it compiles its law itself.
    """
    if not (can_fork() and _terms_out_of_line(exp)):
        return
    from varigain.sim.law_kernels import law_kernel

    model, task = _model_and_task(exp)
    kernel = law_kernel(model.dof, task.dimension)
    args = law_arguments(exp)
    # os.fork, not multiprocessing: this runs in the compile-ahead child, a daemon, which
    # multiprocessing allows no children
    pid = os.fork()
    if pid == 0:
        _end_with_parent()
        _silently(partial(kernel, *args))
    plain = kernel.compile

    def after_child(sig: Any) -> Any:
        _reap(pid, AHEAD_WAIT)
        kernel.compile = plain
        return plain(sig)

    kernel.compile = after_child


def _end_with_parent() -> None:
    """Have Linux end this process when its parent ends (an interrupted command's child)."""
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def _reap(pid: int, wait: float) -> None:
    """Wait up to ``wait`` seconds for child ``pid`` to end; kill it after that."""
    import time

    deadline = time.monotonic() + wait
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return
        time.sleep(0.01)


def _model_and_task(exp: Experiment) -> tuple[Any, Any]:
    c = exp.controllers[0]
    model = c.model or exp.plant.robot
    return model, c.task_of(model)


def _terms_out_of_line(exp: Experiment) -> bool:
    """Whether ``exp``'s loop form calls its generated terms out of line (LLVM inlines them)."""
    from varigain.sim.forms import loop_module

    model, task = _model_and_task(exp)
    terms = getattr(loop_module("auto", model, exp.plant.robot, task), "model_terms", None)
    return bool(getattr(terms, "targetoptions", {}).get("forceinline"))


def law_arguments(exp: Experiment) -> tuple[Any, ...]:
    """Arguments of the law's kernel with the types the samples of ``exp``'s form give it.

    The single step's data (:func:`varigain.sim.step.step_data`), zeros for the state.
    """
    import numpy as np

    from varigain.sim.step import step_data

    model, task = _model_and_task(exp)
    c = exp.controllers[0]
    d = step_data(model, c, exp.trajectory, exp.settings.control_period, exp.q0)
    q = np.array(exp.q0, dtype=float)
    return (d.control.law, d.state.impedance, q, np.zeros(model.dof), np.zeros(task.dimension),
            d.state.des, d.terms, d.work)  # fmt: skip


def fork_ahead(job: Callable[[], Any]) -> None:
    """Run ``job`` in a forked, silent daemon process; the next loop form waits for it.

    For a job that fills numba's cache with what this process is about to compile
    (:func:`varigain.sim.forms.compiled_elsewhere`): waited for at most :data:`AHEAD_WAIT`.
    """
    import multiprocessing

    from varigain.sim import forms

    child = multiprocessing.get_context("fork").Process(target=_silently, args=(job,),
                                                        daemon=True)  # fmt: skip
    child.start()

    def wait() -> None:
        child.join(AHEAD_WAIT)
        if child.is_alive():
            child.terminate()
            child.join()

    forms.compiled_elsewhere(wait)


def _silently(job: Callable[[], Any]) -> None:
    quiet_child()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    warnings.simplefilter("ignore")
    try:
        job()
    except BaseException:  # noqa: BLE001,S110 -- the command's own build and runs report it
        pass
    os._exit(0)
