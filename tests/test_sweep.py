"""varigain sweep: its specs, a real Dask LocalCluster, the store, resume after an interrupt."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from varigain.cli import main
from varigain.sweep import Store
from varigain.sweep.points import grid_values, random_values

SHORT = ["--set", "simulation.horizon=1.0", "--set", "metrics.steady_start=0.5"]


def test_grid_specs_give_lists_linear_and_log_ranges():
    assert grid_values("a.b=0,0.01,0.05") == ("a.b", [0.0, 0.01, 0.05])
    key, lin = grid_values("a.b=0:0.1:11")
    assert key == "a.b" and np.allclose(lin, np.linspace(0, 0.1, 11))
    _, log = grid_values("a.b=log:1e-3:1:7")
    assert np.allclose(log, np.logspace(-3, 0, 7))


def test_random_specs_are_reproducible_from_the_seed():
    a = random_values("k.x=uniform:1:2", 50, np.random.default_rng(7))[1]
    b = random_values("k.x=uniform:1:2", 50, np.random.default_rng(7))[1]
    assert a == b and all(1 <= v < 2 for v in a)
    logs = random_values("k.x=loguniform:1e-3:1", 50, np.random.default_rng(7))[1]
    assert all(1e-3 <= v <= 1 for v in logs)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "plant.friction.coulomb_scale=0:1"], "expected 3 finite numbers separated"),
        (["--grid", "plant.friction.coulomb_scale=log:0:1:3"], "start, stop > 0"),
        (["--random", "plant.friction.coulomb_scale=uniform:2:1", "--samples", "3"], "a < b"),
        (["--random", "plant.friction.coulomb_scale=gauss:0:1"], "expected uniform:a:b"),
        (["--grid", "simulation.horizon=-1,-2"], "every point of the sweep is invalid"),
        ([], "needs at least one --grid"),
    ],
)
def test_a_bad_sweep_is_exit_2_naming_what_was_wrong(tmp_path, capsys, args, message):
    out = tmp_path / "s"
    assert main(["sweep", "planar", "--out", str(out), *args]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_a_folder_that_is_not_a_store_is_refused(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    args = ["sweep", "planar", "--out", str(mine), "--grid", "plant.friction.coulomb_scale=0"]
    assert main(args) == 2
    assert "not a varigain sweep store" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_sweep_on_a_local_cluster_stores_every_valid_point_and_lists_the_invalid(tmp_path):
    """Two workers, a grid with one invalid value: one row per valid point and controller, with
    the swept values and the metrics; the invalid point in invalid.json and the report."""
    out = tmp_path / "s"
    grid = "simulation.control_period=0.001,0.002,-1"
    assert main(["sweep", "planar", "--out", str(out), "--grid", grid, "--workers", "2",
                 "--batch", "1", *SHORT]) == 0  # fmt: skip
    df = Store(out).frame()
    assert len(df) == 4 and set(df["controller"]) == {"constant", "variable"}
    assert sorted(set(df["simulation.control_period"])) == [0.001, 0.002]
    assert (df["status"] == "ok").all() and np.isfinite(df["steady_rms_error_m_0"]).all()
    report = (out / "report.md").read_text()
    assert "## Invalid points" in report and "simulation.control_period" in report
    assert (out / "sweep_lines.png").is_file()


POINTS = 2 * 30  # two controllers


def _command(out):
    return [sys.executable, "-m", "varigain.cli", "sweep", "planar", "--out", str(out),
            "--grid", "plant.friction.coulomb_scale=0:0.3:30", "--workers", "1", "--batch", "1",
            "--set", "simulation.horizon=10.0", "--set", "metrics.steady_start=5.0"]  # fmt: skip


def test_an_interrupted_sweep_resumes_with_only_the_missing_points(tmp_path, capsys):
    """SIGTERM the sweep once a few tasks are stored; rerunning the same command runs only the
    missing points, and the final store equals that of an uninterrupted sweep."""
    out = tmp_path / "cut"
    proc = subprocess.Popen(_command(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "rows").exists() and any((out / "rows").glob("*.parquet")):
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep ended before it could be interrupted"
    os.kill(proc.pid, signal.SIGTERM)
    proc.wait(timeout=60)
    stored = len(Store(out).frame())
    assert 1 <= stored < POINTS, f"{stored} rows stored before the interrupt"
    assert main(_command(out)[3:]) == 0
    said = capsys.readouterr().out
    assert f"{stored} already stored, {POINTS - stored} to run" in said
    whole = tmp_path / "whole"
    assert main(_command(whole)[3:]) == 0
    cols = ["key", "controller", "plant.friction.coulomb_scale", "steady_rms_error_m_0",
            "steady_rms_error_m_1", "saturated_fraction"]  # fmt: skip
    a = Store(out).frame()[cols].sort_values("key").reset_index(drop=True)
    b = Store(whole).frame()[cols].sort_values("key").reset_index(drop=True)
    assert a.equals(b)
