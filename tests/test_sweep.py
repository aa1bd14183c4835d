"""varigain sweep: its specs, a real Dask LocalCluster, the store, resume after an interrupt."""

import functools
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from varigain.app.cli import main
from varigain.sweep import Store
from varigain.sweep.points import combine, grid_count, grid_values, identity, random_values

SHORT = ["--set", "simulation.horizon=1.0", "--set", "metrics.steady_start=0.5"]


def test_grid_specs_give_lists_linear_and_log_ranges():
    assert grid_values("a.b=0,0.01,0.05") == ("a.b", [0.0, 0.01, 0.05])
    key, lin = grid_values("a.b=0:0.1:11")
    assert key == "a.b" and np.allclose(lin, np.linspace(0, 0.1, 11))
    _, log = grid_values("a.b=log:1e-3:1:7")
    assert np.allclose(log, np.logspace(-3, 0, 7))


def test_a_points_identity_holds_the_contents_of_its_robot_file(tmp_path):
    """A resumed sweep runs a point again once the URDF it names has changed: the identity
    hashes the file's contents, not only its path; a scenario naming no file keeps its old
    identity."""
    from pathlib import Path

    from varigain import scenario

    urdf = tmp_path / "arm.urdf"
    text = (Path(__file__).parent / "data" / "slider3.urdf").read_text()
    urdf.write_text(text)
    base = {"robot": {"urdf": str(urdf), "tip": "tool"}, "controllers": {"c": {}}}
    axes = [("plant.friction.coulomb_scale", [0.0, 0.1])]

    def keys():
        return [p.key for p in combine(base, axes, [], None, validate=False)]

    before = keys()
    assert len(set(before)) == 2 and keys() == before
    urdf.write_text(text.replace('effort="120"', 'effort="12"'))
    after = keys()
    assert not set(after) & set(before)
    doc, _ = scenario.load_document("planar")
    assert identity(doc, "variable") == identity(doc, "variable", {})


def test_a_points_values_reach_its_document_as_the_values_they_are():
    """Booleans, texts, vectors and non-finite numbers as TOML reads them: a study's
    ``[values]`` of true and false set the boolean, not the text "True" (Python's repr)."""
    from varigain import scenario
    from varigain.sweep.points import document

    doc, _ = scenario.load_document("planar")
    values = {"simulation.joint_limit_guard": False, "controllers.variable.shape": "atan",
              "controllers.variable.kp": [1.0, 2.5], "simulation.max_condition": float("inf")}  # fmt: skip
    out = document(doc, values)
    assert out["simulation"]["joint_limit_guard"] is False
    assert out["controllers"]["variable"]["shape"] == "atan"
    assert out["controllers"]["variable"]["kp"] == [1.0, 2.5]
    assert out["simulation"]["max_condition"] == float("inf")


def test_a_value_given_twice_is_one_point():
    assert grid_values("a.b=0.1,0.2,0.1")[1] == [0.1, 0.2]
    assert grid_values("a.b=1:1:5")[1] == [1.0]
    assert grid_count("a.b=0.1,0.2,0.1") == 2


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
        (["--grid", "plant.friction.coulomb_scale=0:1:1e9"], "the sweep has 2e+09 points"),
        (["--grid", "plant.friction.coulomb_scale=0:1:1e300"], "more than --max-points"),
        (["--grid", "plant.friction.coulomb_scale=0:1:-3"], "a whole number >= 1"),
        (["--grid", "a.b=0:1:1000", "--grid", "c.d=0:1:1000"], "(1,000 x 1,000 values x 2"),
        (["--random", "a.b=uniform:0:1", "--samples", "5000000"], "more than --max-points"),
        (["--grid", "a.b=0:1:11", "--max-points", "10"], "more than --max-points 10;"),
        (["--grid", "a.b=0,1", "--max-points", "0"], "--max-points must be a whole number >= 1"),
        (["--random", "a.b=uniform:0:1", "--samples", "-3"], "--samples must be a whole number"),
        (
            ["--random", "a.b=uniform:0:1", "--samples", "3", "--seed", "-1"],
            "--seed must be a whole number >= 0; got -1",
        ),
        (["--grid", "a.b=0,1", "--workers", "0"], "--workers must be a whole number >= 1"),
        (["--grid", "a.b=0,1", "--workers", "-2"], "--workers must be a whole number >= 1"),
        (
            ["--grid", "a.b=0:1:100000000", "--max-points", "1000000000"],
            "would take about 440 GB of the client's memory",
        ),
        (
            ["--grid", "a.b=0,1", "--controller", "nope"],
            "--controller nope: the scenario has no such controller; it has constant, variable",
        ),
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


def test_a_sweep_on_a_local_cluster_stores_every_valid_point_and_lists_the_invalid(tmp_path,
                                                                                   capsys):  # fmt: skip
    """Two workers, a grid with one invalid value: one row per valid point and controller, with
    the swept values and the metrics; the invalid point in invalid.json and the report. The
    sweep times a point before the cluster runs the rest, and says what the rest will take."""
    out = tmp_path / "s"
    grid = "simulation.control_period=0.001,0.002,-1"
    assert main(["sweep", "planar", "--out", str(out), "--grid", grid, "--workers", "2",
                 "--batch", "1", *SHORT]) == 0  # fmt: skip
    said = capsys.readouterr().out
    assert "sweep: a point takes about" in said and "the other 2 points about" in said
    df = Store(out).frame()
    assert len(df) == 4 and set(df["controller"]) == {"constant", "variable"}
    assert sorted(set(df["simulation.control_period"])) == [0.001, 0.002]
    assert (df["status"] == "ok").all() and np.isfinite(df["steady_rms_error_m_0"]).all()
    report = (out / "report.md").read_text()
    assert "## Invalid points" in report and "simulation.control_period" in report
    assert (out / "sweep_lines.png").is_file()


POINTS = 2 * 30  # two controllers


def _command(out):
    return [sys.executable, "-m", "varigain.app.cli", "sweep", "planar", "--out", str(out),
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


def test_records_keep_each_runs_full_records_and_its_row_is_their_summary(tmp_path):
    """--records: an npz per stored row, a complete run whose metrics are the row's."""
    from varigain.analysis.metrics import summary
    from varigain.sim.result import Result

    out = tmp_path / "s"
    assert main(["sweep", "planar", "--out", str(out), "--grid",
                 "plant.friction.coulomb_scale=0,0.2", "--workers", "1", "--records",
                 *SHORT]) == 0  # fmt: skip
    store = Store(out)
    df = store.frame()
    assert len(df) == 4
    for _, r in df.iterrows():
        res = Result.load(store.records(r["key"]))
        assert res.complete and res.controller == r["controller"]
        s = summary(res, 0.5, 1e-3)
        assert np.allclose([r[f"steady_rms_error_m_{i}"] for i in range(2)],
                           s["steady_rms_error_m"], rtol=1e-12)  # fmt: skip


def test_maps_align_the_controllers_cells_when_one_fails_a_whole_row(tmp_path):
    """A controller with no stored run on a row of the map leaves those cells empty (grey):
    its other rows are not stretched over them (a broadcast would paint a wrong ratio)."""
    from varigain.sweep.report import maps

    rows = []
    for c, fails in (("a", ()), ("b", (1.0,))):
        for x in (0.0, 0.1, 0.2):
            for y in (0.0, 1.0):
                ok = y not in fails
                rows.append({"key": f"{c}{x}{y}", "controller": c, "k.x": x, "k.y": y,
                             "status": "ok" if ok else "failed", "error": "" if ok else "no",
                             **({"steady_rms_error_m_0": 1e-3 * (1 + x + y)} if ok else {})})  # fmt: skip
    import pandas as pd

    df = pd.DataFrame(rows)
    ((title, grid),) = maps(df[df["status"] == "ok"], ["k.x", "k.y"])
    assert title == "" and grid["a"].shape == grid["b"].shape == (2, 3)
    assert np.isnan(grid["b"].loc[1.0]).all() and np.isfinite(grid["a"].loc[1.0]).all()


def test_a_third_key_and_a_vector_key_give_small_multiples(tmp_path):
    """Two numeric keys make the map, a vector-valued key (a study's a_max) the panels."""
    from varigain import scenario
    from varigain.sweep import sweep

    doc, _ = scenario.load_document("planar")
    doc = scenario.apply_overrides(doc, ["simulation.horizon=1.0", "metrics.steady_start=0.5"])
    a_max = doc["controllers"]["variable"]["a_max"]
    other = [2 * a for a in a_max] if isinstance(a_max, list) else 2 * a_max
    res = sweep(doc, tmp_path / "s", ["plant.friction.coulomb_scale=0,0.2",
                                      "plant.mismatch.payload=0,0.1"], workers=1,
                axes=[("controllers.variable.a_max", [a_max, other])], progress=lambda _: None)  # fmt: skip
    df = res.store.frame()
    assert len(df) == 2 * 2 * 2 * 2 and df["controllers.variable.a_max"].nunique() == 2
    report = (tmp_path / "s" / "report.md").read_text()
    assert "one panel per controllers.variable.a_max" in report
    assert (tmp_path / "s" / "sweep_ratio.png").is_file()


def test_a_study_file_with_an_auto_a_max_sweeps_the_design_for_the_nominal_plant(tmp_path):
    """A study's "auto" is designed once, for its base scenario, and swept beside the other."""
    from varigain import scenario
    from varigain.app import auto_design

    study = tmp_path / "mine.toml"
    study.write_text(
        'scenario = "planar"\ncontrollers = ["variable"]\n'
        'grid = ["plant.friction.coulomb_scale=0,0.2"]\n'
        '[values]\n"controllers.variable.a_max" = [[3.0, 3.0], "auto"]\n'
    )
    out = tmp_path / "s"
    sets = ["--set", "design.max_boxes=4000"]
    assert main(["sweep", "--study", str(study), "--out", str(out), "--workers", "1",
                 *sets]) == 0  # fmt: skip
    df = Store(out).frame()
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    doc, _ = scenario.load_document("planar")
    doc = scenario.apply_overrides(doc, ["design.max_boxes=4000"])
    ((_, (given, designed)),) = auto_design.study_values(
        doc, [("controllers.variable.a_max", [[3.0, 3.0], "auto"])], lambda _: None
    )
    assert given == [3.0, 3.0] and len(designed) == 2
    from varigain.sweep.evaluate import label

    assert set(df["controllers.variable.a_max"]) == {label(given), label(designed)}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenario = "planar"\nsweep = 1\n', "unknown key 'sweep'"),
        ('grid = ["a=1"]\n', "'scenario' must name a scenario"),
        ('scenario = "planar"\ngrid = "a=1"\n', "'grid' must be a list of texts"),
        ('scenario = "planar"\n[values]\n"a.b" = []\n', "must be a non-empty list"),
        ('scenario = "planar"\nset = ["a=1"]\n', "[set] must be a table of scenario keys"),
        (
            'scenario = "planar"\n[set]\n"simulation.horizont" = 1\n',
            "unknown key 'simulation.horizont'",
        ),
    ],
)
def test_a_bad_study_is_exit_2_naming_the_key(tmp_path, capsys, text, message):
    study = tmp_path / "bad.toml"
    study.write_text(text)
    out = tmp_path / "s"
    assert main(["sweep", "--study", str(study), "--out", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_an_unknown_study_names_the_shipped_ones(tmp_path, capsys):
    assert main(["sweep", "--study", "robustnes", "--out", str(tmp_path / "s")]) == 2
    assert "unknown study; expected one of robustness" in capsys.readouterr().err


def test_the_shipped_robustness_study_sets_six_laws_side_by_side():
    """The laws of the paper's side-by-side table, in the same runs: the study adds the
    certified and the clipped laws to the paper scenario and names the TSID peer."""
    from varigain import scenario
    from varigain.sweep import study

    s = study.load("robustness")
    assert s.scenario == "paper" and not s.values
    assert s.controllers == ["constant", "variable", "certified", "drives", "clipped", "tsid"]
    doc, _ = scenario.load_document("paper")
    doc = scenario.apply_overrides(doc, s.set)
    added = doc["controllers"]
    assert added["certified"] == {"gains": "saturating", "kp": [180.0] * 3, "a_max": "auto"}
    assert added["clipped"] == {"gains": "constant", "kp": [180.0] * 3}
    assert doc["plant"]["drives"]["limits"] is True  # what clips the clipped law


def test_a_studys_set_adds_laws_and_the_report_says_where_each_wins(tmp_path):
    """[set] edits the scenario before the sweep (a new controller here), a --grid of a
    study's key replaces the study's values, the manifest keeps the laws' order, and the
    report's "Where each law wins" counts are those of the stored rows."""
    import json

    study = tmp_path / "mine.toml"
    study.write_text(
        'scenario = "planar"\ncontrollers = ["stiff", "constant"]\n'
        'grid = ["plant.friction.coulomb_scale=0:0.5:6", "plant.mismatch.payload=0,0.2"]\n'
        '[set.controllers.stiff]\ngains = "constant"\nkp = [400.0, 400.0]\n'
    )
    out = tmp_path / "s"
    assert main(["sweep", "--study", str(study), "--out", str(out), "--workers", "1", *SHORT,
                 "--grid", "plant.friction.coulomb_scale=0,0.3"]) == 0  # fmt: skip
    df = Store(out).frame()
    assert len(df) == 8 and set(df["status"]) == {"ok"}
    assert sorted(set(df["plant.friction.coulomb_scale"])) == [0.0, 0.3]
    assert json.loads((out / "sweep.json").read_text())["controllers"] == ["stiff", "constant"]
    keys = ["plant.friction.coulomb_scale", "plant.mismatch.payload"]
    err = df.filter(like="steady_rms_error_m_").max(axis=1)
    by = df.assign(err=err).pivot_table(index=keys, columns="controller", values="err")
    stiff_better = int((by["stiff"] < by["constant"]).sum())  # no ties in these runs
    best = by.idxmin(axis=1).value_counts()
    report = (out / "report.md").read_text()
    assert "## Where each law wins" in report and "better than stiff |" in report
    section = report[report.index("## Where each law wins") : report.index("## Points")]
    stiff, constant = (next(line for line in section.splitlines() if line.startswith(f"| {c} |"))
                       .split(" | ") for c in ("stiff", "constant"))  # fmt: skip
    assert stiff[1] == constant[1] == "4"  # every cell ran
    assert stiff[3] == str(best.get("stiff", 0)) and constant[3] == str(best.get("constant", 0))
    assert stiff[5] == "—" and constant[5] == str(4 - stiff_better)  # against the first law


def test_a_peer_that_does_not_apply_is_refused_before_the_sweep_naming_why(tmp_path, capsys):
    """Checked once, from the base scenario: without a saturating controller the TSID peer has
    no k_p to take; the message names the peer and the reason (tsid need not be installed)."""
    from varigain import scenario
    from varigain.sweep.points import peer_reason

    doc, _ = scenario.load_document("planar")
    del doc["controllers"]["variable"]
    assert "takes its k_p from a saturating controller" in peer_reason(doc, "tsid")
    text = scenario.embedded_text("planar")
    mine = tmp_path / "constant_only.toml"
    mine.write_text(text[: text.index("[controllers.variable]")] +
                    text[text.index("[simulation]"):])  # fmt: skip
    out = tmp_path / "s"
    assert main(["sweep", str(mine), "--out", str(out), "--controller", "tsid",
                 "--grid", "plant.friction.coulomb_scale=0,0.1"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--controller tsid: the TSID peer takes its k_p from a saturating controller" in err
    assert not out.exists()


def test_tasks_hold_about_two_seconds_of_work_by_each_points_cost():
    """A peer's point (seconds) gets a task of its own, the compiled points share one; every
    point is in exactly one task, in order."""
    from varigain.sweep.engine import _batches

    todo = list(range(300))
    seconds = [3.0 if i % 50 == 0 else 0.03 for i in todo]
    tasks = list(_batches(todo, seconds, None, 2))  # type: ignore[arg-type]
    assert [p for t in tasks for p in t] == todo
    assert all(len(t) == 1 for t in tasks if t[0] % 50 == 0)
    assert max(sum(seconds[p] for p in t) for t in tasks if len(t) > 1) <= 2.0 + 1e-9
    assert [len(t) for t in _batches(todo, seconds, 7, 2)][:3] == [7, 7, 7]


def test_the_client_does_not_hold_the_results_while_the_points_run(tmp_path):
    """Memory stays flat in the points: over the run phase of 1000 short points, what the
    client's own code allocates grows by less than half of what holding their rows would take
    (a deep copy of rows of the same sweep, measured here).

    Dask's in-process scheduler keeps about 1 kB of bookkeeping per task (its traces are in
    distributed's and dask's modules) and is left out: it is Dask's, not the results.
    (Before, the rows were measured by the growth around a first run_batch call, which is
    dominated by one-time allocations: 350 kB "per row" on one machine, a negative number on
    another, a check that could not fail or failed at random.)"""
    import copy
    import tracemalloc

    from varigain import scenario
    from varigain.sweep import sweep
    from varigain.sweep.evaluate import run_batch
    from varigain.sweep.points import expand

    doc, _ = scenario.load_document("planar")
    doc = scenario.apply_overrides(doc, ["simulation.horizon=0.01", "metrics.steady_start=0.005"])
    grid = ["plant.friction.coulomb_scale=0:0.3:500"]
    sweep(
        doc,
        tmp_path / "warm",
        ["plant.friction.coulomb_scale=0,0.1"],
        workers=1,
        progress=lambda _: None,
    )  # fmt: skip (imports and compiled code loaded)
    dask = [tracemalloc.Filter(False, pattern) for pattern in
            ("*/distributed/*", "*/dask/*", "*/tornado/*", tracemalloc.__file__)]  # fmt: skip
    marks = {}

    def mark(message):
        if "to run" in message or "points run" in message:
            own = tracemalloc.take_snapshot().filter_traces(dask)
            marks["run" if "to run" in message else "done"] = sum(t.size for t in own.traces)

    rows = run_batch(doc, expand(doc, ["plant.friction.coulomb_scale=0:0.3:20"], [], 0, 0,
                                 None))  # fmt: skip
    tracemalloc.start()
    try:
        res = sweep(doc, tmp_path / "s", grid, workers=1, progress=mark)
        before = tracemalloc.get_traced_memory()[0]
        kept = copy.deepcopy(rows)
        per_row = (tracemalloc.get_traced_memory()[0] - before) / len(kept)
    finally:
        tracemalloc.stop()
    assert res.ran == 1000 and per_row > 500, per_row
    grew = marks["done"] - marks["run"]
    assert grew < 0.5 * per_row * res.ran, (grew, per_row)


def test_local_workers_are_capped_by_the_cores_and_the_memory():
    from varigain.sweep.engine import _workers

    said = []
    cores = os.cpu_count() or 1
    assert _workers(None, said.append) <= cores and not said
    assert _workers(10_000, said.append) <= cores
    (line,) = said
    assert line.startswith("--workers 10000: capped at") and "cores" in line


def test_damaged_chunks_are_set_aside_and_their_points_run_again(tmp_path, capsys):
    """A truncated, bit-flipped, empty or foreign chunk is named, moved into quarantine/ and
    its points run again; --report works on the readable rest; a corrupt invalid.json is
    rebuilt."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = tmp_path / "s"
    args = ["sweep", "planar", "--out", str(out), "--grid",
            "plant.friction.coulomb_scale=0,0.1", "--workers", "1", "--batch", "1", *SHORT]  # fmt: skip
    assert main(args) == 0
    whole = Store(out).frame().sort_values("key").reset_index(drop=True)
    chunks = Store(out).chunks()
    assert len(chunks) == 4 and len(whole) == 4
    data = chunks[0].read_bytes()
    chunks[0].write_bytes(data[: len(data) // 2])  # truncated
    data = bytearray(chunks[1].read_bytes())
    data[len(data) // 3] ^= 0x10  # one bit flipped inside a data page
    chunks[1].write_bytes(bytes(data))
    chunks[2].write_bytes(b"")  # empty
    foreign = out / "rows" / "part-foreign.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), foreign)
    garbage = out / "rows" / "part-0123456789abcdef0123456789abcdef.parquet"  # an old name
    garbage.write_bytes(b"PAR1 not a parquet file PAR1")
    (out / "invalid.json").write_text("{not json")
    capsys.readouterr()
    assert main(["sweep", "--report", str(out)]) == 0
    said = capsys.readouterr().out
    for damaged in (*chunks[:3], foreign, garbage):
        assert f"the store's chunk {damaged}" in said, damaged
    assert said.count("does not match the hash in its name") == 2 and "is empty" in said
    assert "not a chunk of" in said and "cannot be read whole" in said
    assert "invalid.json is damaged; it is rebuilt empty" in said
    kept_aside = sorted(p.name for p in (out / "quarantine").iterdir())
    assert kept_aside == sorted(p.name for p in (*chunks[:3], foreign, garbage))
    assert len(Store(out).frame()) == 1  # the readable rest
    assert "1 stored points" in (out / "report.md").read_text()
    assert main(args) == 0
    assert "sweep: 4 points, 1 already stored, 3 to run" in capsys.readouterr().out
    again = Store(out).frame().sort_values("key").reset_index(drop=True)
    assert again[["key", "controller", "steady_rms_error_m_0"]].equals(
        whole[["key", "controller", "steady_rms_error_m_0"]]
    )


def test_a_store_takes_a_lock_so_two_sweeps_do_not_share_it(tmp_path, capsys):
    from varigain.output import files

    out = tmp_path / "s"
    lock = tmp_path / ".s.varigain-lock"
    fd = files.lock(lock)  # another sweep holds it
    try:
        args = ["sweep", "planar", "--out", str(out), "--grid", "plant.friction.coulomb_scale=0"]
        assert main(args) == 2
        assert "another varigain sweep is writing this store" in capsys.readouterr().err
        assert not out.exists()
    finally:
        files.unlock(fd, lock)


def test_disk_full_while_storing_is_exit_2_naming_the_store_and_leaves_no_partial_file(
        tmp_path, monkeypatch):  # fmt: skip
    from varigain.errors import OutputError

    store = Store.open(tmp_path / "s", "test")

    def full(fd, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(OutputError, match=r"No space left on device \(.*rows\)"):
        store.append([{"key": "k", "status": "ok"}])
    assert not list((tmp_path / "s" / "rows").iterdir())


def test_records_that_would_not_fit_on_the_disk_are_refused_up_front(tmp_path, capsys,
                                                                    monkeypatch):  # fmt: skip
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 10**6, 10**6))
    out = tmp_path / "s"
    args = ["sweep", "planar", "--out", str(out), "--grid", "plant.friction.coulomb_scale=0,0.1",
            "--records"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--records: 4 runs keep about" in err and "0.001 GB free" in err and not out.exists()


def _silent_tcp_server():
    """A server on loopback that accepts connections and never speaks."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    held = []

    def accept():
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()

    def close():
        server.close()
        for conn in held:
            conn.close()

    return close, server.getsockname()[1]


def _http_server():
    import http.server
    import threading

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()

    def close():
        server.shutdown()
        server.server_close()

    return close, server.server_address[1]


#: The probe's deadline in the tests below [s]: the code that gives up is the one that gives
#: up at the default deadline, which these tests would otherwise spend 30 s sleeping through.
SHORT_PROBE = 2.0


def test_the_probe_gives_up_within_15_s():
    """The default deadline, with the margin the tests below leave after a short one."""
    from varigain.sweep import engine

    assert engine.PROBE_SECONDS + 5.0 <= 15.0


@pytest.mark.parametrize("kind", ["tcp", "http"])
def test_a_scheduler_address_that_is_no_dask_scheduler_fails_within_15_s(tmp_path, capsys, kind,
                                                                         monkeypatch):  # fmt: skip
    from varigain.sweep import engine

    monkeypatch.setattr(engine, "PROBE_SECONDS", SHORT_PROBE)
    close, port = _silent_tcp_server() if kind == "tcp" else _http_server()
    out = tmp_path / "s"
    start = time.monotonic()
    try:
        args = ["sweep", "planar", "--out", str(out), "--grid", "plant.friction.coulomb_scale=0",
                "--scheduler", f"tcp://127.0.0.1:{port}"]  # fmt: skip
        assert main(args) == 2
    finally:
        close()
    assert time.monotonic() - start <= SHORT_PROBE + 5.0
    err = capsys.readouterr().err
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answers there" in err
    assert "Traceback" not in err and not out.exists()


def test_a_scheduler_with_no_workers_is_exit_2_saying_so(tmp_path, capsys, monkeypatch):
    from distributed import LocalCluster

    from varigain.sweep import engine

    monkeypatch.setattr(engine, "PROBE_SECONDS", SHORT_PROBE)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0",
                      silence_logs=50) as cluster:  # fmt: skip
        out = tmp_path / "s"
        args = ["sweep", "planar", "--out", str(out), "--grid", "plant.friction.coulomb_scale=0",
                "--scheduler", cluster.scheduler_address]  # fmt: skip
        assert main(args) == 2
    err = capsys.readouterr().err
    assert "the Dask scheduler there has no workers (none joined within 2 s)" in err
    assert not out.exists()


@functools.cache
def _interpreter_startup() -> float:
    """Seconds this Python takes to start and run nothing (site and its .pth files included)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


@pytest.mark.parametrize("delay", [0.3, 1.0, 2.0, 6.0])
def test_ctrl_c_at_any_stage_of_a_sweep_prints_one_line_and_no_dask_traceback(tmp_path, delay):
    """Interrupted while importing, while the cluster starts, while points run: exit 130 and
    one line on standard error (with the points kept, once some are), never a traceback.

    The delays count from the interpreter's own start: an interrupt while Python still reads
    its site packages (a loaded machine takes seconds) is Python's, before any of varigain."""
    delay += _interpreter_startup()
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "varigain.app.entry", "sweep", "planar", "--out", str(out), "--grid",
           "plant.friction.coulomb_scale=0:0.3:400", "--workers", "1", "--batch", "1", "--set",
           "simulation.horizon=5.0"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(("varigain: interrupted;", "varigain: stopped by SIGINT;"))
