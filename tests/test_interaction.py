"""Polishing: a force target in the impedance filter, the surface's drag, interaction metrics."""

import numpy as np
import pytest
from expect import exit_2

from varigain import scenario
from varigain.analysis.metrics import streamed_summary
from varigain.app.cli import main
from varigain.scenario import build
from varigain.sim.simulate import simulate, windows

#: The polish scenario with the paper's a_max for the variable law (no design needed here).
POLISH = ["controllers.variable.a_max=[1.5, 10.0, 10.0]", "simulation.horizon=8.0",
          "metrics.steady_start=4.0"]  # fmt: skip


def _polish(*sets, trajectory=None):
    doc, _ = scenario.load_document("polish")
    if trajectory is not None:
        doc["trajectory"] = trajectory
    return build(scenario.apply_overrides(doc, [*POLISH, *sets]))


def test_with_a_force_target_the_filter_settles_where_its_spring_balances_the_target():
    """Holding a point d above the plane and pressing with F: in equilibrium the filter's
    spring K (x_d - x) carries what the plane's force misses of f_d, so the plane's force is
    f_z = K_m (K d - F) / (K_m + K) (computed here from the scenario's numbers), not -F."""
    d, F = 0.005, 10.0
    exp = _polish(
        "plant.friction.coulomb_scale=0.0", "environment.friction=0.0", "sensor.noise=0.0",
        f"impedance.normal_force={F}", "simulation.horizon=12.0",
        trajectory={"kind": "hold", "point": [0.3, 0.2, 0.555 + d]},
    )  # fmt: skip
    c = next(c for c in exp.controllers if c.name == "constant")
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    km, k = exp.plant.contact.stiffness, c.impedance.stiffness[2, 2]
    expected = km * (k * d - F) / (km + k)
    assert np.isclose(res.force[-1, 2], expected, rtol=1e-6), (res.force[-1], expected)
    assert abs(expected + F) > 0.1  # the spring's share is visible: the claim can fail


def test_without_a_target_the_filter_is_the_papers_bit_for_bit(paper, paper_runs):
    """f_d = 0 subtracts nothing: the paper's run with the key given as zero is identical."""
    doc = scenario.apply_overrides(paper.source, ["impedance.force_target=[0.0, 0.0, 0.0]"])
    exp = build(doc, only=["variable"])
    (c,) = exp.controllers
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    ref = paper_runs["variable"]
    assert np.array_equal(res.q, ref.q) and np.array_equal(res.force, ref.force)


def test_the_drag_opposes_the_sliding_with_mu_times_the_normal_force():
    """In contact the plane's tangential force is mu |f_n| v_t / sqrt(|v_t|^2 + v_s^2), along
    the tool's sliding velocity (f_m is what the robot exerts on the surface)."""
    exp = _polish()
    c = next(c for c in exp.controllers if c.name == "constant")
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    env = exp.plant.contact
    n = env.normal
    fn = res.force @ n
    touching = fn < 0
    vt = res.xdot - (res.xdot @ n)[:, None] * n
    ft = res.force - fn[:, None] * n
    expected = (env.friction * np.abs(fn) / np.sqrt((vt**2).sum(axis=1) + env.slip_velocity**2)
                )[:, None] * vt  # fmt: skip
    assert touching.mean() > 0.8
    assert np.allclose(ft[touching], expected[touching], rtol=1e-9, atol=1e-12)
    s = exp.summary(res, c)
    assert s["sliding_work_J"] > 0 and np.isclose(
        s["sliding_work_J"], float(np.sum(ft * res.xdot) * exp.settings.control_period)
    )


def test_streamed_interaction_metrics_equal_those_of_the_full_records():
    exp = _polish()
    bounced = []
    for c in exp.controllers:
        res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
        full = exp.summary(res, c)
        part = streamed_summary(
            windows(exp.plant, c, exp.trajectory, exp.q0, exp.settings, window=777),
            exp.settings.control_period, exp.settings.steps + 1, exp.steady_start,
            exp.settling_band, **exp.interaction(c))  # fmt: skip
        for key in ("force_error_rms_N", "normal_force_error_rms_N", "steady_rms_path_error_m",
                    "peak_force_N", "contact_fraction", "contact_losses", "sliding_work_J"):  # fmt: skip
            assert np.allclose(part[key], full[key], rtol=1e-12, atol=1e-300), (key, c.name)
        bounced.append(full["contact_losses"] >= 1 and 0 < full["contact_fraction"] < 1)
    assert any(bounced)  # the bounces' metrics were exercised (the drives law does not bounce)


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["impedance.normal_force=-1.0"], "impedance.normal_force"),
        (["impedance.force_target=[0.0, 0.0, nan]"], "force_target"),
        (["impedance.force_target=[0.0, 0.0, 5.0]"], "pulls away from the plane"),
        (["impedance.force_target=[0.0, -10.0]"], "expected a list of 3 finite numbers"),
        (["impedance.force_target=[0.0, 0.0, -10.0]"], "not both"),
        (["environment.friction=-0.1"], "environment.friction"),
        (["environment.slip_velocity=0.0"], "environment.slip_velocity"),
        (["sensor.cutoff=500.0"], "Nyquist frequency"),
        (["sensor.cutoff=-1.0"], "sensor.cutoff"),
        (["sensor.delay=8.0"], "shorter than the horizon"),
        (["sensor.noise=-0.1"], "sensor.noise"),
        (["sensor.bias=[0.0, nan, 0.0]"], "sensor.bias"),
        (["sensor.seed=1.5"], "sensor.seed"),
    ],
)
def test_bad_interaction_input_is_exit_2_naming_the_key(tmp_path, capsys, sets, message):
    out = tmp_path / "r"
    exit_2(["run", "polish", "--out", str(out), "--no-checks"], [*POLISH, *sets], capsys,
           message, out)  # fmt: skip


def test_the_polish_report_says_what_each_law_achieves_against_the_target(tmp_path):
    """varigain run polish, as shipped (its a_max designed): the report's interaction table,
    the constant law's pressing force near its target, the designed law's guarantee, the
    paper's a_max's chatter, and the figure."""
    out = tmp_path / "r"
    assert main(["run", "polish", "--out", str(out), "--no-checks"]) == 0
    report = (out / "report.md").read_text()
    assert "## Interaction: the force target" in report and "a_max designed" in report
    import json

    ms = json.loads((out / "metrics.json").read_text())["controllers"]
    m = ms["constant"]
    assert m["normal_force_error_rms_N"] < 0.5 and 9.0 < m["contact_force_mean_N"] < 11.0, m
    # the designed law keeps its guarantee (no drive saturates) but not the force: its small
    # k_max loses the path by about 28 cm on x, and where it presses then depends on its
    # a_max, not on the step (normal-force RMS 7.9, 2.3, 0.10 and 0.69 N at a_max_x = 0.738,
    # 0.80, 0.849 and 0.892 m/s^2, each the same over 1-8 RK4 steps a period; docs/modelling.md
    # §5). The drives law holds it (tests/test_drives_law.py).
    m = ms["variable"]
    assert m["saturated_fraction"] == 0.0 and m["steady_rms_path_error_m"][0] > 0.1, m
    # the paper's a_max: its gain near zero error makes the contact chatter through the
    # sensor's filter and delay (the scenario's comment says so; here it is computed)
    paper = ms["variable_paper"]
    assert paper["contact_losses"] > 10 and paper["normal_force_error_rms_N"] > 10
    assert (out / "contact_force.png").is_file()


def _read(sensor, forces, dt=1e-3):
    """What the sensor kernel hands the controller for each row of ``forces``."""
    from varigain.plant.sensor import sense

    m = forces.shape[1]
    params = sensor.as_array(m, dt)
    state, rng = sensor.initial_state(m, dt)
    out, seen = np.zeros(m), []
    for f in forces:
        sense(params, state, rng, np.ascontiguousarray(f), out)
        seen.append(out.copy())
    return np.array(seen)


def test_an_ideal_sensor_reads_the_true_force_exactly():
    from varigain.plant.sensor import Sensor

    f = np.random.default_rng(0).normal(size=(50, 3))
    assert np.array_equal(_read(Sensor(), f), f)


def test_the_sensor_delays_by_whole_periods_filters_first_order_and_adds_its_bias():
    from varigain.plant.sensor import Sensor

    step = np.zeros((400, 3))
    step[100:] = [1.0, -2.0, 10.0]
    late = _read(Sensor(delay=0.003), step)
    assert np.array_equal(late[103:], step[100:-3]) and not late[:103].any()
    fc, dt = 20.0, 1e-3
    y = _read(Sensor(cutoff=fc, bias=[0.5, 0.0, -1.0]), step, dt)
    alpha = 1.0 - np.exp(-2 * np.pi * fc * dt)
    k = np.arange(300)
    expected = (1.0 - (1.0 - alpha) ** (k + 1))[:, None] * step[100] + [0.5, 0.0, -1.0]
    assert np.allclose(y[100:], expected, rtol=1e-12, atol=1e-12)
    assert np.allclose(y[:100], [0.5, 0.0, -1.0])  # primed on its first reading: no transient


def test_the_sensor_noise_has_its_standard_deviation_and_is_reproducible_from_its_seed():
    from varigain.plant.sensor import Sensor

    zero = np.zeros((40_000, 3))
    a = _read(Sensor(noise=[0.1, 0.5, 2.0], seed=7), zero)
    b = _read(Sensor(noise=[0.1, 0.5, 2.0], seed=7), zero)
    c = _read(Sensor(noise=[0.1, 0.5, 2.0], seed=8), zero)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # 40 000 draws: the sample standard deviation is within 2 % of sigma (about 5 of its
    # standard errors), the mean within 5 standard errors of 0, neighbours uncorrelated
    assert np.allclose(a.std(axis=0), [0.1, 0.5, 2.0], rtol=0.02)
    assert np.all(np.abs(a.mean(axis=0)) < 5 * np.array([0.1, 0.5, 2.0]) / 200)
    assert abs(np.corrcoef(a[:-1, 2], a[1:, 2])[0, 1]) < 0.02


def test_a_run_with_a_sensor_is_reproducible_and_the_plant_feels_the_true_force():
    exp = _polish(
        "sensor.noise=0.5", "sensor.seed=3", "simulation.horizon=3.0", "metrics.steady_start=1.0"
    )
    c = next(c for c in exp.controllers if c.name == "constant")
    a = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    b = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    assert np.array_equal(a.q, b.q)
    env = exp.plant.contact
    # the recorded force is the plane's at the recorded state, not the noisy reading
    k = len(a.t) // 2
    assert np.allclose(env.force(a.x[k], a.xdot[k]), a.force[k], rtol=1e-12, atol=1e-12)
    # and what the controller read is recorded: the sensor's model applied to the true force
    assert np.array_equal(a.force_sensed, _read(exp.plant.sensor, a.force))
    ideal = _polish(
        "sensor.noise=0.0",
        "sensor.cutoff=400",
        "simulation.horizon=3.0",
        "metrics.steady_start=1.0",
    )
    assert not np.array_equal(simulate(ideal.plant, c, ideal.trajectory, ideal.q0,
                                       ideal.settings).q, a.q)  # fmt: skip
