"""The claims of the paper (docs/modelling.md, "What the paper claims"), each computed from a
simulation."""

from dataclasses import replace

import numpy as np
import pytest

from varigain import scenario
from varigain.analysis.metrics import lyapunov_increase, summary
from varigain.control.gains import eq11_bound
from varigain.sim.simulate import simulate


def test_variable_gain_run_never_saturates(paper_runs):
    res = paper_runs["variable"]
    assert res.complete
    assert not res.saturated.any()
    assert np.abs(res.current).max() < 3.95 and np.abs(res.voltage).max() < 40.0


def test_constant_gain_run_saturates_in_the_initial_transient(paper_runs):
    res = paper_runs["constant"]
    sat = res.saturated.any(axis=1)
    assert sat.any()
    assert res.t[sat].max() < 1.0  # only during the opening 0.3 m transient
    # the saturating joint is the waist, at its current limit
    assert np.isclose(np.abs(res.current[:, 0]).max(), 0.9 / 0.228)


def test_variable_gain_steady_error_is_at_most_a_third_of_the_constant_one(paper, paper_runs):
    const = summary(paper_runs["constant"], paper.steady_start)["steady_rms_error_m"]
    var = summary(paper_runs["variable"], paper.steady_start)["steady_rms_error_m"]
    assert np.all(np.array(var) <= np.array(const) / 3), (var, const)
    # and the constant-gain error is a band, not a decay: the last 5 s are as large as 5..10 s
    e = np.abs(paper_runs["constant"].error[:, 0])
    t = paper_runs["constant"].t
    assert e[t >= 15].max() > 0.5 * e[(t >= 5) & (t < 10)].max()


def test_kp_starts_low_and_ends_at_kp(paper_runs):
    res = paper_runs["variable"]
    kp = 180.0
    # the 0.3 m opening error on x: K_p,x is far below k_p
    assert res.kp[0, 0] < 0.01 * kp
    # once the error is small K_p returns to k_p on every axis
    last = res.t >= res.t[-1] - 2.0
    assert res.kp[last, 0].min() > 0.9 * kp
    assert res.kp[last, 1:].min() > 0.99 * kp
    assert np.all(res.kp <= kp)


@pytest.mark.parametrize("name,dt", [("variable", 1e-3), ("constant", 1e-4)])
def test_exact_model_tracks_to_below_a_micrometre(paper, exact_plant, name, dt):
    """With friction and limits off, x tilde -> 0.

    The zero-order hold leaves a residual of order dt (about 4e-6 m for the constant gains at
    1 kHz, 5e-7 m for the variable ones): the constant-gain case is shown at 10 kHz.
    """
    c = next(c for c in paper.controllers if c.name == name)
    res = simulate(
        exact_plant, c, paper.trajectory, paper.q0, replace(paper.settings, control_period=dt)
    )
    last = res.t >= res.t[-1] - 1.0
    assert np.abs(res.error[last]).max() < 1e-6
    assert np.abs(res.error[0]).max() > 0.1  # from the 0.3 m opening error


@pytest.mark.parametrize("name", ["constant", "variable"])
def test_lyapunov_function_never_increases_beyond_integration_tolerance(paper, exact_plant, name):
    """V of eq. (15) along the sampled loop, model exact.

    In continuous time dV/dt = -ed^T K_v ed <= 0. Sampling lets V rise between samples by
    amounts that shrink at least as dt^2 (measured: about dt^3). Tolerance at 10 kHz:
    1e-12 V(0), three orders above the rises measured there and far below the decrease of V.
    """
    c = next(c for c in paper.controllers if c.name == name)
    rises = []
    for dt in (1e-3, 1e-4):
        res = simulate(
            exact_plant,
            c,
            paper.trajectory,
            paper.q0,
            replace(paper.settings, control_period=dt, horizon=5.0),
        )
        rises.append(lyapunov_increase(res))
    v0 = res.lyapunov[0]
    assert rises[1] <= 1e-12 * v0
    assert rises[1] <= rises[0] / 100  # shrinks at least as dt^2
    assert res.lyapunov[-1] < 1e-6 * v0  # and V really decays


def test_the_paper_metrics_are_those_of_the_golden_file(paper, paper_runs):
    """Regression against the golden metrics of the current defaults (provenance in the file)."""
    import json
    import pathlib

    from varigain.analysis.metrics import summary as metrics_summary

    golden = json.loads(
        (pathlib.Path(__file__).parent / "data" / "paper_metrics.json").read_text()
    )
    for name, expected in golden["controllers"].items():
        now = metrics_summary(paper_runs[name], paper.steady_start, paper.settling_band)
        for key, value in expected.items():
            a = np.array([np.nan if v is None else v for v in np.atleast_1d(value)], float)
            b = np.array([np.nan if v is None else v for v in np.atleast_1d(now[key])], float)
            assert np.array_equal(np.isnan(a), np.isnan(b)), key
            ok = ~np.isnan(a)
            assert np.allclose(b[ok], a[ok], rtol=1e-9, atol=1e-15), (name, key, a, b)


def test_raising_the_constant_gains_saturates_the_actuators(paper, paper_runs):
    """Claim 1, second half: the constant-gain PD cannot just raise its gains (Fig. 5)."""
    from varigain.control.controller import Controller
    from varigain.control.gains import constant_gains

    base = paper_runs["constant"].saturated.any(axis=1).mean()
    raised = Controller(
        "constant kp 180", constant_gains([180.0] * 3), paper.controllers[0].impedance
    )
    res = simulate(paper.plant, raised, paper.trajectory, paper.q0, paper.settings)
    assert res.saturated.any(axis=1).mean() > 3 * base
    assert not paper_runs["variable"].saturated.any()  # the variable law, same k_p, does not


def test_the_default_saturates_on_the_waist_current_limit_not_on_voltage(paper, paper_runs):
    """What the report's saturation sentence rests on: which limit, per joint."""
    m = summary(paper_runs["constant"], paper.steady_start)
    assert m["saturated_fraction_current"][0] > 0
    assert m["saturated_fraction_current"][1:] == [0.0, 0.0]
    assert m["saturated_fraction_voltage"] == [0.0, 0.0, 0.0]


def test_the_exact_model_verdicts_hold_at_four_periods(paper):
    """Claims 4a and 4b as the report computes them (checks.exact_model_check)."""
    from varigain.app import checks

    exact = checks.exact_model_check(paper, lambda _: None)
    for name, e in exact.items():
        assert 0.9 <= e["error_order_in_dt"] <= 1.1, (name, e["error_order_in_dt"])
        assert e["lyapunov_ok"], (name, e["lyapunov_rise_over_v0"], e["lyapunov_rise_order_in_dt"])
    # the constant law's V never rises above its floor; the variable law's does, at t = 0
    assert exact["constant"]["runs"][1]["rises_above_floor"] == 0
    assert exact["variable"]["runs"][1]["rises_above_floor_at_s"][0] == 0.0


def test_the_default_friction_smoothing_has_converged(paper, paper_runs):
    from varigain.app import checks

    base = {n: summary(r, paper.steady_start) for n, r in paper_runs.items()}
    sm = checks.smoothing_check(paper, lambda _: None, baseline=base)
    assert sm["default"] == 1e-4 and sm["converged"], sm["change_to_a_tenth"]
    assert all(sm["converged_by_controller"].values()) and len(sm["change_by_controller"]) == 2
    # each scale at the RK4 steps its own stiffness asks for: the tenth's sign is ten times
    # steeper, and the paper's two steps would put h |lambda| near 20, past RK4's stability
    steps = dict(zip(sm["scales"], sm["substeps"], strict=True))
    assert steps[1e-4] == paper.settings.plant_substeps and steps[1e-5] > 5 * steps[1e-4]
    # and the first default (1e-2) had not: it moves the steady errors by far more than 10 %
    i = sm["scales"].index(1e-2)
    old = np.array(sm["controllers"]["variable"][i]["steady_rms_error_m"])
    now = np.array(base["variable"]["steady_rms_error_m"])
    assert np.max(np.abs(old - now) / now) > 0.3


def test_the_variable_law_keeps_inside_the_eq11_bound(paper, paper_runs):
    from varigain.control.gains import feedback_bound

    c = next(c for c in paper.controllers if c.name == "variable")
    peak = np.array(
        summary(paper_runs["variable"], paper.steady_start)["peak_feedback_accel_m_s2"]
    )
    a_max = np.array([1.5, 10.0, 10.0])  # the paper
    xdd0 = paper.trajectory.peak_acceleration(paper.settings.horizon)
    assert np.allclose(feedback_bound(c.gains), a_max - xdd0, rtol=1e-12)
    assert np.all(peak <= a_max - xdd0)


def _pressing(paper, overrides, horizon=5.0):
    """The paper scenario with the plane 3 mm above the path (checks.PRESSING_OFFSET)."""
    doc = scenario.apply_overrides(
        paper.source,
        [f"environment.height={paper.plant.contact.height + 0.003}",
         f"simulation.horizon={horizon}", "metrics.steady_start=2.0", *overrides],
    )  # fmt: skip
    exp = scenario.build(doc, only=["variable"])
    (c,) = exp.controllers
    return exp, c, simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)


def test_bounding_the_impedance_acceleration_keeps_the_variable_law_inside_a_max(paper):
    """Pressing into the plane, xdd_a reaches ~30 m/s^2 and |a| leaves a_max; with
    impedance.max_acceleration the whole commanded acceleration stays within a_max, as
    docs/modelling.md §2 derives, and no drive saturates.
    """
    a_max = paper.a_max_given["variable"]
    _, _, free = _pressing(paper, [])
    assert np.abs(free.xdd_ref - free.xdd_des).max() > 10.0  # the filter's jolt
    assert np.abs(free.accel_cmd).max(axis=0)[2] > a_max[2]  # ... escapes the gains' bound
    exp, c, bounded = _pressing(paper, ["impedance.max_acceleration=0.4"])
    xdda = np.abs(bounded.xdd_ref - bounded.xdd_des).max(axis=0)
    assert np.all(xdda <= 0.4 + 1e-12) and xdda.max() == pytest.approx(0.4)  # clipped, active
    assert np.all(np.abs(bounded.accel_cmd).max(axis=0) <= a_max * (1 + 1e-12))
    assert not bounded.saturated.any()
    # k_max was solved with xdd_0 = peak |xdd_d| + a_b: eq. (11)'s sum is a_max again
    xdd0 = exp.trajectory.peak_acceleration(exp.settings.horizon) + 0.4
    assert np.allclose(xdd0 + eq11_bound(c.gains), a_max, rtol=1e-12)


def test_the_smoothing_verdict_is_each_laws_own():
    """The drives law's steady error is a few micrometres on y and z, where the stick-slip of
    the smoothed sign still shows at v_s = 1e-4 rad/s: its verdict is its own, and the report
    says which law has not converged and how to refine."""
    from varigain.app import checks, report

    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["drives"])
    c = exp.controllers[0]
    run = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    sm = checks.smoothing_check(exp, lambda _: None, baseline={"drives": exp.summary(run, c)})
    rows = sm["controllers"]["drives"]
    i, j = sm["scales"].index(1e-4), sm["scales"].index(1e-5)
    a, b = (np.array(rows[k]["steady_rms_error_m"]) for k in (i, j))
    assert sm["change_by_controller"]["drives"] == pytest.approx(np.max(np.abs(a - b) / b))
    verdict = sm["converged_by_controller"]["drives"]
    assert verdict == (sm["change_by_controller"]["drives"] <= checks.SMOOTHING_TOLERANCE)
    text = "\n".join(report._smoothing_section(sm))
    assert ("drives: " in text) and (("**not converged**" in text) == (not verdict))
    assert ("plant.friction.velocity_scale = 1e-05" in text) == (not verdict)
