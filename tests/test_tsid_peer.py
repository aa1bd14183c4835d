"""TSID's torque-bounded QP (varigain.peers.tsid_qp), the peer of the report's side-by-side table.

TSID has no working wheel on PyPI (ci/install-tsid builds it); without it these tests skip,
unless VARIGAIN_REQUIRE_TSID=1 (as .ci/run sets), which makes a missing or broken tsid fail.
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from varigain import scenario
from varigain.app import checks, side_by_side
from varigain.control.gains import constant_gains
from varigain.control.room import drive_rows, torque_window
from varigain.errors import ConfigError
from varigain.peers.tsid_qp import TsidPeer
from varigain.sim.external import SteppedPlant, simulate_external
from varigain.sim.step import ControllerStep


def _tsid_works() -> str | None:
    try:
        from varigain.peers.tsid_qp import TsidStep

        exp = _paper()
        TsidStep(exp.robot, exp.task, exp.trajectory, np.full(3, 180.0), 0.9)
    except ConfigError as exc:
        return str(exc)
    return None


def _paper(*settings):
    doc, _ = scenario.load_document("paper")
    return scenario.build(scenario.apply_overrides(doc, list(settings)), only=["variable"])


WHY = _tsid_works()
if WHY is not None and os.environ.get("VARIGAIN_REQUIRE_TSID") != "1":
    pytest.skip(f"TSID does not work here: {WHY}", allow_module_level=True)


def test_tsid_works_where_it_is_required():
    assert WHY is None, WHY


def test_where_no_bound_binds_tsid_commands_the_constant_pd_inverse_dynamics():
    """TSID's QP with bounds that do not bind is the constant-gain law of eq. (4) without the
    impedance term: the same torque as varigain's ControllerStep at random states."""
    exp = _paper()
    robot = exp.robot
    kp = np.array([3.0, 2.0, 1.0])  # the path starts 0.3 m away: a stiff PD would bind
    peer = TsidPeer("tsid", kp, 0.9).stepper(robot, exp.trajectory, 1e-3, exp.q0)
    own = ControllerStep(robot, replace(exp.controllers[0], gains=constant_gains(kp)),
                         exp.trajectory, 1e-3, 1e6, exp.q0)  # fmt: skip
    rng = np.random.default_rng(3)
    compared = 0
    for k in range(50):
        t = 0.1 * k
        q = exp.q0 + rng.uniform(-0.05, 0.05, 3)
        qd = rng.uniform(-0.2, 0.2, 3)
        peer.step(t, q, qd, np.zeros(3))
        rows = drive_rows(robot)
        windows = np.array([torque_window(rows, 0.9, qd[j], j) for j in range(3)])
        if np.any(np.isclose(peer.tau, windows[:, 0]) | np.isclose(peer.tau, windows[:, 1])):
            continue  # a bound binds: the QP's torque is not the PD's
        tau = own.step(t, q, qd, np.zeros(3)).copy()
        # TSID's solution differs by about 6e-6 N m at any speed (measured at qd = 0 too):
        # its QP's regularisation, not the model
        assert np.allclose(peer.tau, tau, rtol=1e-6, atol=1e-5), (t, q, qd)
        compared += 1
    assert compared >= 40  # the bounds bind at few of these states


def test_the_qp_keeps_every_commanded_torque_inside_the_drives_windows():
    exp = _paper("simulation.horizon=3", "metrics.steady_start=2")
    peer = TsidPeer("tsid", np.full(3, 180.0), 0.9, model=exp.robot)
    res = simulate_external(SteppedPlant(exp.plant), exp.plant.robot, peer, exp.trajectory,
                            exp.q0, exp.settings, sensor=exp.plant.sensor)  # fmt: skip
    assert res.complete and not res.saturated.any()
    rows = drive_rows(exp.robot)
    for k in range(0, len(res.t), 7):
        for j in range(3):
            lo, hi = torque_window(rows, 0.9, res.qd[k, j], j)
            assert lo - 1e-9 <= res.tau_cmd[k, j] <= hi + 1e-9
    # the opening step asks more than the drives give: the bounds bind, and the QP still tracks
    gk = exp.robot.gear * exp.robot.drives.torque_constant
    assert np.abs(res.tau_cmd / gk).max() >= 0.9 * exp.robot.drives.current_limit.min() * 0.99
    assert np.abs(res.error[-1]).max() < 1e-3


def test_the_report_table_has_the_tsid_row():
    exp = _paper("simulation.horizon=6", "metrics.steady_start=4")
    peers = checks.peers_check(exp, lambda line: None)
    row = peers["tsid"]
    assert row["saturated_fraction"] == 0.0 and max(row["steady_rms_error_m"]) < 1e-3
    name = exp.controllers[0].name
    summary = {"controllers": {name: {"steady_rms_error_m": [1e-3] * 3,
                                      "saturated_fraction": 0.0}}}  # fmt: skip
    text = "\n".join(side_by_side.section(exp, summary, {}, {}, peers))
    assert "| TSID task-space QP, k_p = (180, 180, 180) |" in text


def test_a_sweeps_tsid_point_is_the_reports_tsid_row(tmp_path):
    """A point means the same thing wherever it runs: the store's row of a ``tsid`` point (a
    real sweep, beside a law of the scenario) holds the numbers of the report's peers check of
    the same scenario."""
    from varigain.app.cli import main
    from varigain.sweep import Store

    short = ["simulation.horizon=3", "metrics.steady_start=2"]
    out = tmp_path / "s"
    args = ["sweep", "paper", "--out", str(out), "--controller", "drives", "--controller", "tsid",
            "--grid", "plant.friction.coulomb_scale=0,0.03", "--workers", "1"]  # fmt: skip
    assert main([*args, *(x for s in short for x in ("--set", s))]) == 0
    df = Store(out).frame()
    assert sorted(df["controller"]) == ["drives", "drives", "tsid", "tsid"]
    assert set(df["status"]) == {"ok"}
    row = df[(df["controller"] == "tsid") & (df["plant.friction.coulomb_scale"] == 0.03)].iloc[0]
    exp = scenario.build(scenario.apply_overrides(scenario.load_document("paper")[0], short))
    peer = checks.peers_check(exp, lambda line: None)["tsid"]
    stored = [row[f"steady_rms_error_m_{i}"] for i in range(3)]
    assert stored == peer["steady_rms_error_m"]  # the same run, bit for bit
    assert row["saturated_fraction"] == peer["saturated_fraction"] == 0.0
    assert "| tsid |" in (out / "report.md").read_text()


def test_the_peers_check_apart_gives_the_rows_of_the_one_in_process():
    """varigain paper runs the peers check in a forked process (varigain.app.background) when
    it can: the same run, the same numbers bit for bit, the same lines."""
    from varigain.app.background import apart

    exp = _paper("simulation.horizon=2", "metrics.steady_start=1")
    here, there = [], []
    row = checks.peers_check(exp, here.append)["tsid"]
    forked = apart(checks.peers_check, exp, there.append).result()["tsid"]
    timing = ("simulation_wall_s", "real_time_factor")
    assert {k: v for k, v in forked.items() if k not in timing} == {
        k: v for k, v in row.items() if k not in timing
    }
    assert here == there
