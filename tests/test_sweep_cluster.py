"""varigain sweep --scheduler against a real Dask cluster: a scheduler and two worker processes.

The cluster is started as a user would start one by hand (``dask scheduler``, ``dask worker``
on 127.0.0.1), not by varigain: the sweep only connects to it.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from varigain.app.cli import main
from varigain.sweep import Store

#: The columns two stores of the same points must agree on, bit for bit.
COLUMNS = ["key", "controller", "status", "plant.friction.coulomb_scale",
           "steady_rms_error_m_0", "steady_rms_error_m_1", "saturated_fraction"]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dask", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip


@contextmanager
def _cluster(workers: int = 2):
    """A scheduler on a free port of 127.0.0.1 and ``workers`` single-threaded workers without
    a nanny (a killed worker stays dead); yields (address, worker processes)."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                   "--no-dashboard")]  # fmt: skip
    try:
        for i in range(workers):
            procs.append(_dask("worker", address, "--nthreads", "1", "--no-nanny",
                               "--no-dashboard", "--name", f"w{i}",
                               "--memory-limit", "0"))  # fmt: skip
        _wait_for_workers(address, workers)
        yield address, procs[1:]
    finally:
        # the workers first, then the scheduler, as one shuts a cluster down by hand: a worker
        # that loses its scheduler while it closes can wait 30 s to say goodbye (3 of 8 times)
        _stop(procs[1:])
        _stop(procs[:1])


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()  # reaped: no process is left running when the test ends


def _wait_for_workers(address: str, n: int, timeout: float = 120.0) -> None:
    from distributed import Client

    with Client(address, timeout=timeout) as c:
        c.wait_for_workers(n, timeout=timeout)


def _frame(path):
    return Store(path).frame()[COLUMNS].sort_values(["key", "controller"]).reset_index(drop=True)


def _sweep_args(out, grid: str, horizon: float) -> list[str]:
    return ["sweep", "planar", "--out", str(out), "--grid", grid, "--batch", "1",
            "--set", f"simulation.horizon={horizon}",
            "--set", f"metrics.steady_start={horizon / 2}"]  # fmt: skip


def test_a_sweep_on_an_external_cluster_stores_what_a_local_sweep_stores(tmp_path, capsys):
    """``--scheduler tcp://127.0.0.1:PORT`` runs every point on the cluster's workers; its
    store equals a local sweep's, row for row."""
    grid = "plant.friction.coulomb_scale=0:0.3:6"
    with _cluster() as (address, _):
        assert main([*_sweep_args(tmp_path / "remote", grid, 1.0), "--scheduler", address]) == 0
    said = capsys.readouterr().out
    assert "sweep: 12 points, 0 already stored, 12 to run" in said, said
    assert main([*_sweep_args(tmp_path / "local", grid, 1.0), "--workers", "1"]) == 0
    remote, local = _frame(tmp_path / "remote"), _frame(tmp_path / "local")
    assert len(remote) == 12 and (remote["status"] == "ok").all()
    assert remote.equals(local)


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
def test_a_worker_killed_mid_sweep_loses_nothing(tmp_path):
    """One of the two workers is killed (SIGKILL) once some points are stored: the scheduler
    gives its tasks to the other, the sweep finishes with exit 0, and its store equals a local
    sweep's."""
    grid = "plant.friction.coulomb_scale=0:0.3:24"
    remote = tmp_path / "remote"
    with _cluster() as (address, workers):
        cmd = [sys.executable, "-m", "varigain.app.entry",
               *_sweep_args(remote, grid, 4.0), "--scheduler", address]  # fmt: skip
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            rows = remote / "rows"
            if rows.is_dir() and len(list(rows.glob("*.parquet"))) >= 4:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before a worker could be killed"
        os.kill(workers[0].pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
    assert "Traceback" not in err, err
    local = tmp_path / "local"
    assert main([*_sweep_args(local, grid, 4.0), "--workers", "1"]) == 0
    a, b = _frame(remote), _frame(local)
    assert len(a) == 48 and (a["status"] == "ok").all()
    assert a.equals(b)


def test_tasks_the_cluster_cancels_are_submitted_again_and_the_scenario_scattered_again(
    tmp_path, monkeypatch, capsys
):
    """What a lost worker does to the client, made to happen: the first task and the scattered
    scenario are cancelled as soon as they are submitted (with them every task in flight). The
    sweep scatters the scenario again, submits the cancelled tasks again, and stores every
    point, as a sweep that lost nothing does."""
    from distributed import Client

    real_submit, cancelled = Client.submit, []

    def submit(self, fn, *args, **kwargs):
        fut = real_submit(self, fn, *args, **kwargs)
        if getattr(fn, "__name__", "") == "run_batch" and not cancelled:
            cancelled.append(fut.key)
            self.cancel([fut, args[0]])  # the task and the scenario it reads
        return fut

    grid = "plant.friction.coulomb_scale=0:0.3:8"
    monkeypatch.setattr(Client, "submit", submit)
    assert main([*_sweep_args(tmp_path / "cut", grid, 1.0), "--workers", "1"]) == 0
    monkeypatch.setattr(Client, "submit", real_submit)
    assert cancelled, "no task was cancelled: the test tested nothing"
    assert main([*_sweep_args(tmp_path / "whole", grid, 1.0), "--workers", "1"]) == 0
    a, b = _frame(tmp_path / "cut"), _frame(tmp_path / "whole")
    assert len(a) == 16 and (a["status"] == "ok").all()
    assert a.equals(b)


def test_two_sweeps_scatter_their_scenarios_under_keys_of_their_own():
    """The scheduler's keys are global: two sweeps' scenarios (both with a "robot" and a
    "controllers" entry) must not share a key, or one would run the other's."""
    from distributed import Client

    from varigain.sweep.engine import _scatter

    a = {"robot": {"model": "puma560"}, "controllers": {"c": {}}}
    b = {"robot": {"model": "planar2"}, "controllers": {"d": {}}}
    with Client(processes=False, dashboard_address=":0") as client:
        fa, fb = _scatter(client, a), _scatter(client, b)
        assert fa.key != fb.key
        assert client.submit(lambda x: x, fa).result() == a
        assert client.submit(lambda x: x, fb).result() == b
