"""Nothing a user owns is ever lost: what --force replaces and refuses, claims, signals, JSON.

The dangerous cases make their own victim folders inside a temporary folder and assert that
the victims survive, byte for byte.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from varigain.app import runner
from varigain.app.cli import main
from varigain.errors import ConfigError, OutputError
from varigain.output import folders

FAST = ["--no-checks", "--set", "sweep.coulomb_scales=[]", "--set", "simulation.horizon=0.2",
        "--set", "metrics.steady_start=0"]  # fmt: skip


def victim(folder: Path) -> dict[str, str]:
    """A folder of the user's own: one file and a subfolder with another."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "thesis.tex").write_text("precious")
    (folder / "data").mkdir(exist_ok=True)
    (folder / "data" / "raw.csv").write_text("1,2,3")
    return snapshot(folder)


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): p.read_text() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A results folder `varigain paper` wrote: the tests that start from one copy it."""
    out = tmp_path_factory.mktemp("written") / "r"
    assert main(["paper", "--out", str(out), *FAST]) == 0
    return out


def copy_of(written: Path, out: Path) -> Path:
    """``written`` copied to ``out``: the same files, the same manifest."""
    shutil.copytree(written, out, symlinks=True)
    return out


def strict_load(path: Path):
    def refuse(name):
        raise ValueError(f"{path.name} has a bare {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


# -- what --force refuses --------------------------------------------------------------------
def test_force_refuses_a_folder_varigain_did_not_write(tmp_path, capsys):
    target = tmp_path / "mine"
    before = victim(target)
    assert main(["paper", "--out", str(target), "--force", *FAST]) == 2
    err = capsys.readouterr().err
    assert f"--force: refusing to replace {target}: it is not a varigain results folder" in err
    assert "simulating" not in capsys.readouterr().out  # refused before any simulation
    assert snapshot(target) == before


def test_force_refuses_a_results_folder_holding_a_foreign_file(tmp_path, capsys, written):
    out = copy_of(written, tmp_path / "r")
    (out / "notes.txt").write_text("my notes")
    assert main(["paper", "--out", str(out), "--force", *FAST]) == 2
    assert "it holds files varigain did not write (notes.txt)" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "my notes"


def test_force_refuses_a_forged_manifest_beside_foreign_files(tmp_path, capsys):
    target = tmp_path / "mine"
    before = victim(target)
    (target / folders.MANIFEST).write_text(json.dumps({"varigain": "0", "files": []}))
    assert main(["paper", "--out", str(target), "--force", *FAST]) == 2
    assert "it holds files varigain did not write (data, thesis.tex)" in capsys.readouterr().err
    assert {k: v for k, v in snapshot(target).items() if k != folders.MANIFEST} == before


def test_force_refuses_a_symbolic_link_and_keeps_its_target(tmp_path, capsys):
    target = tmp_path / "mine"
    before = victim(target)
    link = tmp_path / "link"
    link.symlink_to(target)
    assert main(["paper", "--out", str(link), "--force", *FAST]) == 2
    assert f"--force: {link} is a symbolic link; varigain does not replace links" in (
        capsys.readouterr().err
    )
    assert link.is_symlink() and snapshot(target) == before


@pytest.mark.parametrize("where", ["cwd", "ancestor", "home"])
def test_force_refuses_the_current_folder_its_ancestors_and_home(where, tmp_path, monkeypatch,
                                                                 capsys):  # fmt: skip
    target = tmp_path / "place"
    before = victim(target)
    # even a folder that carries a valid manifest listing everything in it
    (target / folders.MANIFEST).write_text(
        json.dumps({"varigain": "0", "files": ["thesis.tex", "data"]})
    )
    if where == "cwd":
        monkeypatch.chdir(target)
        why = "it is the current folder"
    elif where == "ancestor":
        monkeypatch.chdir(target / "data")
        why = "it holds the current folder"
    else:
        monkeypatch.setenv("HOME", str(target))
        why = "it is the home folder"
    assert main(["paper", "--out", str(target), "--force", *FAST]) == 2
    assert f"--force: refusing to replace {target}: {why}" in capsys.readouterr().err
    assert {k: v for k, v in snapshot(target).items() if k != folders.MANIFEST} == before


def test_force_refuses_the_root_and_a_mount_point():
    with pytest.raises(OutputError, match="it is the root of the file system"):
        folders.check_replaceable(Path("/"))
    mounts = [p for p in ("/proc", "/sys", "/dev", "/dev/shm") if os.path.ismount(p)]
    if not mounts:
        pytest.skip("no mount point to try on this machine")
    with pytest.raises(OutputError, match="it is a mount point"):
        folders.check_replaceable(Path(mounts[0]))


def test_force_replaces_its_own_folder_and_nothing_beside_it(tmp_path, written):
    out = copy_of(written, tmp_path / "r")
    neighbour = victim(tmp_path / "neighbour")
    first = strict_load(out / folders.MANIFEST)
    assert set(first["files"]) == {p.name for p in out.iterdir()} - {folders.MANIFEST}
    assert main(["paper", "--out", str(out), "--force", *FAST]) == 0
    assert (out / "report.md").is_file()
    assert snapshot(tmp_path / "neighbour") == neighbour
    assert sorted(p.name for p in tmp_path.iterdir()) == ["neighbour", "r"]  # no leftovers


# -- claims ----------------------------------------------------------------------------------
def test_a_second_run_on_the_same_out_is_refused_while_the_first_holds_it(tmp_path, capsys):
    out = tmp_path / "r"
    with folders.claim(out):
        assert main(["paper", "--out", str(out), *FAST]) == 2
        assert f"{out} is being written by another varigain run" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())  # the claim left nothing


def test_a_folder_created_during_the_run_is_never_replaced(tmp_path):
    out = tmp_path / "r"
    with folders.claim(out) as c:
        (c.tmp / "report.md").write_text("new results")
        before = victim(out)  # the user makes the folder while the run works
        final = c.commit({"varigain": "test"})
    assert snapshot(out) == before
    assert final != out and (final / "report.md").read_text() == "new results"
    assert f"{out} appeared during the run, so it was left alone" in c.note and c.elsewhere


def test_a_folder_changed_during_a_forced_run_is_never_replaced(tmp_path, written):
    out = copy_of(written, tmp_path / "r")
    with folders.claim(out, force=True) as c:
        (c.tmp / "report.md").write_text("new")
        (out / "notes.txt").write_text("written meanwhile")
        final = c.commit({"varigain": "test"})
    assert (out / "notes.txt").read_text() == "written meanwhile"
    assert final != out and "changed during the run" in c.note


def test_a_stale_lock_of_a_killed_run_does_not_block(tmp_path):
    out = tmp_path / "r"
    (tmp_path / ".r.varigain-lock").write_text("12345\n")  # left by a run killed outright
    with folders.claim(out) as c:
        (c.tmp / "a.txt").write_text("x")
        assert c.commit({"varigain": "test"}) == out
    assert not (tmp_path / ".r.varigain-lock").exists()


def test_the_output_location_is_checked_before_any_simulation(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    assert main(["paper", "--out", str(tmp_path / "afile" / "sub"), *FAST]) == 2
    assert f"{tmp_path / 'afile'} is a file, not a folder" in capsys.readouterr().err
    long = tmp_path / ("n" * 250)
    assert main(["paper", "--out", str(long), *FAST]) == 2
    captured = capsys.readouterr()
    assert "a name in it is too long for the file system" in captured.err
    assert "simulating" not in captured.out
    assert main(["paper", "--out", "", *FAST]) == 2
    assert "--out: expected a folder path; got an empty string" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_an_os_error_while_writing_is_exit_2_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    def full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("varigain.sim.result.Result.save", full)
    out = tmp_path / "r"
    assert main(["paper", "--out", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert f"cannot write the results to {out}: No space left on device" in err
    assert "internal error" not in err and not list(tmp_path.iterdir())


def test_not_enough_disk_space_is_refused_before_the_run(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "disk_bytes", lambda exp, csv=False: 10**18)
    with pytest.raises(OutputError, match="not enough free disk space for the results"):
        main(["--debug", "paper", "--out", str(tmp_path / "r"), *FAST])
    assert not list(tmp_path.iterdir())


def test_the_results_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        assert main(["paper", "--out", str(tmp_path / "r"), *FAST]) == 0
    finally:
        os.umask(old)
    assert (tmp_path / "r").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "r" / "report.md").stat().st_mode & 0o777 == 0o640


# -- what the files say -----------------------------------------------------------------------
def test_every_json_file_is_strict_and_a_failed_point_says_why(tmp_path):
    out = tmp_path / "r"
    # at coulomb_scale 1 the variable-gain run drives the waist into its limit (a finding)
    argv = [
        "paper",
        "--out",
        str(out),
        "--set",
        "sweep.coulomb_scales=[0.03, 1.0]",
        "--set",
        "simulation.horizon=2",
        "--set",
        "metrics.steady_start=1",
        "--no-checks",
    ]
    assert main(argv) == 0  # fmt: skip
    for path in out.glob("*.json"):
        strict_load(path)
    row = strict_load(out / "checks.json")["sweep"]["controllers"]["variable"]
    assert row["steady_rms_error_m"][1] == [None, None, None]
    assert "a joint left its limits" in row["failed"][1]


def test_a_failing_check_keeps_the_main_results(tmp_path, monkeypatch, capsys):
    def broken(exp, progress):
        raise RuntimeError("the check broke")

    monkeypatch.setattr("varigain.app.checks.exact_model_check", broken)
    out = tmp_path / "r"
    argv = ["paper", "--out", str(out), "--set", "sweep.coulomb_scales=[]",
            "--set", "simulation.horizon=0.2", "--set", "metrics.steady_start=0"]  # fmt: skip
    assert main(argv) == 4
    assert "these checks could not be completed: exact-model" in capsys.readouterr().err
    assert (out / "constant.npz").is_file() and (out / "variable.npz").is_file()
    report = (out / "report.md").read_text()
    assert "- exact-model: RuntimeError: the check broke" in report
    assert strict_load(out / "checks.json")["failed_checks"] == {
        "exact-model": "RuntimeError: the check broke"
    }


# -- names and inputs --------------------------------------------------------------------------
def test_a_folder_called_paper_does_not_shadow_the_embedded_scenario(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    victim(tmp_path / "paper")
    assert main(["paper", "--out", "r", *FAST]) == 0
    assert "Scenario: the embedded scenario 'paper'." in (tmp_path / "r" / "report.md").read_text()
    assert main(["run", "paper", "--out", "r2", *FAST]) == 0


def test_a_scenario_file_is_named_in_the_report_and_min_jerk_works_from_a_file(tmp_path, capsys):
    assert main(["scenario", "show", "paper"]) == 0
    text = capsys.readouterr().out
    start = text.index("[trajectory]")
    end = text.index("[environment]")
    text = text[:start] + (
        '[trajectory]\nkind = "min_jerk"\nstart = [0.3, 0.2, 0.56]\ngoal = [0.32, 0.18, 0.56]\n'
        "duration = 1.0\nt0 = 0.2\n\n"
    ) + text[end:]  # fmt: skip
    path = tmp_path / "move.toml"
    path.write_text(text)
    assert main(["scenario", "check", str(path)]) == 0
    assert f"the file {path}: valid" in capsys.readouterr().out
    out = tmp_path / "r"
    assert main(["run", str(path), "--out", str(out), *FAST]) == 0
    assert f"Scenario: the file {path}." in (out / "report.md").read_text()


# -- signals and a closed standard output (the real command in a subprocess) --------------------
def _command(*args):
    return [sys.executable, "-c", "import sys; from varigain.app.cli import main; "
            "sys.exit(main(sys.argv[1:]))", *args]  # fmt: skip


@pytest.mark.parametrize("sig,stage", [(signal.SIGTERM, "simulating"), (signal.SIGHUP, "sweep"),
                                       (signal.SIGINT, "writing figures")])  # fmt: skip
def test_a_stop_signal_removes_everything_and_says_one_line(sig, stage, tmp_path):
    out = tmp_path / "r"
    argv = ["paper", "--out", str(out), "--set", "simulation.horizon=10",
            "--set", "sweep.coulomb_scales=[0, 0.01, 0.02, 0.03]", "--no-checks"]  # fmt: skip
    proc = subprocess.Popen(_command(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip
    assert proc.stdout is not None
    for line in proc.stdout:
        if stage in line:
            break
    os.killpg(proc.pid, sig)  # the whole group, as a terminal or a job manager does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    assert (
        err.strip().splitlines()[-1].startswith(("varigain: stopped by", "varigain: interrupted"))
    )
    assert not list(tmp_path.iterdir())  # no results folder, no temporary, no lock


def test_a_closed_standard_output_does_not_abort_the_run(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.Popen(_command("paper", "--out", str(out), *FAST), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()  # as `varigain paper | head -1` does
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    manifest = strict_load(out / folders.MANIFEST)
    assert {"report.md", "metrics.json", "constant.npz"} <= set(manifest["files"])


# -- memory: bounded and said up front ---------------------------------------------------------
def test_a_run_over_the_memory_budget_is_refused_with_the_estimate(tmp_path, capsys):
    argv = ["paper", "--out", str(tmp_path / "r"), "--set", "simulation.max_memory_gb=0.3"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    from varigain import scenario
    from varigain.sim.simulate import record_bytes

    doc = scenario.load_document("paper")[0]
    exp = scenario.build(doc, only=["constant"])  # the others' a_max needs a design first
    main_runs = len(doc["controllers"]) * record_bytes(exp.settings.steps + 1, 3, 3) / 1e9
    assert (
        "the run needs about " in err
        and f"GB of memory (main runs {main_runs:.3g} GB, checks in flight" in err
    ), err
    assert "more than the budget of 0.3 GB (simulation.max_memory_gb)" in err
    assert not list(tmp_path.iterdir())


def test_the_estimate_counts_the_processes_the_python_checks_run_in():
    """Where TSID's peer and the design check run in processes of their own, each adds its
    private memory (measured 73-104 MB; runner.APART_MEMORY), and the refusal names it."""
    from varigain import scenario

    exp = scenario.build(scenario.load_document("paper")[0], only=["constant"])
    alone = runner.peak_memory(exp, design=True, apart=False)
    apart = runner.peak_memory(exp, design=True, apart=True)
    assert apart["total"] - alone["total"] == apart["checks_apart"] == 2 * runner.APART_MEMORY
    assert runner.peak_memory(exp, apart=True)["checks_apart"] == runner.APART_MEMORY
    assert runner.peak_memory(exp, with_checks=False, apart=True)["checks_apart"] == 0
    assert 70e6 < runner.APART_MEMORY < 400e6  # above what was measured, not a blanket
    small = replace(exp, settings=replace(exp.settings, max_memory_gb=0.3))
    with pytest.raises(ConfigError, match=r"checks in processes of their own [0-9.]+ GB"):
        runner.check_memory(small, design=True)


def test_the_memory_estimate_bounds_the_measured_peak(tmp_path):
    """Peak resident memory of a real 40 s paper run, sweep and checks, against the estimate."""
    from varigain import scenario

    sets = ["simulation.horizon=40", "sweep.coulomb_scales=[0, 0.03, 0.1, 0.5]"]
    doc = scenario.apply_overrides(scenario.load_document("paper")[0], sets)
    # the probe measures the largest process (RUSAGE_CHILDREN), so the estimate of one: the
    # processes the Python checks run in are each bounded as test_the_estimate_counts_... says
    estimate = runner.peak_memory(scenario.build(doc), apart=False)["total"]
    argv = ["paper", "--out", str(tmp_path / "r")] + [a for s in sets for a in ("--set", s)]
    probe = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
             "stdout=subprocess.DEVNULL); "
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)")  # fmt: skip
    peak = int(subprocess.run([sys.executable, "-c", probe, *_command(*argv)], check=True,
                              capture_output=True, text=True).stdout)  # fmt: skip
    assert peak <= estimate, (peak, estimate)
    assert peak >= 0.5 * estimate, (peak, estimate)  # an estimate, not a blanket bound


def test_the_command_says_where_the_results_went_when_the_folder_appeared(tmp_path, monkeypatch,
                                                                          capsys):  # fmt: skip
    out = tmp_path / "r"
    real_draw = runner.figures.draw

    def draw_while_the_user_makes_the_folder(exp, results, sweep, folder, *rest):
        victim(out)
        return real_draw(exp, results, sweep, folder, *rest)

    monkeypatch.setattr(runner.figures, "draw", draw_while_the_user_makes_the_folder)
    assert main(["paper", "--out", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert f"{out} appeared during the run, so it was left alone: the results are in" in err
    assert snapshot(out) == {"thesis.tex": "precious", "data/raw.csv": "1,2,3"}
    moved = [p for p in tmp_path.iterdir() if p.name.startswith("r-")]
    assert len(moved) == 1 and (moved[0] / "report.md").is_file()


def test_the_manifest_and_report_give_the_command_that_ran_with_every_flag(tmp_path):
    out = tmp_path / "my results"
    args = ["run", "planar", "--out", str(out), "--no-checks", "--csv", "--set",
            "simulation.horizon=0.2", "--set", "metrics.steady_start=0"]  # fmt: skip
    assert main(args) == 0
    import shlex

    ran = "varigain " + shlex.join(args)
    assert json.loads((out / folders.MANIFEST).read_text())["command"] == ran
    assert ran in (out / "report.md").read_text()


def test_a_horizon_too_short_for_a_claim_says_not_enough_samples(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "planar", "--out", str(out), "--no-checks", "--set",
                 "simulation.horizon=0.2", "--set", "metrics.steady_start=0.1"]) == 0  # fmt: skip
    report = (out / "report.md").read_text()
    assert "Claim 1a" in report and "Claim 3" in report
    assert "Verdict: **not enough samples** (a quarter of the steady window holds 25;" in report
    assert "Verdict: **not enough samples** (the last 10 % of the run holds 20;" in report
