"""Scenario files: every validation and guard with its exact message and exit code."""

import copy
import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from varigain import scenario
from varigain.app.cli import main
from varigain.errors import ConfigError
from varigain.sim.simulate import record_bytes

FAST = ["--no-checks", "--set", "sweep.coulomb_scales=[0.03]"]

CASES = [
    # (--set overrides, exit code, the message printed on stderr)
    (
        ["plant.friction.coulomb_scal=0.1"],
        2,
        "unknown key 'plant.friction.coulomb_scal'; did you mean 'plant.friction.coulomb_scale'?",
    ),
    (
        ["simulation.horizn=1"],
        2,
        "unknown key 'simulation.horizn'; did you mean 'simulation.horizon'?",
    ),
    (
        ["controllers.constant.kp='abc'"],
        2,
        "controllers.constant.kp: expected a list of 3 finite numbers > 0 (or one number for all) "
        "(k_p [1/s^2]); got 'abc'",
    ),
    (
        ["simulation.joint_limit_guard=3"],
        2,
        "simulation.joint_limit_guard: expected true or false (stop at joint limits); got 3",
    ),
    (
        ["simulation.horizon=nan"],
        2,
        "simulation.horizon: expected a finite number > 0 (simulated time [s]); got nan",
    ),
    (
        ["plant.friction.coulomb_scale=inf"],
        2,
        "plant.friction.coulomb_scale: expected a finite number >= 0 (Coulomb friction factor); got inf",
    ),
    (
        ["simulation.horizon=0"],
        2,
        "simulation.horizon: expected a finite number > 0 (simulated time [s]); got 0",
    ),
    (
        ["simulation.control_period=-0.001"],
        2,
        "simulation.control_period: expected a finite number > 0 (control sample time [s]); got -0.001",
    ),
    (
        ["simulation.horizon=20.0005"],
        2,
        "simulation: horizon must be a whole number of control periods; got horizon = 20.0005 s and "
        "control_period = 0.001 s",
    ),
    (
        ["simulation.plant_step=0.0003"],
        2,
        "simulation.plant_step: expected a step that divides the control period 0.001 s into a whole "
        "number of steps; got 0.0003 s",
    ),
    (
        ["controllers.constant.kp=[20, -1, 20]"],
        2,
        "controllers.constant.kp: expected a list of 3 finite numbers > 0 (or one number for all) "
        "(k_p [1/s^2]); got [20, -1, 20]",
    ),
    (
        ["controllers.variable.velocity_scale=0"],
        2,
        "controllers.variable.velocity_scale: expected a list of 3 finite numbers > 0",
    ),
    (
        ["impedance.stiffness=[[25, 1, 0], [0, 25, 0], [0, 0, 25]]"],
        2,
        "impedance stiffness K must be symmetric; got [[25.0, 1.0, 0.0], [0.0, 25.0, 0.0], [0.0, 0.0, 25.0]]",
    ),
    (
        ["impedance.damping=[10, -10, 10]"],
        2,
        "impedance damping B must be positive definite; got eigenvalues [-10.0, 10.0, 10.0]",
    ),
    (
        ["environment.stiffness=-5"],
        2,
        "environment.stiffness: expected a finite number >= 0 (K_m [N/m]); got -5",
    ),
    (
        ["controllers.variable.a_max=[0.2, 10, 10]"],
        2,
        "controllers.variable.a_max: eq. (11) has no positive root on axis x: a_max = 0.2 m/s^2 must "
        "exceed xdd_0 = 0.228937 m/s^2, the bound on the reference acceleration",
    ),
    (
        ["impedance.max_acceleration=1.4"],
        2,
        "controllers.variable.a_max: eq. (11) has no positive root on axis x: a_max = 1.5 m/s^2 must "
        "exceed xdd_0 = 1.62894 m/s^2, the bound on the reference acceleration (the trajectory's "
        "peak, plus impedance.max_acceleration if set)",
    ),
    (
        ["impedance.max_acceleration=0"],
        2,
        "impedance.max_acceleration: expected",
    ),
    (
        ["robot.start=[0.95, 0, 0]"],
        2,
        "robot.start: point [0.95, 0.0, 0.0] m is out of reach of puma560: the elbow cannot span the "
        "shoulder-to-wrist distance (reach about 1.0339 m)",
    ),
    (
        ["robot.start=[2, 0, 0]"],
        2,
        "robot.start: point [2.0, 0.0, 0.0] m is out of reach of puma560: it lies beyond the arm's "
        "reach (reach about 1.0339 m)",
    ),
    (
        ["robot.elbow='down'"],
        2,
        "robot.start: x = [0.0, 0.22, 0.56] m needs joint 3 at 177.49 deg, outside its limits "
        "[-225.0, 45.0] deg (right arm, elbow down)",
    ),
    (
        ["trajectory.centre=[-0.15, 0.2, 0.56]"],
        2,
        "trajectory at t = 0.00 s: x = [-0.15, 0.2, 0.56] m needs joint 1 at 163.75 deg, outside its "
        "limits [-160.0, 160.0] deg (right arm, elbow up)",
    ),
    (
        ["trajectory.centre=[1.2, 0.2, 0.56]"],
        2,
        "trajectory at t = 0.00 s: point [1.2, 0.2, 0.56] m is out of reach of puma560",
    ),
    (
        ["robot.model='kuka'"],
        2,
        "robot.model: expected one of 'puma560', 'puma560-6', 'planar2', 'panda', 'ur5' "
        "(registered robot); got 'kuka'",
    ),
    (
        ["controllers.variable.shape='sigmoid'"],
        2,
        "controllers.variable.shape: expected one of 'tanh', 'algebraic', 'atan' (shape function of "
        "Remark 1); got 'sigmoid'",
    ),
    (
        ["trajectory.kind='spiral'"],
        2,
        "trajectory.kind: expected one of 'enveloped_sine', 'hold', 'min_jerk', 'circle' "
        "(trajectory kind); got 'spiral'",
    ),
    (
        ["controllers.constant.a_max=1"],
        2,
        "controllers.constant.a_max applies to saturating gains only; remove it",
    ),
    (
        ["simulation.horizon=1e9"],
        2,
        # the estimate is record_bytes' (its own test counts it field by field)
        f"simulation.horizon: a run of 1000000000001 samples needs "
        f"{record_bytes(10**12 + 1, 3, 3) / 1e9:.3g} GB for its records, "
        "more than the memory budget of",
    ),
    (
        ["simulation.horizon=4"],
        2,
        "metrics.steady_start: expected a time before the end of the run (simulation.horizon = 4 s); got 5 s",
    ),
    # guards during the run: exit 3, when, where and why
    (
        ["simulation.max_condition=2"],
        3,
        "constant: the task Jacobian became near-singular (condition number cond_F(J) = 5.66 "
        "exceeds max_condition = 2) at t = 0.0000 s, q = [2.321352, 0.459656, 0.137722] rad, "
        "x = [0.0, 0.22, 0.56] m (sample 0)",
    ),
    # at the data sheet's full friction the plant takes 43 RK4 steps a period (h |lambda| <= 2);
    # the time is the same to the sample at 86, 100 and 200 steps (it was 0.8010 s at one)
    (["plant.friction.coulomb_scale=1.0"], 3, "variable: a joint left its limits at t = 0.7910 s"),
    (
        ["simulation.plant_step=1e-320"],
        2,
        "simulation.plant_step: expected a finite number > 0 of normal size (this one is subnormal) "
        "(Runge-Kutta step [s], instead of plant_substeps); got 1e-320",
    ),
    (
        ["simulation.plant_step=1e-300"],
        2,
        "simulation.plant_step: expected a step of at least control_period / 10000 = 1e-07 s; got 1e-300 s",
    ),
    (
        ["simulation.horizon=1e308"],
        2,
        "simulation: horizon / control_period must be a number of samples that fits in memory",
    ),
    (
        ["simulation.max_memory_gb=0.001"],
        2,
        f"simulation.horizon: a run of 20001 samples needs {record_bytes(20001, 3, 3) / 1e9:.3g} "
        "GB for its records, more than the memory budget of 0.001 GB",
    ),
    (
        ["trajectory.frequency=4000"],
        2,
        "trajectory: its fastest rate 4004.76 rad/s must lie below the Nyquist rate of the control "
        "period, pi / 0.001 s = 3141.59 rad/s",
    ),
    (
        ["name=../../evil"],
        2,
        "name: expected a name usable as a file name (1 to 100 characters, no path separators, no "
        "'..', no control characters); got '../../evil': it contains a path separator",
    ),
    (["name=''"], 2, "name: expected a name usable as a file name"),
    (["name='a\u0007b'"], 2, "it contains the control character '\\x07'"),
    (["name='" + "x" * 101 + "'"], 2, "it has 101 characters"),
    (["name='..'"], 2, "it contains '..'"),
    (
        ["trajectory.point=[0.3, 0.2, 0.56]"],
        2,
        "trajectory.point does not apply to kind 'enveloped_sine'; its keys are: centre, amplitude, "
        "rate, power, frequency",
    ),
    # an explosion is divergence, not the joint limit it crosses on the way
    (
        ["environment.stiffness=1e12", "environment.height=0.561"],
        3,
        "constant: the state diverged (joint",
    ),
    (
        ["controllers.constant.kp=1e305", "plant.drives.limits=false"],
        3,
        "constant: the state diverged (it became non-finite) at t = 0.0010 s",
    ),
]


@pytest.mark.parametrize("overrides,code,message", CASES, ids=[c[0][0] for c in CASES])
def test_validation_and_guards(overrides, code, message, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["paper", "--out", str(out), *FAST]
    for item in overrides:
        argv += ["--set", item]
    assert main(argv) == code
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())  # nothing half-written


def test_unknown_controller_and_scenario(capsys):
    assert main(["run", "paper", "--controller", "pid"]) == 2
    assert (
        "--controller 'pid' is not in the scenario; expected one of: constant, variable"
        in capsys.readouterr().err
    )
    assert main(["run", "nosuch.toml"]) == 2
    assert (
        "scenario file nosuch.toml does not exist; expected a TOML file" in capsys.readouterr().err
    )


def test_usage_errors_exit_2(capsys):
    assert main(["paper", "--bogus"]) == 2
    assert main([]) == 2
    assert main(["paper", "--set", "novalue"]) == 2
    assert "--set expects KEY=VALUE; got 'novalue'" in capsys.readouterr().err


def test_bad_toml_file(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[robot\nmodel = 'puma560'\n")
    assert main(["scenario", "check", str(f)]) == 2
    assert f"{f} is not valid TOML" in capsys.readouterr().err


def test_debug_shows_the_traceback():
    with pytest.raises(ConfigError):
        main(["--debug", "paper", "--set", "simulation.horizon=-1"])


def test_hand_written_scenario_from_show(tmp_path, capsys):
    assert main(["scenario", "show", "paper"]) == 0
    text = capsys.readouterr().out
    assert scenario.parse(text) == scenario.parse(scenario.embedded_text("paper"))
    edited = text.replace("stiffness = 1.0e4", "stiffness = 2.0e4").replace(
        'name = "paper"', 'name = "stiffer"'
    )
    assert edited != text
    f = tmp_path / "stiffer.toml"
    f.write_text(edited)
    assert main(["scenario", "check", str(f)]) == 0
    assert "valid; robot puma560, controllers constant, variable" in capsys.readouterr().out
    out = tmp_path / "res"
    assert (
        main(
            ["run", str(f), "--out", str(out), "--set", "plant.friction.coulomb_scale=0.02", *FAST]
        )
        == 0
    )
    report = (out / "report.md").read_text()
    assert "| `environment.stiffness` | `20000.0` |" in report  # edited in the file
    assert "| `plant.friction.coulomb_scale` | `0.02` |" in report  # changed with --set
    assert "# varigain report: stiffer" in report


BASE = scenario.apply_overrides(scenario.parse(scenario.embedded_text("paper")),
                                ["simulation.horizon=1.0", "metrics.steady_start=0.5"])  # fmt: skip


def _paths(doc, prefix=()):
    for key, value in doc.items():
        if isinstance(value, dict):
            yield from _paths(value, (*prefix, key))
        yield (*prefix, key)


PATHS = list(_paths(BASE))
junk = st.one_of(
    st.none().map(lambda _: "text"), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.lists(st.integers(-3, 3), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)  # fmt: skip


@settings(
    max_examples=int(os.environ.get("VARIGAIN_FUZZ_EXAMPLES", "120")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    edits=st.lists(st.tuples(st.sampled_from(PATHS), st.one_of(junk, st.just(None))), max_size=4),
    extra=st.one_of(st.none(), st.tuples(st.sampled_from(PATHS), st.text(min_size=1, max_size=6))),
)
def test_mutated_documents_raise_only_config_errors(edits, extra):
    doc = copy.deepcopy(BASE)
    for path, value in edits:
        node = doc
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
            if not isinstance(node, dict):
                break
        else:
            if value is None:
                node.pop(path[-1], None)  # delete the key
            else:
                node[path[-1]] = value
    if extra is not None:  # an unknown key next to a known one
        node = doc
        for key in extra[0][:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node[extra[1]] = 1
    try:
        exp = scenario.build(doc)
    except ConfigError as exc:
        assert str(exc)
    else:
        assert exp.settings.horizon > 0 and math.isfinite(exp.settings.horizon)


def _numeric_keys(schema, prefix=""):
    for key, spec in schema.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(spec, dict):
            yield from _numeric_keys(spec, path)
        elif spec[0] in ("float", "vector", "pvector", "jvector", "int"):
            yield path, spec[0]


@pytest.mark.parametrize("key,kind", list(_numeric_keys(scenario.SCHEMA))
                         + [(f"controllers.variable.{k}", s[0])
                            for k, s in scenario.CONTROLLER_SCHEMA.items()
                            if not isinstance(s, dict) and s[0] in ("float", "vector")]
                         + list(_numeric_keys(scenario.CONTROLLER_SCHEMA["impedance"],
                                              "controllers.drives.impedance"))
                         + [("controllers.constant.kv", "vector")])  # fmt: skip
@pytest.mark.parametrize("value", ["1e-320", "1e308", "-1e308", "1e300", "0", "-0.0"])
def test_absurd_values_are_accepted_or_refused_never_crash(key, kind, value):
    """Every numeric key with subnormal, huge or zero values: valid, or a ConfigError."""
    doc, _ = scenario.load_document("paper")
    doc = scenario.apply_overrides(doc, [f"{key}={value}"])
    if kind == "int":
        doc = scenario.apply_overrides(
            doc, [f"{key}={int(float(value)) if abs(float(value)) < 1e18 else 10**300}"]
        )
    try:
        exp = scenario.build(doc)
    except ConfigError as exc:
        assert str(exc)
        return
    assert exp.settings.steps >= 1
