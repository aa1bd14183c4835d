"""A check run apart in a forked process (varigain.app.background): what it returns, what it
says, and how it fails, as a check in a thread would."""

from __future__ import annotations

import os
import sys
import time

import pytest

from varigain.app.background import CheckFailed, apart, can_fork
from varigain.errors import ConfigError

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
