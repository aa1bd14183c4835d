"""A check run apart in a forked process (varigain.app.background): what it returns, what it
says, and how it fails, as a check in a thread would."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from varigain.app.background import CheckFailed, apart, can_fork
from varigain.errors import ConfigError
from varigain.sim.simulate import simulate

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forks on Linux")


def _counts(exp, progress):
    for k in range(3):
        progress(f"line {k}")
    return {"pid": os.getpid(), "exp": exp}


def test_the_check_runs_in_another_process_and_its_lines_and_result_come_back():
    said = []
    job = apart(_counts, {"a": [1.0, 2.0]}, said.append)
    out = job.result()
    assert out["exp"] == {"a": [1.0, 2.0]}  # the run's objects without pickling them there
    assert out["pid"] != os.getpid()
    assert said == ["line 0", "line 1", "line 2"]  # in order, before the result


def _config(exp, progress):
    raise ConfigError("tsid is not installed")


def _bug(exp, progress):
    return {"x": 1 / 0}


def _dies(exp, progress):
    progress("about to go")
    os._exit(7)


@pytest.mark.parametrize(("check", "message"), [
    (_config, "^tsid is not installed$"),
    (_bug, "^ZeroDivisionError: division by zero$"),
    (_dies, r"ended without a result \(exit code 7\)"),
])  # fmt: skip
def test_a_check_that_fails_apart_fails_with_what_a_thread_would_say(check, message):
    said = []
    job = apart(check, None, said.append)
    with pytest.raises(CheckFailed, match=message):
        job.result()
    assert said == (["about to go"] if check is _dies else [])


def _sleeps(exp, progress):
    time.sleep(60)
    return {}


def test_stop_ends_a_child_the_run_no_longer_needs():
    job = apart(_sleeps, None, lambda line: None)
    t0 = time.perf_counter()
    job.stop()
    assert time.perf_counter() - t0 < 10
    with pytest.raises(CheckFailed, match="without a result"):
        job.result()


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: never apart")
def test_a_fork_only_where_no_other_thread_runs(monkeypatch):
    import threading

    started, release = threading.Event(), threading.Event()
    other = threading.Thread(target=lambda: (started.set(), release.wait()))
    other.start()
    started.wait()
    try:
        assert not can_fork()
    finally:
        release.set()
        other.join()
    monkeypatch.setattr(threading, "active_count", lambda: 1)  # as in the command line's run
    assert can_fork()


AHEAD = """
import sys
sys.path.insert(0, sys.argv[1])
from tiny import plus_one
from varigain.app import background
from varigain.sim import forms

background.fork_ahead(lambda: plus_one(1.0))
forms.wait_elsewhere()  # as the run's first loop_module does
assert plus_one(2.0) == 3.0
print(sum(plus_one._cache_hits.values()), sum(plus_one._cache_misses.values()))
"""


def test_what_a_child_compiles_ahead_the_process_loads_from_numbas_cache(tmp_path):
    """fork_ahead's child fills numba's cache while the process goes on; once waited for,
    the process's first call loads the compiled code instead of compiling it again (a fresh
    process with an empty cache: nothing else compiled it)."""
    (tmp_path / "tiny.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef plus_one(x):\n    return x + 1.0\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    proc = subprocess.run([sys.executable, "-c", AHEAD, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "0"]  # one load from the cache, no compile


BESIDE = """
from varigain import scenario
from varigain.app import background
from varigain.sim.law_kernels import law_kernel

exp = background.ahead_experiment(scenario.load_document("planar")[0])
background._terms_out_of_line = lambda exp: True  # as a six- or seven-joint arm's form
background.law_beside(exp)
model, task = background._model_and_task(exp)
kernel = law_kernel(model.dof, task.dimension)
kernel(*background.law_arguments(exp))  # as the samples' typing reaches the law
print(sum(kernel._cache_hits.values()), sum(kernel._cache_misses.values()))
"""


def test_the_law_compiled_beside_is_loaded_by_the_compile_that_waits_for_it(tmp_path):
    """law_beside's child compiles the law into numba's cache; this process's compile of it
    waits for the child and loads that code (a fresh process with empty caches: a compile
    that did not wait would miss the cache and compile the law itself)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
           "VARIGAIN_CACHE_DIR": str(tmp_path / "generated")}  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", BESIDE], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "0"]  # one load from the cache, no compile


@pytest.mark.parametrize("name", ["paper", "planar", "polish", "panda"])
def test_the_experiment_compiled_ahead_has_the_loop_types_of_the_runs(name):
    """The child compiles the form of its own experiment (no path check, one RK4 step a
    period); that is the run's form only if every bundle has the run's numba types."""
    import numba

    from varigain import scenario
    from varigain.app import auto_design
    from varigain.app.background import ahead_experiment
    from varigain.sim.simulate import loop_arguments

    doc = auto_design.placeholders(scenario.load_document(name)[0])
    quick, real = ahead_experiment(doc), scenario.build(doc)
    assert quick.settings.plant_substeps == 1 and real.settings.plant_substeps >= 1

    def types(exp, c):
        args = loop_arguments(
            exp.plant, c, exp.trajectory, exp.settings, exp.q0, np.zeros(exp.robot.dof)
        )
        return numba.typeof(args)

    for c, c_real in zip(quick.controllers, real.controllers, strict=True):
        assert types(quick, c) == types(real, c_real)


def test_jobs_meanwhile_run_before_the_wait_and_only_when_there_is_one(monkeypatch):
    """forms.meanwhile: the job runs at the first wait_elsewhere, before the compile it
    waits for is joined; with no compile elsewhere it is dropped at once (its work comes
    when due), so no later command's wait runs it."""
    from varigain.sim import forms

    monkeypatch.setattr(forms, "_ELSEWHERE", [])
    monkeypatch.setattr(forms, "_MEANWHILE", [])
    order = []
    forms.meanwhile(lambda: order.append("dropped"))
    forms.wait_elsewhere()
    assert order == []  # nothing compiled elsewhere: dropped
    forms.compiled_elsewhere(lambda: None)
    forms.wait_elsewhere()
    assert order == []  # and not kept for the next wait
    forms.compiled_elsewhere(lambda: order.append("wait"))
    forms.meanwhile(lambda: order.append("job"))
    forms.wait_elsewhere()
    forms.wait_elsewhere()  # each once
    assert order == ["job", "wait"]


def test_the_rehearsal_compiles_the_types_a_run_later_asks_for(paper, monkeypatch):
    """background.rehearse calls the Lyapunov function, the streamed metrics and the figures'
    kinematics on stand-ins (simulate.blank, the start): it saves a compile only if those
    have the numba types of the calls a real run makes, here of a short paper run, streamed
    as the checks stream it, and its joint angles drawn as the figures draw them."""
    import numba

    from varigain.analysis import metrics
    from varigain.app.background import rehearse
    from varigain.control import law
    from varigain.dynamics import kernels
    from varigain.output import pictures
    from varigain.sweep.evaluate import streamed

    seen: dict[str, list] = {"reduce": [], "frames": [], "lyapunov": []}

    def recorder(key):
        def record(*args):
            seen[key].append(numba.typeof(args))

        return record

    monkeypatch.setattr(metrics, "_reduce_window", recorder("reduce"))
    monkeypatch.setattr(kernels, "frames", recorder("frames"))
    monkeypatch.setattr(law, "lyapunov_records", recorder("lyapunov"))
    rehearse(paper)
    rehearsed = {k: set(v) for k, v in seen.items()}
    assert all(rehearsed.values())  # each was called
    for v in seen.values():
        v.clear()
    short = replace(paper.settings, horizon=0.05)
    c = paper.controllers[1]
    streamed(paper, paper.plant, c, short)
    res = simulate(paper.plant, c, paper.trajectory, paper.q0, short)
    for other in paper.controllers:  # every law's data: one type
        simulate(paper.plant, other, paper.trajectory, paper.q0, short)
    pictures.body_poses(paper.robot, res.q[::10])
    assert all(seen.values())
    assert {k: set(v) for k, v in seen.items()} == rehearsed


def test_a_job_meanwhile_may_itself_ask_for_a_loop_form(monkeypatch):
    """The jobs run outside wait_elsewhere's lock: one that asks for a loop form (and so
    waits in turn) does not deadlock."""
    import threading

    from varigain.sim import forms

    monkeypatch.setattr(forms, "_ELSEWHERE", [])
    monkeypatch.setattr(forms, "_MEANWHILE", [])
    order = []
    forms.compiled_elsewhere(lambda: order.append("wait"))
    forms.meanwhile(lambda: (forms.wait_elsewhere(), order.append("job")))
    done = threading.Thread(target=forms.wait_elsewhere, daemon=True)
    done.start()
    done.join(10.0)
    assert not done.is_alive() and order == ["wait", "job"]
