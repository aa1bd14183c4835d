"""The design's parts: interval enclosures are sound, the torque bound is the box's worst vertex,
and the region holds the states the loop visits."""

import copy
import itertools
import json
import os
from pathlib import Path

import numpy as np
import pytest

from varigain.design import bounds
from varigain.design.interval import Interval, next_down, next_up
from varigain.design.region import build_region
from varigain.output import folders
from varigain.robots import planar2, puma560
from varigain.sim.simulate import simulate

ROBOTS = {"puma560": puma560(), "planar2": planar2()}


def test_interval_sine_and_cosine_enclose_the_functions_over_their_intervals():
    rng = np.random.default_rng(2)
    lo = rng.uniform(-10.0, 10.0, 2000)
    hi = lo + rng.uniform(0.0, 4.0, 2000) ** 2
    s, c = Interval(lo, hi).sincos()
    for t in np.linspace(0.0, 1.0, 41):
        x = lo + t * (hi - lo)
        assert np.all((s.lo <= np.sin(x)) & (np.sin(x) <= s.hi))
        assert np.all((c.lo <= np.cos(x)) & (np.cos(x) <= c.hi))


def test_the_outward_steps_are_numpys_nextafter_bit_for_bit():
    """The certificate's rounding steps by bit patterns: every class of float64 (both zeros,
    subnormals, the largest finite, infinities, NaN) and random patterns give NumPy's."""
    big, tiny = np.finfo(float).max, np.finfo(float).tiny
    special = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, tiny, -tiny, 0.5, -0.5,
                        1.0, -1.0, big, -big, np.inf, -np.inf, np.nan, -np.nan])  # fmt: skip
    patterns = np.random.default_rng(7).integers(-(2**63), 2**63 - 1, 100_000, dtype=np.int64)
    for x in (special, patterns.view(np.float64), special[::-1].copy()):
        with np.errstate(over="ignore", invalid="ignore"):
            for mine, toward in ((next_down, -np.inf), (next_up, np.inf)):
                got, want = mine(x), np.nextafter(x, toward)
                assert np.array_equal(got, want, equal_nan=True)
                assert np.array_equal(np.signbit(got), np.signbit(want))  # -0.0 is not 0.0
    assert next_down(1.0) == np.nextafter(1.0, -np.inf)  # a scalar takes NumPy's own


@pytest.mark.parametrize("name", ROBOTS)
def test_the_velocity_patterns_in_one_pass_give_each_patterns_own_bounds(name):
    """_outputs runs every velocity pattern in one pass of the kernel: the bounds of each box
    are the bits a pass of that pattern alone gives."""
    robot = ROBOTS[name]
    n = robot.dof
    rng = np.random.default_rng(5)
    centre = rng.uniform(-1.2, 1.2, (7, n))
    half = rng.uniform(1e-3, 5e-2, (7, n))
    boxes = np.stack([centre - half, centre + half], axis=2)
    together = bounds._outputs(robot, boxes)
    patterns = bounds._patterns(n)
    assert len(together) == len(patterns) == 1 + n * (n + 1) // 2
    for v, got in zip(patterns, together, strict=True):
        qb, qc, qd = (np.empty(n, dtype=object) for _ in range(3))
        for j in range(n):
            seed = tuple(Interval(np.ones(len(boxes))) if a == j else None for a in range(n))
            qb[j] = bounds.Dual(Interval(boxes[:, j, 0], boxes[:, j, 1]), seed)
            qc[j] = Interval(boxes[:, j].mean(axis=1))
            qd[j] = Interval(np.full(len(boxes), v[j]))
        over, at = bounds._run_twin(robot, qb, qd), bounds._run_twin(robot, qc, qd)
        for key in ("M", "c", "g", "p", "J", "jdqd"):
            for idx in np.ndindex(getattr(got, key).shape):
                mine, a, c = getattr(got, key)[idx], getattr(over, key)[idx], getattr(at, key)[idx]
                for part, alone in ((mine.hull, None), (mine.at, c)):
                    if alone is None:  # the hull of the pattern's own pass
                        alone = bounds.MeanValue.of(
                            a, c, 0.5 * (boxes[:, :, 1] - boxes[:, :, 0])
                        ).hull
                    alone = Interval._of(alone)
                    assert np.array_equal(
                        np.broadcast_to(part.lo, (len(boxes),)),
                        np.broadcast_to(alone.lo, (len(boxes),)),
                    )
                    assert np.array_equal(
                        np.broadcast_to(part.hi, (len(boxes),)),
                        np.broadcast_to(alone.hi, (len(boxes),)),
                    )


@pytest.mark.parametrize("name", ROBOTS)
def test_the_enclosures_hold_every_state_of_their_boxes(name):
    """Random small boxes: the demand at random states inside (speeds at the box's bound,
    any signs) never exceeds the box's enclosure, and the enclosure is not vacuous."""
    robot = ROBOTS[name]
    n = robot.dof
    rng = np.random.default_rng(4)
    centre = rng.uniform(-1.2, 1.2, (30, n)) + np.array([0.0, 0.5, 0.8][:n])
    half = rng.uniform(1e-3, 2e-2, (30, n))
    boxes = np.stack([centre - half, centre + half], axis=2)
    qd_max = rng.uniform(0.1, 1.5, (30, n))
    enc = bounds.enclosed(robot, boxes, qd_max)
    ok = ~enc.singular
    assert ok.sum() >= 15  # random boxes near the PUMA's elbow singularity are refused
    tight = 0
    for k in np.flatnonzero(ok):
        q = boxes[k, :, 0] + rng.uniform(0.0, 1.0, (20, n)) * (2 * half[k])
        qd = rng.choice([-1.0, 1.0], (20, n)) * qd_max[k] * rng.uniform(0.5, 1.0, (20, n))
        d = bounds.sampled(robot, q, qd)
        assert np.all(d.B <= enc.B[k] * (1 + 1e-12))
        assert np.all(d.b <= enc.b[k] * (1 + 1e-12) + 1e-12)
        assert np.all(d.JT <= enc.JT[k] * (1 + 1e-12))
        conds = [np.linalg.cond(robot.jacobian(qk)) for qk in q]
        if max(conds) < 50:  # small boxes away from a singularity: tight to within a factor
            assert enc.B[k].max() < 10 * d.B.max()
            tight += 1
    assert tight >= 10


@pytest.mark.parametrize("name", ROBOTS)
def test_the_torque_bound_is_the_worst_vertex_of_the_acceleration_box(name):
    """sum_j |B_ij| a_max,j + |b_i| equals the largest |tau_i| over the 2^m vertices of the box
    |a_j| <= a_max,j, the law's torque computed directly (brute force), with f_m = 0."""
    robot = ROBOTS[name]
    n = robot.dof
    rng = np.random.default_rng(9)
    a_max = rng.uniform(0.5, 5.0, n)
    for _ in range(50):
        q = rng.uniform(-1.0, 1.0, n) + np.array([0.0, 0.5, 0.8][:n])
        qd = rng.uniform(-1.0, 1.0, n)
        t = robot.terms(q, qd)
        if np.linalg.cond(t.J) > 1e4:
            continue
        tau = [t.M @ np.linalg.solve(t.J, np.array(v) * a_max - t.jdqd) + t.c + t.g
               for v in itertools.product([-1.0, 1.0], repeat=n)]  # fmt: skip
        brute = np.abs(np.array(tau)).max(axis=0)
        d = bounds.sampled(robot, q[None], qd[None])
        formula = d.B[0] @ a_max + d.b[0]
        # the vertex that aligns with sign(b_i) attains the bound exactly
        assert np.allclose(brute, formula, rtol=1e-12)


def test_the_region_holds_the_paper_run(paper):
    """The region of the paper's path (margin 3 cm, speeds from the run itself) holds every
    state of the variable-gain run: positions in a box, speeds within that box's bound."""
    c = next(c for c in paper.controllers if c.name == "variable")
    res = simulate(paper.plant, c, paper.trajectory, paper.q0, paper.settings)
    start = paper.start
    region = build_region(paper.robot, paper.trajectory, start, paper.settings.horizon,
                          "right", "up", 0.03, None, (res.q, res.qd))  # fmt: skip
    assert region.holds(res.q, res.qd).all()
    assert region.contains(region.q_samples).all() and region.coverage_points > 1000


def _design_cli(tmp_path, *extra):
    from varigain.app.cli import main

    out = tmp_path / "design"
    code = main(["design", "planar", "--out", str(out), "--set", "design.max_boxes=4000",
                 *extra])  # fmt: skip
    return code, out


def test_with_the_designed_a_max_the_planar_arm_never_saturates_and_stays_certified(tmp_path):
    """The claim of the design, by simulation: with the certified a_max the variable law
    saturates no drive, every joint's simulated peak current and voltage are at or below the
    certified worst case, and the run stayed inside the region the certificate covers."""
    import json

    code, out = _design_cli(tmp_path)
    assert code == 0
    d = json.loads((out / "design.json").read_text())
    check = d["check"]
    assert check["states_inside_region"] == 1.0  # else the certificate would not cover it
    assert not check["saturated"]
    assert check["current_within_certified"] and check["voltage_within_certified"]
    assert 0 < d["scale"]["certified"] <= d["scale"]["sampled"]  # a certificate is a bound
    assert all(a > x for a, x in zip(d["a_max_m_s2"], d["xdd0_m_s2"], strict=True))
    # the certified worst case holds what the run drew, and the limits hold the certificate
    limits = ROBOTS["planar2"].drives.current_limit * d["spec"]["utilisation"]
    assert np.all(np.array(d["current_A"]["certified"]) <= limits * (1 + 1e-9))
    assert np.all(np.array(check["peak_current_A"]) <= np.array(d["current_A"]["certified"]))
    assert {p.name for p in out.iterdir()} >= {
        "design.json",
        "design.md",
        "utilisation.png",
        "design.html",
        "replay.html",
    }


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("design.margin=0.9", "design.margin must be in (0, 0.5] m; got 0.9"),
        ("design.utilisation=1.5", "design.utilisation must be in (0, 1]; got 1.5"),
        ("design.utilisation=0.01", "cannot hold the robot over the region"),
    ],
)
def test_a_design_that_cannot_be_made_is_exit_2_naming_the_key(tmp_path, capsys, setting,
                                                                message):  # fmt: skip
    code, out = _design_cli(tmp_path, "--set", setting)
    assert code == 2 and not out.exists()
    assert message in capsys.readouterr().err


def test_a_folder_of_yours_is_refused_before_anything_is_designed(tmp_path, capsys):
    from varigain.app.cli import main

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    code = main(["design", "planar", "--out", str(mine), "--force"])
    assert code == 2 and (mine / "notes.txt").read_text() == "keep"
    err = capsys.readouterr()
    assert "not a varigain results folder" in err.err and "search" not in err.out


@pytest.mark.parametrize("seed", range(20))
def test_the_design_claim_holds_on_perturbed_planar_scenarios(seed):
    """Randomly moved start and path centre, another friction level in the plant and a
    friction allowance in the design: the design's own check by simulation must pass, and a
    run that leaves the region fails here by name (the certificate would not cover it)
    rather than passing."""
    from varigain import scenario
    from varigain.app import design_job

    rng = np.random.default_rng(100 + seed)
    start = np.array([1.2, 0.0]) + rng.uniform(-0.05, 0.05, 2)
    centre = np.array([1.0, 0.5]) + rng.uniform(-0.05, 0.05, 2)
    doc, _ = scenario.load_document("planar")
    doc = scenario.apply_overrides(doc, [
        f"robot.start=[{start[0]}, {start[1]}]", f"trajectory.centre=[{centre[0]}, {centre[1]}]",
        f"plant.friction.coulomb_scale={rng.uniform(0.05, 0.15)}", "design.max_boxes=3000",
        f"design.friction_allowance={rng.uniform(0.0, 2.0)}",
        "simulation.horizon=6.0", "metrics.steady_start=3.0",
    ])  # fmt: skip
    d, check, _ = design_job.run_design(scenario.build(doc), None, lambda _: None)
    assert check["states_inside_region"] == 1.0, (
        f"the run left the region at t = {check['first_outside_s']} s: not covered"
    )
    assert not check["saturated"]
    assert check["current_within_certified"] and check["voltage_within_certified"]
    assert 0 < d.scale <= d.sampled_scale


def test_the_paper_report_designs_a_max_and_the_claim_holds_on_the_puma(tmp_path):
    """varigain paper (its checks on): the variable law's a_max designed from the drives on the
    paper's own scenario (its [design] table: a 1 cm margin). The design certifies a positive
    margin above xdd_0; its run saturates no drive, stays inside the region and draws at most
    the certified worst case; the paper's own a_max is judged on the same boxes, its certified
    worst case at or above what its sampled states need; the report shows all of it."""
    from varigain import scenario
    from varigain.app import auto_design
    from varigain.app.cli import main

    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "## a_max designed from the drives" in report
    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["constant", "variable"])
    d = auto_design.designed_check(exp, "variable", lambda _: None)["variable"]
    assert d["cached"]  # the report's own design, from the cache
    check = d["check"]
    assert check["states_inside_region"] == 1.0, f"left the region at {check['first_outside_s']}"
    assert not check["saturated"] and d["run"]["saturated_fraction"] == 0.0
    assert check["current_within_certified"] and check["voltage_within_certified"]
    assert np.all(np.array(d["run"]["peak_current_A"]) <= d["current_A"]["certified"])
    assert 0 < d["scale"]["used"] <= d["scale"]["certified"] * (1 + 1e-12)
    assert d["scale"]["certified"] <= d["scale"]["sampled"]
    assert all(a > x for a, x in zip(d["a_max_m_s2"], d["xdd0_m_s2"], strict=True))
    limits = ROBOTS["puma560"].drives.current_limit * d["spec"]["utilisation"]
    assert np.all(np.array(d["current_A"]["certified"]) <= limits * (1 + 1e-9))
    given = d["given"]["variable"]
    assert given["a_max_m_s2"] == [1.5, 10.0, 10.0]
    assert np.all(np.array(given["current_A"]["certified"]) >= given["current_A"]["sampled"])
    designed = ", ".join(f"{v:.3g}" for v in d["a_max_m_s2"])
    assert f"| designed: ({designed}) |" in report
    assert "| variable (the scenario's): (1.5, 10, 10) |" in report
    assert len(d["sweep"]["coulomb_scales"]) == len(exp.sweep_scales)
    # the same report's side-by-side table: TSID's row where tsid works (.ci/run builds it)
    side = report.split("## The laws side by side")[1].split("\n## ")[0]
    if os.environ.get("VARIGAIN_REQUIRE_TSID") == "1":
        assert "| TSID task-space QP, k_p = (180, 180, 180) |" in side
    else:
        assert "| TSID task-space QP" in side or "TSID's QP (the torque-bounded peer):" in side


def _auto_planar(tmp_path, a_max='"auto"', extra=""):
    from varigain import scenario

    text = scenario.embedded_text("planar").replace("a_max = [3.0, 3.0]", f"a_max = {a_max}")
    assert f"a_max = {a_max}" in text
    f = tmp_path / "auto.toml"
    f.write_text(text.replace('name = "planar"', 'name = "auto"')
                 + f"\n[design]\nmax_boxes = 3000\n{extra}")  # fmt: skip
    return f


def test_an_auto_a_max_is_designed_before_the_run_cached_and_reported(tmp_path, capsys,
                                                                     monkeypatch):  # fmt: skip
    """a_max = "auto": the run designs it (the report shows the design and builds k_max from
    it), a second run takes it from the cache, and `scenario check` validates the file without
    designing anything."""
    from varigain.app import auto_design
    from varigain.app.cli import main

    # a cache of this test's own: in the session's, another test's planar design could be the
    # first two-axis record found below (it was, once, on a clean clone)
    monkeypatch.setenv("VARIGAIN_DESIGN_CACHE", str(tmp_path / "designs"))
    f = _auto_planar(tmp_path)
    assert main(["scenario", "check", str(f)]) == 0
    assert "designing" not in capsys.readouterr().out
    fast = ["--no-checks", "--set", "sweep.coulomb_scales=[]"]
    assert main(["run", str(f), "--out", str(tmp_path / "one"), *fast]) == 0
    assert "designing controllers.variable.a_max" in capsys.readouterr().out
    assert main(["run", str(f), "--out", str(tmp_path / "two"), *fast]) == 0
    assert "designing" not in capsys.readouterr().out
    one, two = ((tmp_path / n / "report.md").read_text() for n in ("one", "two"))
    assert "## a_max designed from the drives" in one and "(from the cache)" in two
    assert main(["scenario", "show", str(f)]) == 0  # the file as it is: its own design
    shown = capsys.readouterr().out
    assert 'a_max = "auto"' in shown and "# designed: controllers.variable.a_max = [" in shown
    assert main(["scenario", "show", str(f)]) == 0
    assert "(cached;" in capsys.readouterr().out
    cached = list(auto_design.cache_dir().glob("*.json"))
    record = next(r for r in (json.loads(p.read_text()) for p in cached)
                  if len(r["a_max_m_s2"]) == 2)  # the planar arm's  # fmt: skip
    a = record["a_max_m_s2"]
    assert f"| `controllers.variable.a_max` | `[{a[0]}, {a[1]}]` |" in one
    assert record["check"]["states_inside_region"] == 1.0 and not record["check"]["saturated"]


def test_a_changed_scenario_is_designed_afresh():
    """The cache key is the scenario's values: equal documents share it, any change does not."""
    from varigain import scenario
    from varigain.app import auto_design

    doc, _ = scenario.load_document("planar")
    same, _ = scenario.load_document("planar")
    moved = scenario.apply_overrides(doc, ["plant.friction.coulomb_scale=0.2"])
    key = auto_design._key
    assert key(doc, {}, "variable") == key(same, {}, "variable")
    assert key(doc, {}, "variable") != key(moved, {}, "variable")
    assert key(doc, {}, "variable") != key(doc, {}, "constant")
    assert key(doc, {}, "variable") != key(doc, {"variable": [1.0, 2.0]}, "variable")


def test_a_changed_robot_file_changes_the_design_key_and_voids_a_cached_design(tmp_path):
    """The critical case: the key hashed the document, which holds only the URDF's path, so a
    design stayed 'certified (from the cache)' after the file's effort limits were lowered.
    The key and the record now carry the file's contents hash."""
    from varigain import scenario
    from varigain.app import auto_design

    urdf = tmp_path / "arm.urdf"
    text = (Path(__file__).parent / "data" / "slider3.urdf").read_text()
    urdf.write_text(text)
    doc = {"robot": {"urdf": str(urdf), "tip": "tool"}, "plant": {"mjcf": str(urdf)}}
    files = scenario.file_fingerprints(doc)
    assert set(files) == {"robot.urdf", "plant.mjcf"} and files["robot.urdf"].startswith("sha256:")
    before = auto_design._key(doc, {}, "variable")
    urdf.write_text(text)  # rewritten, the same bytes: the same design
    assert auto_design._key(doc, {}, "variable") == before
    urdf.write_text(text.replace('effort="120"', 'effort="12"'))
    assert auto_design._key(doc, {}, "variable") != before
    assert scenario.file_fingerprints(doc)["robot.urdf"] != files["robot.urdf"]
    urdf.unlink()
    assert scenario.file_fingerprints(doc)["robot.urdf"].startswith("unreadable:")


def _seal(record):
    from varigain.app import auto_design

    record = {k: v for k, v in record.items() if k != "cached"}
    record["integrity"] = auto_design._integrity(record)
    return record


def _forged(record, change):
    record = copy.deepcopy(record)
    change(record)
    return record


def test_a_forged_or_damaged_cached_design_is_ignored_with_a_warning_and_redesigned(tmp_path):
    """The critical case: a hand-edited entry (a_max = 50 m/s^2) was served as certified. Every
    entry is now checked before it is served: integrity, key, files, and the consistency of
    a_max, k_max, the scale and xdd_0 with each other and with the scenario; a bad one is
    ignored with a warning naming the file and designed again, never an internal error."""
    from varigain import scenario
    from varigain.app import auto_design

    f = _auto_planar(tmp_path)
    doc, _ = scenario.load_document(str(f))
    said: list[str] = []
    _, first = auto_design.resolve(doc, said.append)  # designed, or the session's cached one
    (d,) = first.values()
    assert auto_design._integrity({k: v for k, v in d.items() if k != "cached"}) == d["integrity"]
    exp = scenario.build(auto_design.placeholders(doc))
    key = d["key"]
    good = _seal(d)
    assert auto_design.inconsistency(good, key, doc, exp) == ""

    def a_max_50(r):
        r["a_max_m_s2"] = [50.0, 50.0]

    cases = {
        "integrity hash does not match": _forged(good, a_max_50),
        "not xdd_0 plus its scale": _seal(_forged(good, a_max_50)),
        "does not follow from its a_max by eq. (11)": _seal(_forged(
            good, lambda r: r["k_max_m_s2"].__setitem__(0, 2 * r["k_max_m_s2"][0]))),
        "is not within (0, the certified": _seal(_forged(
            good, lambda r: r["scale"].__setitem__("used", 3 * r["scale"]["certified"]))),
        "not the scenario's bound": _seal(_forged(
            good, lambda r: r["xdd0_m_s2"].__setitem__(0, 0.0))),
        "design inputs ([design]) are not the scenario's": _seal(_forged(
            good, lambda r: r["spec"].__setitem__("utilisation", 1.0))),
        "written for another scenario": _seal(_forged(good, lambda r: r.update(key="0" * 32))),
        "files it was designed from": _seal(_forged(
            good, lambda r: r.update(files={"robot.urdf": "sha256:0"}))),
        "malformed (a_max_m_s2 is not a list of 2 numbers)": _seal(_forged(
            good, lambda r: r.update(a_max_m_s2="fast"))),
        "malformed": _seal(_forged(good, lambda r: r.pop("scale"))),
        "no check by simulation": _seal(_forged(good, lambda r: r.pop("check"))),
    }  # fmt: skip
    for why, record in cases.items():
        assert why in auto_design.inconsistency(record, key, doc, exp), why
    assert "not a JSON object" in auto_design.inconsistency([1, 2], key, doc, exp)

    path = auto_design.cache_dir() / f"{key}.json"
    for text in ("{not json", "", folders.strict_json(cases["not xdd_0 plus its scale"])):
        path.write_text(text)
        said.clear()
        assert auto_design._read(path, key, doc, exp, said.append) is None
        (warning,) = said
        assert warning.startswith("warning:") and str(path) in warning
        assert "designing afresh" in warning
    said.clear()
    resolved, again = auto_design.resolve(doc, said.append)  # the forged a_max = 50 entry
    assert any(s.startswith(f"warning: the cached design {path} is ignored") for s in said)
    assert not again["variable"]["cached"]
    assert resolved["controllers"]["variable"]["a_max"] == d["a_max_m_s2"]
    said.clear()
    _, served = auto_design.resolve(doc, said.append)  # the redesign was cached again
    assert served["variable"]["cached"] and not any("warning" in s for s in said)


@pytest.mark.parametrize(
    ("a_max", "extra", "message"),
    [
        (
            '"fast"',
            "",
            "controllers.variable.a_max: expected 'auto', 'drives' or a list of 2 finite numbers > 0",
        ),
        ('"auto"', 'objective = "ratio"\n', "designs with design.objective = 'balanced'"),
    ],
)
def test_a_bad_auto_a_max_is_exit_2_naming_the_key(tmp_path, capsys, a_max, extra, message):
    from varigain.app.cli import main

    f = _auto_planar(tmp_path, a_max, extra)
    out = tmp_path / "out"
    assert main(["run", str(f), "--out", str(out), "--no-checks"]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_pycapacity_finds_the_sampled_scale_where_the_box_leaves_the_acceleration_polytope():
    """An independent cross-check with pycapacity: at states of a planar design's region, the
    commanded accelerations the law can reach, {J M^-1 (tau - c - g) + Jdot qd} with each
    |tau_i| within the drive's budget less the contact-force allowance, form pycapacity's
    acceleration polytope. The design's acceleration box at the sampled scale fits in every
    state's polytope (up to 1e-6), and at the state that binds a box 0.1 % larger does not."""
    from pycapacity.robot import acceleration_polytope

    from varigain import scenario
    from varigain.design import plan

    exp = scenario.build(scenario.load_document("planar")[0])
    c = next(c for c in exp.controllers if c.name == "variable")
    spec = exp.design
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    p = plan(exp.robot, exp.trajectory, exp.start,
             exp.settings.horizon, ("right", "up"), np.ones(2), exp.xdd0, spec,
             (res.q, res.qd))  # fmt: skip
    offset, ratio = p.direction
    picks = np.unique(np.r_[p.sampled_state, np.random.default_rng(3).choice(len(p.q), 150)])

    def fits(k, scale):
        t = exp.robot.terms(p.q[k], p.qd[k])
        budget = p.drives.current_budget(np.abs(p.qd[k])) * p.drives.gkm
        t_max = budget - spec.max_force * np.abs(t.J).sum(axis=0) - p.allowance
        poly = acceleration_polytope(t.J, t.M, t_max, -t_max, t_bias=t.c + t.g)
        a = offset + scale * ratio
        vertices = np.array(list(itertools.product(*[(-v, v) for v in a])))
        inside = poly.H @ (vertices - t.jdqd).T <= poly.d + 1e-9 * np.abs(poly.d).max()
        return bool(inside.all())

    s = p.sampled_scale
    assert all(fits(k, s * (1 - 1e-6)) for k in picks)
    assert not fits(p.sampled_state, s * (1 + 1e-3))
