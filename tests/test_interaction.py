"""Polishing: a force target in the impedance filter, the surface's drag, interaction metrics."""

import numpy as np
import pytest

from varigain import scenario
from varigain.cli import main
from varigain.metrics import streamed_summary
from varigain.scenario import build
from varigain.simulate import simulate, windows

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
        "plant.friction.coulomb_scale=0.0", "environment.friction=0.0",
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
    doc = scenario.apply_overrides(paper.document, ["impedance.force_target=[0.0, 0.0, 0.0]"])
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
        assert full["contact_losses"] >= 1 and 0 < full["contact_fraction"] < 1  # bounces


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
    ],
)
def test_bad_interaction_input_is_exit_2_naming_the_key(tmp_path, capsys, sets, message):
    out = tmp_path / "r"
    args = ["run", "polish", "--out", str(out), "--no-checks"]
    for s in [*POLISH, *sets]:
        args += ["--set", s]
    assert main(args) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_the_polish_report_says_what_each_law_achieves_against_the_target(tmp_path):
    """varigain run polish, as shipped (its a_max designed): the report's interaction table,
    every controller's pressing force near the equilibrium f_d + K (x_d - x), and the figure."""
    out = tmp_path / "r"
    assert main(["run", "polish", "--out", str(out), "--no-checks"]) == 0
    report = (out / "report.md").read_text()
    assert "## Interaction: the force target" in report and "a_max designed" in report
    import json

    ms = json.loads((out / "metrics.json").read_text())["controllers"]
    for name, m in ms.items():
        assert m["normal_force_error_rms_N"] < 0.5, (name, m["normal_force_error_rms_N"])
        assert 9.0 < m["contact_force_mean_N"] < 11.0, name
    assert (out / "contact_force.png").is_file()
