"""The closed loop: integrator order, guards, results."""

from dataclasses import replace

import numpy as np
import pytest

from varigain.errors import ConfigError, ResultFileError, SimulationError
from varigain.sim.result import Result
from varigain.sim.simulate import record_bytes, record_shapes, simulate


def test_rk4_converges_at_fourth_order(paper):
    """Error of the joint trajectory against 64 steps per period, for 1, 2, 4, 8 steps.

    An order is a property of a smooth right-hand side, so the friction's sign is smoothed on
    a scale (1e-2 rad/s) the step resolves; the default's near-true sign is the next test's.
    Over 0.2 s: over longer horizons the closed loop's feedback (sharp in the rate error with
    v_0 = sqrt(k_max/k_p)) amplifies the differences between step sizes from sample to sample,
    and the fit measures that sensitivity instead (measured: order 2.5 over 1 s, 4.2 over
    0.2 s, where v_0 = 1 m/s gives 4.7 and 4.2).
    """
    plant = replace(paper.plant, friction=replace(paper.plant.friction, velocity_scale=1e-2))
    settings = replace(paper.settings, horizon=0.2)
    c = paper.controllers[1]
    ref = simulate(plant, c, paper.trajectory, paper.q0, replace(settings, plant_substeps=64))
    subs = np.array([1, 2, 4, 8])
    errs = [np.abs(simulate(plant, c, paper.trajectory, paper.q0,
                            replace(settings, plant_substeps=int(s))).q - ref.q).max()
            for s in subs]  # fmt: skip
    slope = np.polyfit(np.log(1.0 / subs), np.log(errs), 1)[0]
    assert 3.5 < slope < 6.0, (errs, slope)
    assert errs[0] < 1e-6  # 1 step per ms is accurate to below a micro-radian


def test_one_step_per_period_suffices_for_the_default_friction(paper):
    """With the default near-true Coulomb sign (v_s = 1e-4 rad/s) the switching is not resolved
    by the step, but the metrics are: 1 and 8 RK4 steps per period give the same steady errors
    to 1 % (measured: to four digits)."""
    from varigain.analysis.metrics import summary

    for c in paper.controllers:
        rms = [summary(simulate(paper.plant, c, paper.trajectory, paper.q0,
                                replace(paper.settings, plant_substeps=k)),
                       paper.steady_start)["steady_rms_error_m"] for k in (1, 8)]  # fmt: skip
        assert np.allclose(rms[0], rms[1], rtol=1e-2), (c.name, rms)


def test_joint_limit_guard_stops_and_keeps_the_partial_result(paper):
    plant = replace(paper.plant, friction=replace(paper.plant.friction, coulomb_scale=1.0))
    with pytest.raises(
        SimulationError, match=r"variable: a joint left its limits at t = 0\.\d+ s, q = \["
    ) as err:
        simulate(plant, paper.controllers[1], paper.trajectory, paper.q0, paper.settings)
    partial = err.value.result
    assert isinstance(partial, Result) and not partial.complete
    assert 0 < len(partial.t) < paper.settings.steps + 1
    assert (
        partial.q[-1, 0] > plant.robot.joint_limits[0, 1]
        or partial.q[-1, 0] < plant.robot.joint_limits[0, 0]
    )


def test_singularity_guard(paper):
    settings = replace(paper.settings, max_condition=2.0)
    with pytest.raises(SimulationError, match=r"near-singular \(condition number cond_F\(J\) = "
                       r"5.66 exceeds max_condition = 2\) at t = 0.0000 s"):  # fmt: skip
        simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, settings)


def test_result_round_trips_through_npz_and_csv(paper_runs, tmp_path):
    res = paper_runs["variable"]
    res.save(tmp_path / "v.npz")
    back = Result.load(tmp_path / "v.npz")
    assert back.equal(res) and back.controller == "variable" and back.complete
    res.to_csv(tmp_path / "v.csv")
    header = (tmp_path / "v.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t [s]" and "error_1 [m]" in header and "voltage_3 [V]" in header
    data = np.loadtxt(tmp_path / "v.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(res.t), len(header))
    assert np.allclose(
        data[:, header.index("error_1 [m]")], res.error[:, 0], rtol=1e-9, atol=1e-15
    )


def test_a_run_is_deterministic(paper, paper_runs):
    again = simulate(paper.plant, paper.controllers[1], paper.trajectory, paper.q0, paper.settings)
    assert again.equal(paper_runs["variable"])


def _foreign_npz(path):
    np.savez(path, t=np.zeros(3), other=np.ones(2))


def _truncated(path, source):
    data = source.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize(
    "make,why",
    [
        (lambda p, src: p.write_bytes(b""), "it is empty"),
        (_truncated, "it is not an intact npz archive"),
        (lambda p, src: p.write_bytes(b"\x80\x04garbage" * 50), "it is not an intact npz archive"),
        (lambda p, src: _foreign_npz(p), "it lacks meta, q, qd, x and more"),
        (lambda p, src: None, "No such file or directory"),
    ],
    ids=["empty", "truncated", "garbage", "foreign", "missing"],
)
def test_loading_a_bad_result_file_names_the_file_and_the_fault(paper_runs, tmp_path, make, why):
    good = tmp_path / "good.npz"
    paper_runs["variable"].save(good)
    path = tmp_path / "bad.npz"
    make(path, good)
    with pytest.raises(ResultFileError) as info:
        Result.load(path)
    text = str(info.value)
    assert text.startswith(f"{path} is not a readable varigain result: ") and why in text
    assert "allow_pickle" not in text and "pickle" not in text.lower()


def test_a_small_archive_that_would_expand_to_gigabytes_is_refused_unread(tmp_path):
    """A zip bomb: 200 MB of zeros in a member, a few hundred kB on disk, refused from the
    archive's directory before anything is decompressed."""
    import zipfile

    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z, z.open("q.npy", "w",
                                                                        force_zip64=True) as m:  # fmt: skip
        np.lib.format.write_array_header_1_0(
            m, {"descr": "<f8", "fortran_order": False, "shape": (25_000_000,)}
        )
        for _ in range(200):
            m.write(bytes(1 << 20))
    assert path.stat().st_size < 2e6
    with pytest.raises(ResultFileError, match=r"its members would expand to 210 MB from"):
        Result.load(path)


def test_a_result_whose_headers_are_not_numbers_is_refused_unread(tmp_path):
    path = tmp_path / "strings.npz"
    np.savez(path, q=np.array(["a", "b"]), meta=np.array("{}"))
    with pytest.raises(ResultFileError, match=r"its array q is <U1 of shape \(2,\)"):
        Result.load(path)


def test_a_result_with_arrays_of_different_lengths_is_refused(paper_runs, tmp_path):
    res = paper_runs["variable"]
    path = tmp_path / "odd.npz"
    res.save(path)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["q"] = arrays["q"][:10]
    np.savez(path, **arrays)
    with pytest.raises(ResultFileError, match=r"its arrays have different numbers of rows"):
        Result.load(path)


def test_memory_is_checked_against_the_budget_before_a_run(paper):
    from varigain.errors import ConfigError

    tiny = replace(paper.settings, max_memory_gb=0.001)
    need = f"{record_bytes(20001, 3, 3) / 1e9:.3g}"  # counted field by field below
    with pytest.raises(ConfigError, match=rf"a run of 20001 samples needs {need} GB for its"):
        simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, tiny)
    assert (
        record_bytes(20001, 3, 3)
        == sum(
            # a float record is laid out in 64-byte multiples (simulate._records)
            int(np.prod(s)) if k == "saturation" else 64 * -(-int(np.prod(s)) // 8)
            for k, s in record_shapes(20001, 3, 3).items()
        )
        + 2**21
    )


def test_an_exploding_state_is_reported_as_divergence(paper):
    contact = replace(paper.plant.contact, stiffness=1e12, height=0.561)
    with pytest.raises(
        SimulationError,
        match=r"the state diverged \(joint \d speed .* rad/s exceeds max_joint_speed = 1000 rad/s\)",
    ):
        simulate(replace(paper.plant, contact=contact), paper.controllers[0], paper.trajectory,
                 paper.q0, replace(paper.settings, horizon=0.1))  # fmt: skip


# -- the plant may differ from the controller's model ------------------------------------------
def test_zero_mismatch_is_the_shared_model_run_bit_for_bit(paper, paper_runs):
    same = paper.robot.with_mismatch(0.0, (0.0, 0.0, 0.0), [1.0, 1.0, 1.0])
    copy = replace(paper.robot, name="a copy")  # equal data, another object
    for real in (same, copy):
        res = simulate(replace(paper.plant, robot=replace(real, drives=paper.plant.robot.drives)),
                       replace(paper.controllers[1], model=paper.robot), paper.trajectory,
                       paper.q0, paper.settings)  # fmt: skip
        assert res.equal(paper_runs["variable"])


def test_a_payload_adds_its_weight_at_the_tool_and_changes_the_tracking(paper, paper_runs):
    from varigain.analysis.metrics import summary

    robot, p = paper.robot, 0.5
    heavy = robot.with_mismatch(p)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, 3)
        # g is the holding torque: a point mass at the tool adds -J^T (p g_vec)
        added = heavy.terms(q).g - robot.terms(q).g
        assert np.allclose(added, -robot.jacobian(q).T @ (p * robot.gravity_vector), atol=1e-12)
    assert heavy.mass[-1] == pytest.approx(robot.mass[-1] + p)
    res = simulate(replace(paper.plant, robot=replace(heavy, drives=paper.plant.robot.drives)),
                   paper.controllers[1], paper.trajectory, paper.q0, paper.settings)  # fmt: skip
    before = summary(paper_runs["variable"], paper.steady_start)["steady_rms_error_m"]
    after = summary(res, paper.steady_start)["steady_rms_error_m"]
    assert not np.allclose(before, after, rtol=1e-3), (before, after)


def test_link_mass_scale_scales_the_links_inertia(paper):
    robot = paper.robot
    heavier = robot.with_mismatch(link_mass_scale=[1.0, 1.3, 1.3])
    allx = robot.with_mismatch(link_mass_scale=[2.0, 2.0, 2.0])
    q = np.array([0.3, -0.4, 0.8])
    links = robot.terms(q).M - np.diag(robot.armature)
    assert np.allclose(allx.terms(q).M - np.diag(robot.armature), 2 * links, rtol=1e-12)
    assert np.allclose(allx.terms(q).g, 2 * robot.terms(q).g, rtol=1e-12)
    assert not np.allclose(heavier.terms(q).M, robot.terms(q).M)
    with pytest.raises(
        ConfigError,
        match=r"link_mass_scale must be 3 finite numbers > 0 \(at most 1e6\); got \[1.0, 0.0, 1.0\]",
    ):
        robot.with_mismatch(link_mass_scale=[1.0, 0.0, 1.0])


def test_a_mismatch_from_a_scenario_reaches_the_plant_only(tmp_path):
    from varigain import scenario

    doc = scenario.apply_overrides(scenario.load_document("paper")[0],
                                   ["plant.mismatch.payload=0.5",
                                    "plant.mismatch.payload_offset=[0, 0, 0.05]",
                                    "plant.mismatch.link_mass_scale=[1, 1, 1.1]"])  # fmt: skip
    exp = scenario.build(doc)
    assert exp.plant.robot.mass[-1] == pytest.approx(exp.robot.mass[-1] * 1.1 + 0.5)
    assert all(c.model is exp.robot for c in exp.controllers)
    plain = scenario.build(scenario.load_document("paper")[0])
    assert all(c.model is None for c in plain.controllers)  # no mismatch: the plant's robot
    with pytest.raises(
        ConfigError, match=r"plant.mismatch.payload: expected a finite number >= 0"
    ):
        scenario.build(scenario.apply_overrides(doc, ["plant.mismatch.payload=-1"]))


@pytest.mark.parametrize(
    ("position", "value", "message"),
    [
        (0, 42, "simulate(): plant must be a varigain.plant.plant.Plant; got int"),
        (
            1,
            "variable",
            "simulate(): controller must be a varigain.control.controller.Controller; got str",
        ),
        (2, None, "simulate(): trajectory must be a varigain.trajectories.Trajectory"),
        (3, "abc", "q0 and qd0 must be real numbers of shape (3,); got 'abc'"),
        (4, {}, "simulate(): settings must be a varigain.sim.settings.Settings; got dict"),
    ],
)
def test_simulate_refuses_wrong_types_with_config_error(paper, position, value, message):
    args = [paper.plant, paper.controllers[0], paper.trajectory, paper.q0, paper.settings]
    args[position] = value
    with pytest.raises(ConfigError) as info:
        simulate(*args)
    assert message in str(info.value)


@pytest.mark.parametrize("doc", [42, None, "paper", [1]])
def test_build_refuses_a_document_that_is_not_a_table(doc):
    from varigain import scenario

    with pytest.raises(ConfigError, match="scenario: expected a table"):
        scenario.build(doc)


@pytest.mark.parametrize("n", [3, 9, 30])
def test_the_memory_estimate_holds_what_the_loop_allocates_for_long_chains(n):
    """record_bytes (the budget check's estimate) is at least what a run's records take, for
    chains far longer than any shipped arm."""
    from varigain.sim.simulate import _records, record_bytes, record_shapes

    for samples, m in ((10, 3), (20_001, 3), (20_001, 6)):
        out = _records(record_shapes(samples, n, m))
        allocated = out["q"].base.nbytes + out["saturation"].nbytes
        assert record_bytes(samples, n, m) >= allocated, (n, samples, m)
