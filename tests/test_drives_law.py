"""The drives law (a_max = "drives", docs/modelling.md §9.2), computed from its own runs.

Every number compared here comes from simulations in this file (or the paper scenario's
shipped controllers run side by side), none from an earlier run.
"""

from dataclasses import replace

import numpy as np
import pytest
from room_lp import affine_torque, lp_room, windows

from varigain import scenario
from varigain.analysis.metrics import lyapunov_increase, summary
from varigain.control import law
from varigain.control.room import DriveRoom
from varigain.errors import ConfigError
from varigain.sim.simulate import simulate
from varigain.sim.step import ControllerStep


@pytest.fixture(scope="module")
def drives_paper():
    """The paper scenario with its three controllers: constant, the paper's a_max, drives."""
    doc, _ = scenario.load_document("paper")
    return scenario.build(doc, only=["constant", "variable", "drives"])


def _controller(exp, name):
    return next(c for c in exp.controllers if c.name == name)


def _run(exp, name, coulomb=None, plant=None, **settings):
    c = _controller(exp, name)
    p = exp.plant if plant is None else plant
    if coulomb is not None:
        p = replace(p, friction=replace(p.friction, coulomb_scale=coulomb))
    return simulate(p, c, exp.trajectory, exp.q0, replace(exp.settings, **settings))


@pytest.fixture(scope="module")
def nominal(drives_paper):
    return {n: _run(drives_paper, n) for n in ("constant", "variable", "drives")}


def _commanded(robot, res):
    """The commanded current and voltage, from the drive equations (not the kernels)."""
    d = robot.drives
    gk = robot.gear * d.torque_constant
    i = res.tau_cmd / gk
    return np.abs(i) / d.current_limit, np.abs(d.resistance * i + gk * res.qd) / d.voltage_limit


def test_on_the_paper_run_it_never_saturates_and_tracks_at_least_as_well_as_the_paper_law(
    drives_paper, nominal
):
    """Issue criterion: 0 saturated samples, steady RMS at most the paper's a_max's per axis."""
    s = {n: summary(r, drives_paper.steady_start) for n, r in nominal.items()}
    assert nominal["drives"].complete
    assert not nominal["drives"].saturated.any()
    assert np.all(np.array(s["drives"]["steady_rms_error_m"])
                  <= np.array(s["variable"]["steady_rms_error_m"]))  # fmt: skip
    assert np.all(np.array(s["drives"]["steady_rms_error_m"])
                  < np.array(s["constant"]["steady_rms_error_m"]) / 3)  # fmt: skip


def test_no_commanded_current_or_voltage_exceeds_the_utilisation(drives_paper, nominal):
    """In the nominal run and with 0.1 and 0.2 of the data sheet's Coulomb friction: the
    command itself, not only what the drives deliver, stays within utilisation x limit."""
    u = _controller(drives_paper, "drives").room.utilisation
    runs = [nominal["drives"]] + [_run(drives_paper, "drives", coulomb=c) for c in (0.1, 0.2)]
    for res in runs:
        assert res.complete and not res.saturated.any()
        current, voltage = _commanded(drives_paper.robot, res)
        assert current.max() <= u * (1 + 1e-9) and voltage.max() <= u * (1 + 1e-9)
        k_star = (np.sqrt(1 + res.room) - 1) ** 2
        assert np.all(k_star > 1e-3)  # the floor never bound: the room held every sample


def test_with_a_tenth_of_the_data_sheet_friction_x_stays_within_2_5_mm(drives_paper):
    """Issue criterion: steady RMS on x at most 2.5 mm at coulomb_scale 0.1, where the paper's
    law loses its advantage; the comparison is with both other laws in the same runs."""
    rms = {n: summary(_run(drives_paper, n, coulomb=0.1), drives_paper.steady_start)
           ["steady_rms_error_m"] for n in ("constant", "variable", "drives")}  # fmt: skip
    assert rms["drives"][0] <= 2.5e-3
    assert rms["drives"][0] < rms["variable"][0] / 3 and rms["drives"][0] < rms["constant"][0] / 3


def test_kmax_follows_the_room_down_at_once_and_rises_only_after_the_dwell(drives_paper):
    """The rule of §9.2 on the recorded k_max and room, with a small budget that runs out."""
    c = _controller(drives_paper, "drives")
    budget = 1.0
    room = replace(c.room, rise_budget=budget)
    res = simulate(drives_paper.plant, replace(c, room=room), drives_paper.trajectory,
                   drives_paper.q0, drives_paper.settings)  # fmt: skip
    k, target = res.kmax, np.maximum((np.sqrt(1 + res.room) - 1) ** 2, room.floor)
    assert np.all(k <= target * (1 + 1e-12))  # never above what the room gives
    assert np.allclose(k[0], target[0], rtol=1e-12)  # the first sample takes k* at once
    falls = target[1:] <= k[:-1]
    assert np.allclose(k[1:][falls], target[1:][falls], rtol=1e-12)  # down at once
    rises = np.log(k[1:] / k[:-1])
    used = np.cumsum(np.maximum(rises, 0), axis=0)  # per axis
    assert np.all(used[-1] <= budget * (1 + 1e-12))
    assert np.all(used[-1] >= 0.999 * budget)  # every axis spent its budget ...
    for axis in range(k.shape[1]):
        spent = np.flatnonzero(used[:, axis] >= 0.999 * budget)[0]
        assert np.all(rises[spent + 1 :, axis] <= 1e-15)  # ... and then k_max only falls
    dwell = int(round(room.dwell / drives_paper.settings.control_period))
    for step, axis in zip(*np.nonzero(rises > 0), strict=True):
        # a rise follows `dwell` samples in which k* stayed above (1 + delta) k_max
        j = step + 1
        assert j >= dwell
        assert np.all(target[j - dwell + 1 : j + 1, axis] > (1 + room.rise) * k[j - 1, axis])


@pytest.mark.parametrize("observer", [0.0, 30.0])
def test_with_the_model_exact_x_tilde_converges_and_v_rises_only_with_kmax(drives_paper, observer):
    """Proposition 1 with a time-varying k_max (§9.2): V_{k+1} <= rho_k^2 V_k up to the
    hold's residual, which stays inside the envelope 1e-6 V(0) (dt / 1 ms)^2, with and
    without the disturbance observer (whose estimate is then the hold's residual alone)."""
    plant = drives_paper.plant
    exact = replace(plant, friction=replace(plant.friction, coulomb_scale=0.0),
                    drive_limits=False)  # fmt: skip
    c = _controller(drives_paper, "drives")
    c = replace(c, room=replace(c.room, observer=observer))
    for dt in (2e-3, 1e-3, 5e-4):
        res = simulate(exact, c, drives_paper.trajectory, drives_paper.q0,
                       replace(drives_paper.settings, control_period=dt, horizon=5.0))  # fmt: skip
        v0 = res.lyapunov[0]
        assert np.diff(res.lyapunov).max() > 1e-3 * v0  # V does rise with k_max ...
        assert lyapunov_increase(res) <= 1e-6 * v0 * (dt / 1e-3) ** 2  # ... and only with it
        assert np.abs(res.error[res.t >= 4.0]).max() < 1e-6 * dt / 1e-3


@pytest.mark.parametrize(("coulomb", "payload"), [(0.0, 2.0), (0.2, 2.0), (0.2, 0.0), (0.1, 1.0)])
def test_an_unknown_payload_and_friction_are_held_without_saturating(
    drives_paper, coulomb, payload
):
    """The robustness study's corners (its issue criteria): with its disturbance observer the
    drives law never saturates, stays within the joint limits (the guard is on: the run
    completes) and tracks better than the constant PD on every axis, in the same cells."""
    doc, _ = scenario.load_document("paper")
    doc["plant"]["mismatch"] = {"payload": payload}  # the controllers' model does not know it
    exp = scenario.build(doc, only=["constant", "drives"])
    assert payload == 0 or _controller(exp, "drives").model is not None  # the nominal robot
    runs = {n: _run(exp, n, coulomb=coulomb) for n in ("constant", "drives")}
    assert runs["drives"].complete and not runs["drives"].saturated.any()
    rms = {n: summary(r, exp.steady_start)["steady_rms_error_m"] for n, r in runs.items()}
    assert np.all(np.array(rms["drives"]) < np.array(rms["constant"]))


def test_the_room_the_step_computes_equals_a_linear_programme(drives_paper):
    """At 200 and more random states through ControllerStep (the loop's own law): the recorded
    room is the LP's largest box around the recorded xdd_o, with B and h from the robot's
    terms in NumPy; then the torque it commands is B a + h exactly."""
    robot = drives_paper.robot
    c = _controller(drives_paper, "drives")
    step = ControllerStep(robot, c, drives_paper.trajectory, drives_paper.settings.control_period)
    rng = np.random.default_rng(3)
    u, checked = c.room.utilisation, 0
    while checked < 220:
        q = drives_paper.q0 + rng.uniform(-0.4, 0.4, 3)
        qd, f = rng.uniform(-1.5, 1.5, 3), rng.uniform(-20, 20, 3)
        if np.linalg.cond(robot.jacobian(q)) > 50:  # away from the damped inverse's onset
            continue
        step.reset()
        tau = step.step(rng.uniform(0, 20), q, qd, f).copy()
        B, h = affine_torque(robot, q, qd, f)
        lo, hi = windows(robot, qd, u)
        lp = lp_room(B, B @ step.cart[law.XDDO] + h, np.ones(3), lo, hi)
        s = step.cart[law.ROOM, 0]
        if s >= 0:
            assert lp.status == 0 and lp.x[0] == pytest.approx(s, rel=1e-9, abs=1e-12)
        else:
            assert lp.status == 2
        a = step.cart[law.ACC]
        assert np.allclose(tau, B @ a + h, rtol=1e-10, atol=1e-10 * np.abs(tau).max())
        checked += 1


def test_the_step_reproduces_the_drives_loop(drives_paper, nominal):
    """ControllerStep carries k_max and its rule's state from call to call as the loop does."""
    res = nominal["drives"]
    c = _controller(drives_paper, "drives")
    step = ControllerStep(drives_paper.robot, c, drives_paper.trajectory,
                          drives_paper.settings.control_period)  # fmt: skip
    for k in range(2000):
        tau = step.step(res.t[k], res.q[k], res.qd[k], res.force[k])
        assert np.abs(tau - res.tau_cmd[k]).max() <= 1e-9 * np.abs(res.tau_cmd[k]).max(), k
    assert np.allclose(step.cart[law.KMAX], res.kmax[1999], rtol=1e-12)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("kmax", [1.0, 1.0, 1.0], "kmax does not apply with a_max = 'drives'"),
        ("velocity_scale", [1.0, 1.0, 1.0], "velocity_scale does not apply"),
    ],
)
def test_the_scenario_refuses_what_the_drives_law_sets_itself(key, value, message):
    doc, _ = scenario.load_document("paper")
    doc["controllers"]["drives"][key] = value
    with pytest.raises(ConfigError, match=message):
        scenario.build(doc, only=["drives"])


def test_drives_law_keys_need_a_max_drives():
    doc, _ = scenario.load_document("paper")
    doc["controllers"]["variable"]["kmax_cap"] = [1.0, 1.0, 1.0]
    with pytest.raises(ConfigError, match=r"controllers\.variable\.kmax_cap applies to a_max"):
        scenario.build(doc, only=["variable"])


@pytest.mark.parametrize(
    ("field", "value"), [("floor", 0.0), ("dwell", -1.0), ("rise_budget", np.inf),
                         ("utilisation", 1.5)]
)  # fmt: skip
def test_drive_room_refuses_bad_parameters_by_name(field, value):
    with pytest.raises(ConfigError, match=field):
        DriveRoom(np.ones(3), np.full(3, np.inf), **{field: value})


def test_polishing_through_the_shipped_sensor_holds_10_n_without_chatter():
    """The polish scenario's issue criteria, computed from its runs: the drives law's
    normal-force error and path error at most the constant law's, no saturated sample, and at
    most twice the target after the first contact (docs/modelling.md §6.1)."""
    doc, _ = scenario.load_document("polish")
    exp = scenario.build(doc, only=["constant", "drives"])
    n, target = exp.plant.contact.normal, 10.0
    s, runs = {}, {}
    for name in ("constant", "drives"):
        runs[name] = _run(exp, name)
        s[name] = exp.summary(runs[name], _controller(exp, name))
    assert not runs["drives"].saturated.any()
    assert s["drives"]["normal_force_error_rms_N"] <= s["constant"]["normal_force_error_rms_N"]
    assert np.all(np.array(s["drives"]["steady_rms_path_error_m"])
                  <= np.array(s["constant"]["steady_rms_path_error_m"]))  # fmt: skip
    pressing = -(runs["drives"].force @ n)  # what the tool exerts, along the inward normal
    first = np.flatnonzero(pressing > 0)[0]
    assert pressing[first:].max() <= 2 * target
    assert s["drives"]["contact_losses"] == 0


def test_a_controller_may_carry_its_own_impedance_matrices():
    doc, _ = scenario.load_document("polish")
    exp = scenario.build(doc, only=["constant", "drives"])
    assert np.allclose(np.diag(_controller(exp, "drives").impedance.damping), [100, 100, 300])
    assert np.allclose(np.diag(_controller(exp, "constant").impedance.damping), [100, 100, 10])
    doc["controllers"]["drives"]["impedance"]["damping"] = [100.0, 100.0, -1.0]
    with pytest.raises(ConfigError, match=r"controllers\.drives\.impedance: impedance damping B"):
        scenario.build(doc, only=["drives"])
    doc["controllers"]["drives"]["impedance"] = {"normal_force": 5.0}  # the scenario's alone
    with pytest.raises(ConfigError, match=r"unknown key 'controllers\.drives\.impedance\."):
        scenario.build(doc, only=["drives"])


def test_the_panda_with_torque_limited_drives_never_saturates_and_tracks_as_well():
    """The Panda's URDF gives effort limits only: constant windows, the same law."""
    doc, _ = scenario.load_document("panda")
    exp = scenario.build(doc, only=["variable", "drives"])
    runs = {n: _run(exp, n) for n in ("variable", "drives")}
    assert exp.robot.drives.torque_only
    assert runs["drives"].complete and not runs["drives"].saturated.any()
    rms = {n: summary(r, exp.steady_start)["steady_rms_error_m"] for n, r in runs.items()}
    assert np.all(np.array(rms["drives"]) <= np.array(rms["variable"]))


def test_no_sample_of_the_robustness_study_commands_more_than_the_utilisation():
    """Every run of the robustness study's grid (Coulomb 0-0.2 x unknown payload 0-2 kg),
    every sample: the command itself within utilisation x the current and voltage limits of
    the controller's model, with the drives seeing the speeds of the real (mismatched) arm."""
    doc, _ = scenario.load_document("paper")
    checked = 0
    for payload in (0.0, 0.5, 1.0, 1.5, 2.0):
        doc["plant"]["mismatch"] = {"payload": payload}
        exp = scenario.build(doc, only=["drives"])
        c = _controller(exp, "drives")
        for coulomb in np.linspace(0.0, 0.2, 11):
            res = _run(exp, "drives", coulomb=float(coulomb))
            assert res.complete, (payload, coulomb, res.message)
            current, voltage = _commanded(exp.robot, res)  # the model's drives, as given
            u = c.room.utilisation
            assert current.max() <= u * (1 + 1e-9) and voltage.max() <= u * (1 + 1e-9)
            assert not res.saturated.any()
            checked += 1
    assert checked == 55


def test_the_room_the_loop_recorded_equals_a_linear_programme(drives_paper, nominal):
    """The loop's own record: at 200 samples of the paper run, the recorded room is the LP's
    largest box around the recorded xdd_o - d^, with B and h from the recorded state."""
    res = nominal["drives"]
    robot = drives_paper.robot
    u = _controller(drives_paper, "drives").room.utilisation
    for k in np.linspace(1, len(res.t) - 1, 200).astype(int):
        qd = res.qd[k]
        B, h = affine_torque(robot, res.q[k], qd, res.force_sensed[k])
        t = B @ (res.xdd_ref[k] - res.disturbance[k]) + h
        lo, hi = windows(robot, qd, u)
        spread = np.abs(B).sum(axis=1)
        s_np = np.min(np.minimum(hi - t, t - lo) / spread)
        lp = lp_room(B, t, np.ones(3), lo, hi)
        assert lp.status == 0 and lp.x[0] == pytest.approx(res.room[k, 0], rel=1e-7)
        assert s_np == pytest.approx(res.room[k, 0], rel=1e-9)


def _fast_paper(governor):
    """The paper's path at 8 rad/s: its own acceleration (3.2 m/s^2) and speed ask more than
    the drives give on some stretches, so the reference alone does not fit there."""
    doc, _ = scenario.load_document("paper")
    doc = scenario.apply_overrides(doc, ["trajectory.frequency=8", "simulation.horizon=8",
                                         "metrics.steady_start=4",
                                         f"controllers.drives.governor={governor}"])  # fmt: skip
    return scenario.build(doc, only=["drives"])


@pytest.fixture(scope="module")
def fast_runs():
    runs = {}
    for governor in ("true", "false"):
        exp = _fast_paper(governor)
        c = exp.controllers[0]
        runs[governor] = (exp, simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings))
    return runs


def test_without_the_governor_the_metrics_say_how_often_and_by_how_much_it_did_not_fit(
    fast_runs,
):
    exp, res = fast_runs["false"]
    d = exp.summary(res, exp.controllers[0])["drives_law"]
    assert d["room_negative_samples"] > 100 and min(d["room_min_m_s2"]) < -1.0
    assert res.saturated.any() and d["time_lost_s"] == 0.0 and d["governed_samples"] == 0


def test_the_governor_slows_the_reference_so_that_it_fits_and_reports_the_time_lost(fast_runs):
    exp, res = fast_runs["true"]
    s = exp.summary(res, exp.controllers[0])
    d = s["drives_law"]
    assert res.complete and not res.saturated.any()
    assert d["room_negative_samples"] == 0 and d["governed_samples"] > 0
    assert 0.0 < d["time_lost_s"] < 0.5 * exp.settings.horizon
    # the recorded reference is the path on the governor's clock, tau = t - lag, and the lag
    # never decreases
    lag = res.time_lost[:, 0]
    assert np.all(np.diff(lag) >= 0) and lag[-1] == d["time_lost_s"]
    for k in range(0, len(res.t), 97):
        x, _, _ = exp.trajectory.at(res.t[k] - lag[k])
        assert np.allclose(res.x_des[k], x, rtol=0, atol=1e-15)
    # and the law tracks that slower reference closely
    assert max(s["steady_rms_error_m"]) < 1e-3


def test_the_step_reproduces_the_governed_loop(fast_runs):
    exp, res = fast_runs["true"]
    c = exp.controllers[0]
    step = ControllerStep(exp.robot, c, exp.trajectory, exp.settings.control_period)
    start = int(np.argmax(np.diff(res.time_lost[:, 0]) > 0))  # the governor's first sample
    for k in range(start + 1500):
        tau = step.step(res.t[k], res.q[k], res.qd[k], res.force_sensed[k])
        assert np.abs(tau - res.tau_cmd[k]).max() <= 1e-9 * np.abs(res.tau_cmd[k]).max(), k
    assert np.allclose(step.cart[law.LAG], res.time_lost[start + 1499], rtol=1e-12)
