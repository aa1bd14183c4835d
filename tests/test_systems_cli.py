"""``varigain run`` on systems beyond arms: the shipped scenarios, a user's model file, bad input.

The claims' verdicts are computed from the runs (varigain.app.system_run); here the report must
carry a verdict on every claim, and bad input must exit 2 with a message and nothing written.
"""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import pytest

from varigain.app.cli import main

VERDICT = re.compile(r"\*\*(holds|does not hold|not tested here|not judged)\*\*")


def _claims(report: str) -> list[str]:
    section = report.split("## Claims, with verdicts")[1].split("## Figures")[0]
    return [line for line in section.splitlines() if re.match(r"\d+\. ", line)]


@pytest.mark.parametrize("name", ["maglev", "spacecraft", "fivebar"])
def test_a_shipped_system_writes_a_report_whose_claims_carry_verdicts(name, tmp_path):
    out = tmp_path / name
    assert main(["run", name, "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    claims = _claims(report)
    assert len(claims) >= 4 and all(VERDICT.search(c) for c in claims), claims
    assert "integrates the model as written" in claims[0] and "**holds**" in claims[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["controllers"]) >= {"pd", "tanh"}
    tanh = metrics["controllers"]["tanh"]
    assert all(p <= b * (1 + 1e-9) for p, b in zip(tanh["peak_feedback_accel"],
                                                   tanh["feedback_bound"], strict=True))  # fmt: skip
    assert tanh["saturated_fraction"] == 0.0 < metrics["controllers"]["pd"]["saturated_fraction"]
    for figure in ("output.png", "error.png", "inputs.png"):
        assert (out / figure).stat().st_size > 1000
    page = (out / "report.html").read_text()
    assert "Claims, with verdicts" in page and "data:image/png;base64," in page


#: The model of docs/systems.md, as a user copies it: the same text, so the same compiled loop.
MODEL = re.findall(
    r"```python\n(.*?)```",
    (Path(__file__).resolve().parents[1] / "docs" / "systems.md").read_text(),
    flags=re.S,
)[0]

SCENARIO = """
    name = "mine"

    [system]
    file = "pendulum.py"
    params = [1.0, 0.5, 9.81, 0.05]
    coordinates = ["theta"]
    outputs = ["x"]
    input_lower = [-8.0]
    input_upper = [8.0]
    q_lower = [-1.2]
    q_upper = [1.2]
    start = [0.0]

    [trajectory]
    kind = "min_jerk"
    start = [0.0]
    goal = [0.3]
    duration = 1.0

    [simulation]
    horizon = 2.0
    control_period = 0.001

    [controllers.pd]
    gains = "constant"
    kp = 100.0

    [controllers.tanh]
    gains = "saturating"
    kp = 100.0
    kmax = 2.0
"""


def _user_files(tmp_path, model=MODEL, scenario=SCENARIO):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "pendulum.py").write_text(model)
    (folder / "mine.toml").write_text(textwrap.dedent(scenario))
    return folder / "mine.toml"


def test_a_users_model_file_runs_from_a_scenario_beside_it(tmp_path, capsys):
    toml = _user_files(tmp_path)
    assert main(["scenario", "check", str(toml)]) == 0
    assert "valid; system pendulum, controllers pd, tanh, 2000 samples" in capsys.readouterr().out
    out = tmp_path / "results"
    assert main(["run", str(toml), "--out", str(out), "--csv", "--controller", "tanh"]) == 0
    assert sorted(p.name for p in out.glob("tanh.*")) == ["tanh.csv", "tanh.npz"]
    assert not list(out.glob("pd.*"))
    claims = _claims((out / "report.md").read_text())
    assert claims and all(VERDICT.search(c) for c in claims)
    metrics = json.loads((out / "metrics.json").read_text())
    assert abs(metrics["controllers"]["tanh"]["max_error"][0]) < 0.1
    assert main(["run", str(toml), "--out", str(tmp_path / "other"), "--animate"]) == 2
    assert "a system beyond arms has no picture" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("file = \"pendulum.py\"", "model = \"maglev\"\nfile = \"pendulum.py\""),
         "give one of model (a shipped system"),
        (("[system]", "[robot]\nmodel = \"puma560\"\n\n[system]"),
         "unknown key 'robot' in a system's scenario (an arm's"),
        (("params = [1.0, 0.5, 9.81, 0.05]", "params = [-1.0, 0.5, 9.81, 0.05]"),
         "inertia(p, q, M) gave an M that is not positive definite"),
        (("q_upper = [1.2]\n    start = [0.0]", "q_upper = [1.2]\n    start = [1.5]"),
         "system.start: theta = 1.5 lies outside the region where the model holds"),
        (("kind = \"min_jerk\"", "kind = \"circle\""),
         "a system's reference is 'hold' or 'min_jerk'"),
        (("kmax = 2.0", "kv = 2.0"), "controllers.tanh.kv applies to constant gains only"),
        (("kmax = 2.0", "a_max = \"auto\""), "controllers.tanh.a_max = 'auto' takes an arm's"),
    ],
)  # fmt: skip
def test_bad_system_scenarios_exit_2_and_write_nothing(tmp_path, capsys, edit, message):
    toml = _user_files(tmp_path, scenario=SCENARIO.replace(*edit))
    out = tmp_path / "results"
    assert main(["run", str(toml), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and not out.exists()


def test_a_model_numba_cannot_compile_exits_2_naming_it(tmp_path, capsys):
    bad = MODEL.replace("p[3] * qd[0]", "p[3] * qd[0] + len({'a': object()})")
    toml = _user_files(tmp_path, model=bad)
    assert main(["run", str(toml), "--out", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err
    assert "numba cannot compile bias(p, q, qd, h) from pendulum.py" in err, err


def test_the_design_finds_a_k_max_whose_run_never_clips_and_twice_which_does(tmp_path):
    design = tmp_path / "design"
    assert main(["design", "maglev", "--out", str(design)]) == 0
    found = json.loads((design / "design.json").read_text())
    kmax = found["k_max"][0]
    # u = m (g - a) z^2 / k >= 0 needs a <= g: k_max + 2 sqrt(k_max) <= 9.81 m/s^2 at most
    assert 0.0 < kmax <= 5.2343 and found["check"]["holds"]
    assert "Sampled, not certified" in (design / "design.md").read_text()
    out = tmp_path / "twice"
    assert main(["run", "maglev", "--out", str(out), "--no-checks",
                 "--set", f"controllers.tanh.kmax={2 * kmax}"]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controllers"]["tanh"]["saturated_fraction"] > 0.0


def test_a_users_model_file_is_designed(tmp_path, capsys):
    toml = _user_files(tmp_path)
    assert main(["design", str(toml), "--controller", "tanh", "--out", str(tmp_path / "d")]) == 0
    assert "its run clipped 0 % of the samples" in capsys.readouterr().out
    assert main(["design", str(toml), "--controller", "pd", "--out", str(tmp_path / "e")]) == 2
    assert "--controller 'pd': expected a saturating controller" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("trajectory.point=[0.3, 0.3]", "trajectory (at t = 0 s): the output [0.3, 0.3] is not "
         "reached within the region where the model holds"),
        ("simulation.max_condition=1.05", "where J's condition number"),
    ],
)  # fmt: skip
def test_the_five_bar_refuses_a_reference_it_cannot_follow(tmp_path, capsys, override, message):
    """Outside the region that excludes its singularities, or through an ill-conditioned J."""
    out = tmp_path / "out"
    assert main(["run", "fivebar", "--out", str(out), "--set", override]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not out.exists()


def test_a_users_model_file_sweeps(tmp_path, capsys):
    """varigain sweep on the user's file: every point stored, and a larger k_max settles faster."""
    import pyarrow.parquet as pq

    toml = _user_files(tmp_path)
    store = tmp_path / "store"
    argv = ["sweep", str(toml), "--grid", "controllers.tanh.kmax=1:4:2", "--out", str(store)]
    assert main(argv) == 0
    assert "4 points, 0 already stored, 4 run now (0 failed), 0 invalid" in capsys.readouterr().out
    rows = pq.read_table(store / "rows").to_pylist()
    tanh = {r["controllers.tanh.kmax"]: r for r in rows if r["controller"] == "tanh"}
    assert sorted(tanh) == [1.0, 4.0] and all(r["status"] == "ok" for r in rows)
    assert tanh[4.0]["iae_m_s_0"] < tanh[1.0]["iae_m_s_0"]  # integrated |error| of the output
    # the report gives the errors in the output's unit, which this model does not name, not mm
    report = (store / "report.md").read_text()
    assert "steady RMS [-]" in report and "[mm]" not in report


def test_set_overrides_a_systems_keys(tmp_path, capsys):
    """--set system.KEY as any other key: a heavier ball needs more current to hang."""
    out = tmp_path / "heavy"
    argv = [
        "run",
        "maglev",
        "--out",
        str(out),
        "--no-checks",
        "--controller",
        "tanh",
        "--set",
        "system.params=[0.06, 9.81, 4.905e-5]",
        "--set",
        "system.start=[0.006]",
    ]
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    # held at the reference from the start: i^2 = m g z^2 / k = 0.06 * 9.81 * 0.006^2 / 4.905e-5
    want = 0.06 * 9.81 * 0.006**2 / 4.905e-5
    assert metrics["controllers"]["tanh"]["peak_input_delivered"][0] == pytest.approx(want)
    assert main(["run", "maglev", "--set", "system.mass=1"]) == 2
    assert "unknown key 'system.mass'" in capsys.readouterr().err
