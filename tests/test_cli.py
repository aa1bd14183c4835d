"""The command line: the paper job, outputs, exit codes and messages."""

import json
import os
import subprocess
import sys

import pytest

from varigain.app.cli import main

FAST = ["--set", "sweep.coulomb_scales=[0.0, 0.03]", "--no-checks"]


def test_paper_writes_the_results_folder(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), *FAST]) == 0
    printed = capsys.readouterr().out
    assert f"results in {out}" in printed and "simulating variable" in printed
    names = {p.name for p in out.iterdir()}
    for f in ("report.md", "metrics.json", "constant.npz", "variable.npz", "errors_variable.png",
              "errors_constant.png", "voltages_constant.png", "voltages_variable.png",
              "kp_variable.png", "currents_constant.png", "path_xy.png", "contact_force.png",
              "coulomb_sweep.png", "room_drives.png", "kp_drives.png"):  # fmt: skip
        assert f in names
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "paper" and set(m["controllers"]) == {"constant", "variable", "drives"}
    keys = {"steady_rms_error_m", "steady_max_error_m", "iae_m_s", "ise_m2_s", "itae_m_s2",
            "peak_voltage_V", "peak_current_A", "saturated_fraction", "settling_time_s",
            "contact_force_mean_N", "simulation_wall_s", "real_time_factor"}  # fmt: skip
    assert keys <= set(m["controllers"]["variable"])
    assert len(m["controllers"]["variable"]["steady_rms_error_m"]) == 3
    report = (out / "report.md").read_text()
    assert "sweep.coulomb_scales=[0.0, 0.03]" in report  # the override is stated
    assert "| `plant.friction.coulomb_scale` | `0.03` |" in report
    drives = m["controllers"]["drives"]["drives_law"]
    assert max(drives["commanded_current_utilisation"]) <= drives["utilisation"]
    side = report.split("## The laws side by side")[1].split("\n## ")[0]
    for law in ("| constant |", "| variable |", "| drives |"):
        assert law in side  # the laws side by side
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_existing_folder_is_not_overwritten_without_force(tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    assert main(["paper", "--out", str(out), *FAST]) == 2
    assert (
        "exists; choose another --out or pass --force (which replaces only a results folder varigain wrote)"
        in capsys.readouterr().err
    )
    assert (out / "mine.txt").read_text() == "keep me"


def test_unknown_set_key_suggests_the_nearest(tmp_path, capsys):
    code = main(
        ["paper", "--out", str(tmp_path / "x"), "--set", "plant.friction.coulomb_scal=0.1"]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert (
        "unknown key 'plant.friction.coulomb_scal'; did you mean 'plant.friction.coulomb_scale'?"
        in err
    )
    assert "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_failed_simulation_exits_3_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "fail"
    code = main(["paper", "--out", str(out), "--set", "plant.friction.coulomb_scale=1.0",
                 "--controller", "variable", *FAST])  # fmt: skip
    assert code == 3
    assert "a joint left its limits" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_models_lists_the_robots(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "puma560" in out and "planar2" in out


@pytest.mark.parametrize(
    "argv,message",
    [
        (
            ["paper", "--set", "simulation.horizon=-1"],
            "simulation.horizon: expected a finite number > 0",
        ),
        (
            ["paper", "--set", "controllers.variable.shape=sigmoid"],
            "controllers.variable.shape: expected one of 'tanh'",
        ),
        (
            ["paper", "--controller", "pid"],
            "--controller 'pid' is not in the scenario; expected one of: constant, variable",
        ),
        (
            ["paper", "--set", "controllers.variable.a_max=[0.1, 10, 10]"],
            "has no positive root on axis x",
        ),
        (
            ["run", "nosuch"],
            "unknown scenario 'nosuch'; expected an embedded scenario (fivebar, maglev, panda, paper, planar, polish, puma6, spacecraft, ur5) or a file path ending in .toml or containing /",
        ),
    ],
)
def test_bad_input_exits_2_with_a_message(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_the_planar_scenario_runs_another_robot_end_to_end(tmp_path, capsys):
    """A scenario is data: the two-link arm with the same controller, plant and report."""
    out = tmp_path / "planar"
    assert (
        main(
            ["run", "planar", "--out", str(out), "--no-checks", "--set", "sweep.coulomb_scales=[]"]
        )
        == 0
    )
    m = json.loads((out / "metrics.json").read_text())
    var, const = m["controllers"]["variable"], m["controllers"]["constant"]
    assert len(var["steady_rms_error_m"]) == 2 and len(var["peak_voltage_V"]) == 2
    assert var["saturated_fraction"] == 0.0
    assert all(
        v < c for v, c in zip(var["steady_rms_error_m"], const["steady_rms_error_m"], strict=True)
    )
    report = (out / "report.md").read_text()
    assert "Errors per axis (x, y); voltages and currents per joint (1, 2)." in report
    assert "coulomb_sweep.png" not in {p.name for p in out.iterdir()}  # empty sweep: none drawn
    assert "## The paper's claims, with verdicts" in report  # every scenario's report has them
    assert "Claim 2a, variable: the variable-gain PD never saturates." in report


#: Every documented kind of bad input, each as the command a user would type, with what the
#: message must say. All of them exit 2 (EXIT_INPUT), never 1 (an internal error).
BAD_INPUT = [
    (["run", "nosuch"], "unknown scenario 'nosuch'"),
    (["run", "planar", "--set"], "usage: varigain run"),
    (["run", "planar", "--set", "a"], "--set expects KEY=VALUE; got 'a'"),
    (["run", "planar", "--set", "robot.model=nope"], "robot.model: expected one of"),
    (["run", "planar", "--set", "simulation.horizon=-1"], "simulation.horizon: expected"),
    (["run", "planar", "--set", "nosuch.key=1"], "unknown key 'nosuch'"),
    (["run", "planar", "--set", "plant.friction.coulomb_scale=abc"], "coulomb_scale: expected"),
    (["run", "planar", "--set", "controllers.variable.a_max=[1,2,3]"], "a_max: expected a list"),
    (["run", "planar", "--controller", "nosuch"], "--controller 'nosuch' is not in the"),
    (["run", "planar", "--out", ""], "--out: expected a folder path; got an empty string"),
    (["run", "NOWHERE/nope.toml"], "does not exist; expected a TOML file"),
    (["run", "TMP/"], "is a folder; expected a TOML file"),
    (
        [
            "run",
            "planar",
            "--set",
            "robot.urdf='TMP'",
            "--set",
            "robot.tip='tool'",
            "--set",
            "robot.model=planar2",
        ],
        "give model (a registered robot) or urdf, not both",
    ),
    (["paper", "--set", "simulation.control_period=0"], "simulation.control_period: expected"),
    (["design", "planar", "--controller", "nosuch"], "needs a controller with saturating gains"),
    (
        "design paper --controller drives --set simulation.horizon=2 --set "
        "metrics.steady_start=1".split(),
        "has no certified floor over the region of its run",
    ),
    (["scenario", "show", "nosuch"], "unknown scenario 'nosuch'"),
    (["scenario", "check", "NOWHERE/x.toml"], "does not exist"),
    (["sweep", "planar", "--grid", "x"], "--grid expects KEY=SPEC; got 'x'"),
    (["sweep", "planar", "--grid", "a.b=0:1:1e300"], "more than --max-points"),
    (["sweep", "planar", "--grid", "a.b=0,1", "--workers", "0"], "--workers must be"),
    (["sweep", "planar", "--grid", "a.b=0,1", "--seed", "-1"], "--seed must be"),
    (["sweep", "--report", "TMP"], "not a varigain sweep store"),
    (["sweep", "--study", "nosuch"], "--study nosuch: unknown study"),
    (["models", "extra"], "unrecognized arguments: extra"),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_every_documented_bad_input_exits_2_never_1(tmp_path, capsys, args, message):
    args = [a.replace("TMP", str(tmp_path)).replace("NOWHERE", str(tmp_path / "nowhere"))
            for a in args]  # fmt: skip
    before = sorted(tmp_path.iterdir())
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and "internal error" not in err and "Traceback" not in err, err
    assert sorted(tmp_path.iterdir()) == before  # nothing written


def test_an_interrupt_swallowed_in_a_finaliser_is_delivered_again(monkeypatch):
    """Python ignores an exception raised in a gc callback or a finaliser (Dask has one): the
    command's unraisable hook has the stop signal delivered again, once the callback is over,
    instead of printing it; here the second delivery raises the interrupt in this test."""
    import gc
    import signal
    import time
    import types

    from varigain.app import cli

    passed_on: list = []

    def swallowed(phase: str, _info: dict) -> None:
        if phase == "start" and not fired:
            fired.append(1)
            cli._RECEIVED.append(signal.SIGINT)
            raise KeyboardInterrupt  # what Python swallows: printed, and the run goes on

    fired: list = []
    monkeypatch.setattr(cli, "_DONE", False)  # a command running, as when the hook is in place
    hook, handler = sys.unraisablehook, signal.getsignal(signal.SIGINT)
    sys.unraisablehook = cli._unraisable(passed_on.append)
    signal.signal(signal.SIGINT, cli._interrupt)
    gc.callbacks.append(swallowed)
    try:
        with pytest.raises(KeyboardInterrupt):
            gc.collect()
            for _ in range(500):  # at most 5 s for the second delivery
                time.sleep(0.01)
    finally:
        gc.callbacks.remove(swallowed)
        sys.unraisablehook = hook
        signal.signal(signal.SIGINT, handler)
        cli._RECEIVED.clear()
    assert fired and passed_on == []
    other = types.SimpleNamespace(exc_value=ValueError("a finaliser's own error"))
    cli._unraisable(passed_on.append)(other)
    assert passed_on == [other]


def test_an_interrupt_a_library_swallows_is_still_an_interrupt(monkeypatch, capsys):
    """A library that catches the KeyboardInterrupt (a bare except) lets the command run on;
    once it has ended, the command still says it was interrupted and exits 130."""
    import signal

    from varigain.app import cli

    def swallowing(_args):
        try:
            signal.raise_signal(signal.SIGINT)  # through the command's own handler
        except KeyboardInterrupt:
            pass  # what such a library does
        return 0

    monkeypatch.setattr(cli, "_models", swallowing)
    assert main(["models"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("varigain: interrupted;"), err


def test_the_entry_point_exits_130_when_an_import_swallowed_the_interrupt(monkeypatch, capsys):
    """An interrupt while the command's libraries load, swallowed by one of them: the entry
    point still exits 130 with its one line, before running the command."""
    import signal

    from varigain.app import entry

    handler = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(entry, "_SEEN", [signal.SIGINT])
    try:
        assert entry.main() == 130
    finally:
        signal.signal(signal.SIGINT, handler)
    assert capsys.readouterr().err.strip() == "varigain: interrupted; no results were written"


def test_profile_times_each_line_and_ends_with_where_the_time_went(tmp_path, capsys):
    """--profile: every progress line after the seconds since the start, in order, then the
    wall time, the CPU of this process and of its children, and numba's compiles; the
    results are the same folder."""
    import re

    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), *FAST, "--profile"]) == 0
    lines = capsys.readouterr().out.splitlines()
    account = next(i for i, line in enumerate(lines) if line.startswith("profile: "))
    stamps = [re.match(r"^ *(\d+\.\d) s  ", line) for line in lines[:account]]
    assert stamps and all(stamps), lines[:account]
    times = [float(s.group(1)) for s in stamps]
    assert times == sorted(times)
    assert f"results in {out}" in lines[account - 1]
    wall = float(re.match(r"profile: (\d+\.\d) s wall; CPU \d+\.\d s in this process and "
                          r"\d+\.\d s in the processes it forked, \d\.\d\d of \d+ cores",
                          lines[account]).group(1))  # fmt: skip
    assert wall >= times[-1]
    assert re.match(r"  numba compiled \d+ kernel\(s\) in this process in \d+\.\d s",
                    lines[account + 1])  # fmt: skip
    assert (out / "report.md").is_file() and (out / "metrics.json").is_file()


def test_the_profile_names_what_numba_compiled_and_the_wait_for_a_compile_elsewhere():
    """The account counts a compile in this process, by name and seconds (not a load from
    numba's cache), and the time a loop form compiled ahead was waited for."""
    import time

    from numba import njit

    from varigain.app.profiling import Profile
    from varigain.sim import forms

    profile = Profile()

    @njit
    def fresh(x):
        return 2.0 * x

    assert fresh(1.0) == 2.0
    forms.compiled_elsewhere(lambda: time.sleep(0.3))
    forms.wait_elsewhere()
    lines = profile.account()
    assert lines[1].startswith("  numba compiled 1 kernel(s) in this process in ")
    assert lines[2].endswith("test_cli.test_the_profile_names_what_numba_compiled_and_the_wait_"
                             "for_a_compile_elsewhere.<locals>.fresh")  # fmt: skip
    waited = [line for line in lines if line.startswith("  waited ")]
    assert waited and float(waited[0].split()[1]) >= 0.3
    fresh(3.0)  # after the account: no longer counted, nothing raised


def test_a_failed_command_with_profile_is_exit_2_with_its_message_and_no_account(capsys):
    """Bad input under --profile: the usual message and exit code, no account of a run that
    did not happen, and numba's compile events no longer counted for it."""
    from numba.core import event

    before = len(event._registered["numba:compile"])
    code = main(["paper", "--set", "plant.friction.coulomb_scale=abc", "--profile"])
    captured = capsys.readouterr()
    assert code == 2
    assert "plant.friction.coulomb_scale: expected a finite number" in captured.err
    assert "profile:" not in captured.out
    assert len(event._registered["numba:compile"]) == before


@pytest.mark.parametrize(("given", "seen"), [(None, "1"), ("3", "3")])
def test_the_command_runs_one_blas_thread_unless_the_user_asks_for_more(given, seen):
    """OpenBLAS's idle threads spun through 15 % of a warm `varigain paper` (entry.ONE_THREAD):
    the command sets each BLAS's thread count to one before NumPy loads, unless it is set."""
    from varigain.app import entry

    env = {k: v for k, v in os.environ.items() if k not in entry.ONE_THREAD}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    probe = ("import os, sys; from varigain.app import entry; sys.argv = ['varigain', "
             "'scenario', 'show', 'paper']; entry.main(); import numpy; "
             "print(*(os.environ[k] for k in entry.ONE_THREAD))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    assert out[-3:] == [seen, "1", "1"]


@pytest.mark.parametrize(
    ("argv", "code", "thread"),
    [("models", 0, False), ("run nosuch", 2, False), ("models", 0, True)],
)
def test_the_console_script_ends_as_a_normal_exit_would(argv, code, thread):
    """entry.command skips the interpreter's teardown (os._exit) but keeps what a normal exit
    does: the exit code, the exit handlers (they run after the command's output), the flushed
    streams, and a thread still running when the command returns finishes first."""
    probe = ("import atexit, sys, threading, time; from varigain.app import entry; "
             "atexit.register(lambda: print('handler ran')); "
             "late = threading.Thread(target=lambda: (time.sleep(0.3), print('thread done'))); "
             f"run = entry.main; entry.main = lambda: (run(), {thread} and late.start())[0]; "
             f"sys.argv = ['varigain', *{argv.split()!r}]; entry.command(); print('not reached')")  # fmt: skip
    buffered = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, env=buffered)  # fmt: skip
    assert done.returncode == code, done.stderr
    lines = done.stdout.splitlines()
    assert lines[-1] == "handler ran" and "not reached" not in lines, lines
    assert ("thread done" in lines) == thread, lines
    if code == 0:
        assert lines[0].split()[:2] == ["name", "dof"] and "panda" in done.stdout, lines
    else:
        assert "Traceback" not in done.stderr and "nosuch" in done.stderr, done.stderr
