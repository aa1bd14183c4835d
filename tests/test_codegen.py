"""The generated per-robot kernels compute what the generic ones do; their cache is safe."""

import ast
import importlib.util
import json
import os
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import slider3

from varigain._numerics import log_cosh, sincos, tanh, tanh_ratio
from varigain.bundles import ModelTerms
from varigain.dynamics import kernels
from varigain.jit import cache, emit, polynomial, trace
from varigain.robots import planar2, puma560
from varigain.sim.forms import compiled_loop, structural_loop
from varigain.sim.simulate import one_type, simulate
from varigain.tasks import PoseTask, task_on

ROBOTS = {"puma560": puma560(), "planar2": planar2()}
if importlib.util.find_spec("pinocchio"):  # the URDF parser of the prismatic test arm
    ROBOTS["slider3"] = slider3()


def _terms(fn, robot, q, qd, task=None):
    """``fn``'s terms of ``task`` (a TaskData; None: the robot's tool point)."""
    task = robot.tool_point() if task is None else task
    n, m = robot.dof, task.rows.shape[0]
    out = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m), np.zeros((m, n)),
                     np.zeros(m), np.eye(3), np.zeros((0, 0)))  # fmt: skip
    fn(robot.kernel_data(), task, q, qd, kernels.workspace(n), out)
    return out


@pytest.mark.parametrize("name", ROBOTS)
def test_chain_terms_runs_on_intervals_as_its_contract_says(name):
    """varigain.jit's contract: chain_terms takes any number type with arithmetic, comparisons
    and .sincos(). Symbols and polynomials are tested by the modules generated from them
    (below); here the design's intervals: at a point they enclose the compiled kernel's terms,
    within rounding."""
    from varigain.design.interval import Interval

    robot = ROBOTS[name]
    n, m = robot.dof, len(robot.workspace_axes)
    rng = np.random.default_rng(7)
    lo, hi = robot.joint_limits.T
    q, qd = rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, n)
    compiled = _terms(kernels.chain_terms, robot, q, qd)
    boxed = [np.array([Interval(v) for v in x], dtype=object) for x in (q, qd)]
    out = ModelTerms(*(np.empty(shape, dtype=object) for shape in
                       ((n, n), n, n, m, (m, n), m, (3, 3), (0, 0))))  # fmt: skip
    ws = np.empty(kernels.STRIDE * n, dtype=object)
    trace.chain_terms_twin()(robot.kernel_data(), robot.tool_point(), *boxed, ws, out)
    for field, exact, box in zip(ModelTerms._fields, compiled, out, strict=True):
        if field in ("R", "G"):  # only a pose task's kernel writes R; an arm has no G
            continue
        lows = np.vectorize(lambda b: float(Interval._of(b).lo))(box)
        highs = np.vectorize(lambda b: float(Interval._of(b).hi))(box)
        scale = 1e-12 * max(1.0, np.abs(exact).max())
        assert np.all(lows <= exact + scale) and np.all(exact - scale <= highs), field
        assert np.all(highs - lows <= scale), field


@pytest.mark.parametrize("name", ROBOTS)
def test_generated_model_equals_the_generic_kernel(name):
    robot = ROBOTS[name]
    generated = compiled_loop(robot).model_terms
    rng = np.random.default_rng(7)
    states = [(rng.uniform(-np.pi, np.pi, robot.dof), rng.uniform(-3.0, 3.0, robot.dof))
              for _ in range(300)]  # fmt: skip
    a = [_terms(generated, robot, q, qd) for q, qd in states]
    b = [_terms(kernels.chain_terms, robot, q, qd) for q, qd in states]
    # the expanded polynomials round differently from the kernel's operations, and terms
    # that vanish for the robot's data were dropped: the two agree to a few ulp of each
    # output's range (measured: at most 3 ulp over 2000 states)
    for k, name_ in enumerate(("M", "c", "g", "p", "J", "jdqd")):
        x = np.array([t[k] for t in a])
        y = np.array([t[k] for t in b])
        scale = np.abs(y).max()
        assert scale > 0 and np.abs(x - y).max() <= 16 * np.finfo(float).eps * scale, name_


@pytest.mark.parametrize("name", ROBOTS)
def test_the_traced_fallback_computes_the_generic_kernel(name, monkeypatch, tmp_path):
    robot = ROBOTS[name]
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(polynomial, "MAX_TERMS", 0)  # as for a chain too long to expand
    src = emit.model_source(robot.kernel_data(), robot.tool_point())
    assert "kernels.sincos(" in src and "cq0" not in src
    header = "import numpy as np\nfrom numba import njit\nfrom varigain.dynamics import kernels\n"
    traced = cache.load_generated(header + src, "traced_test").model_terms
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd = rng.uniform(-np.pi, np.pi, robot.dof), rng.uniform(-3.0, 3.0, robot.dof)
        a = _terms(traced, robot, q, qd)
        b = _terms(kernels.chain_terms, robot, q, qd)
        # the kernel's own operations in its order; folded constant products may round
        # differently, so not bit for bit in general
        for x, y in zip(a, b, strict=True):
            assert np.allclose(x, y, rtol=1e-13, atol=1e-13 * max(np.abs(y).max(initial=0), 1.0))


def test_polynomials_cancel_what_vanishes_and_drop_rounding_residue():
    space, q, qd = polynomial.variables(2)
    s, c = q[0].sincos()
    one = (0,) * 6
    assert (c * c + s * s).cleaned() == {one: 1.0}
    # 0.1 * 3 is 0.30000000000000004: the c^2 terms cancel up to that rounding
    assert ((0.1 * 3) * c * c - 0.3 * c * c + 2.0 * qd[1]).cleaned() == {(0, 0, 0, 0, 0, 1): 2.0}
    angle = q[1] + 0.5  # a DH offset stays inside the variable: cq1 = cos(q[1] + 0.5)
    assert angle.sincos()[1].cleaned() == {(0, 1, 0, 0, 0, 0): 1.0} and space.offsets[1] == 0.5


def test_a_kernel_outside_the_polynomial_form_is_refused():
    _, q, qd = polynomial.variables(1)
    with pytest.raises(polynomial.NotPolynomial):
        q[0] + qd[0]
    with pytest.raises(TypeError):  # what numpy raises for a missing ufunc method: caught too
        np.exp(q[0])
    with pytest.raises(polynomial.NotPolynomial):
        qd[0] / qd[0]


def test_generated_source_is_straight_line_on_constants():
    src = emit.model_source(puma560().kernel_data(), puma560().tool_point())
    body = src.split("\n", 2)[2]
    assert "for " not in body and "dh[" not in body and "mass[" not in body
    assert body.count("kernels.sincos(") == 3  # one per joint
    assert "sq0, cq0 = kernels.sincos(q[0])" in body  # the polynomial form, shorter than traced


@pytest.mark.parametrize("kernel", ["generic", "structure"])
@pytest.mark.parametrize("name", ["constant", "variable"])
def test_the_specialised_loop_equals_the_generic_loop(paper, name, kernel):
    c = next(c for c in paper.controllers if c.name == name)
    settings_ = replace(paper.settings, horizon=0.5)
    a = simulate(paper.plant, c, paper.trajectory, paper.q0, settings_, kernel="robot")
    b = simulate(paper.plant, c, paper.trajectory, paper.q0, settings_, kernel=kernel)
    # the generated model rounds differently (test above); the closed loop does not amplify
    # that (measured over 20 s: 4e-15 m in x, 7e-11 N m in tau, 8e-12 N in the force, which
    # is the plane's stiffness times the rounding of the tool's position)
    for key in ("q", "qd", "x", "error", "kp", "kv", "force", "tau_cmd", "tau", "lyapunov"):
        x, y = getattr(a, key), getattr(b, key)
        assert np.abs(x - y).max() <= 1e-10 * max(np.abs(y).max(), 1e-9), key


def test_read_only_data_run_the_loop_form_already_compiled(paper):
    # numba types a read-only array apart: without one type for the bundles, these params
    # would compile the loop for the shape a second time (about a minute here)
    c = paper.controllers[0]
    short = replace(paper.settings, horizon=0.05)
    frozen = np.array(paper.trajectory.params)
    frozen.setflags(write=False)
    a = simulate(paper.plant, c, paper.trajectory, paper.q0, short, kernel="structure")
    b = simulate(paper.plant, c, replace(paper.trajectory, params=frozen), paper.q0, short,
                 kernel="structure")  # fmt: skip
    assert structural_loop(3, 3).compiled_forms() == 1
    assert np.array_equal(a.x, b.x) and np.array_equal(a.tau, b.tau)


def test_one_type_copies_only_what_is_read_only_or_strided():
    state = np.zeros(3)
    frozen = np.ones(3)
    frozen.setflags(write=False)
    strided = np.arange(12.0).reshape(3, 4)[:, 1]
    out = one_type(StepProbe(state, (frozen, strided)))
    assert type(out) is StepProbe and out.state is state  # the loop's state stays the caller's
    copied, contiguous = out.inner
    assert copied.flags.writeable and np.array_equal(copied, frozen) and not frozen.flags.writeable
    assert contiguous.flags.c_contiguous and np.array_equal(contiguous, strided)


class StepProbe(NamedTuple):
    state: np.ndarray
    inner: tuple[np.ndarray, np.ndarray]


def test_generated_modules_are_keyed_by_source_and_written_once(tmp_path, monkeypatch):
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    src = "VALUE = 1\n"
    first = cache.load_generated(src, "probe")
    files = list(tmp_path.glob("probe_*.py"))
    assert len(files) == 1 and first.VALUE == 1
    stamp = files[0].stat().st_mtime_ns
    cache._MODULES.clear()  # as a new process would
    again = cache.load_generated(src, "probe")
    assert again.VALUE == 1 and files[0].stat().st_mtime_ns == stamp
    other = cache.load_generated("VALUE = 2\n", "probe")
    assert other.VALUE == 2 and len(list(tmp_path.glob("probe_*.py"))) == 2


def test_an_unwritable_cache_folder_falls_back_to_the_temporary_folder(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(blocked / "sub"))
    module = cache.load_generated("VALUE = 3\n", "fallback")
    assert module.VALUE == 3 and not str(module.__file__).startswith(str(blocked))


def _tanh_arguments():
    u = np.concatenate([np.linspace(-30, 30, 400_001), np.geomspace(1e-300, 25, 100_000)])
    edges = [0.625, np.nextafter(0.625, 0), 19.1, np.nextafter(19.1, 30)]
    return np.concatenate([u, -u, edges, np.negative(edges)])


def test_fast_tanh_is_within_two_ulp_of_numpy():
    u = np.concatenate([_tanh_arguments(), [0.0, np.inf, -np.inf]])
    got = np.array([tanh(x) for x in u])
    ref = np.tanh(u)
    ulp = np.abs(got - ref) / np.spacing(np.abs(ref))
    assert ulp.max() <= 2.0, u[np.argmax(ulp)]


def test_sincos_is_within_one_ulp_of_numpy():
    x = np.concatenate([np.linspace(-50, 50, 200_001), np.geomspace(1e-300, 2e5, 20_000)])
    quarter_turns = np.arange(-40, 41) * np.pi / 2  # where the reduction cancels most
    x = np.concatenate([x, quarter_turns, quarter_turns + 1e-9])
    x = np.concatenate([x, -x])
    got = np.array([sincos(v) for v in x])
    for k, ref in enumerate((np.sin(x), np.cos(x))):
        ulp = np.abs(got[:, k] - ref) / np.spacing(np.abs(ref))
        assert ulp.max() <= 1.0, x[np.argmax(ulp)]
    assert np.isnan(sincos(np.nan)).all() and np.isnan(sincos(np.inf)).all()


def test_tanh_ratio_is_within_three_ulp_of_tanh_over_u():
    u = _tanh_arguments()
    got = np.array([tanh_ratio(x) for x in u])
    ref = np.tanh(u) / u
    ulp = np.abs(got - ref) / np.spacing(np.abs(ref))
    assert ulp.max() <= 3.0, u[np.argmax(ulp)]  # tanh's 2 ulp and the division's rounding
    assert tanh_ratio(0.0) == 1.0


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="needs extended precision")
def test_log_cosh_is_within_four_ulp():
    u = np.concatenate([np.geomspace(1e-8, 40.0, 100_000), [0.1, np.nextafter(0.1, 0), 19.1]])
    wide = u.astype(np.longdouble)
    # the reference in extended precision, log1p(cosh u - 1) with cosh u - 1 from expm1,
    # and its series where even that rounds
    e = np.expm1(wide)
    series = wide**2 / 2 - wide**4 / 12 + wide**6 / 45
    ref = np.where(u < 1e-3, series, np.log1p(e * e / (2 * (1 + e)))).astype(float)
    got = np.array([log_cosh(x) for x in u])
    ulp = np.abs(got - ref) / np.spacing(ref)
    assert ulp.max() <= 4.0, u[np.argmax(ulp)]
    assert log_cosh(0.0) == 0.0 and log_cosh(-0.3) == log_cosh(0.3)
    assert log_cosh(800.0) == 800.0 - np.log(2.0)  # no overflow


@pytest.mark.parametrize("solver", ["ldl_solve", "spd_solve"])  # spd_solve: cofactors at n = 3
@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 2**32 - 1))
def test_spd_solvers_match_numpy(solver, n, seed):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n))
    A = B @ B.T + 0.1 * np.eye(n)
    b = rng.normal(size=n)
    x = np.zeros(n)
    assert getattr(kernels, solver)(A, b, np.zeros((n, n)), x)
    ref = np.linalg.solve(A, b)
    assert np.allclose(x, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("solver", ["ldl_solve", "spd_solve"])
@pytest.mark.parametrize("n", [2, 3])
def test_spd_solvers_refuse_what_is_not_positive_definite(solver, n):
    solve = getattr(kernels, solver)
    x = np.zeros(n)
    scratch = np.zeros((n, n))
    indefinite = np.diag([1.0] * (n - 1) + [-1.0])
    assert not solve(indefinite, np.ones(n), scratch, x)
    assert not solve(-np.eye(n), np.ones(n), scratch, x)
    assert not solve(np.full((n, n), np.nan), np.ones(n), scratch, x)


def test_the_temporary_fallback_is_private_and_someone_elses_is_not_used(tmp_path, monkeypatch):
    monkeypatch.setattr(cache.tempfile, "gettempdir", lambda: str(tmp_path))
    uid = os.getuid()
    folder = cache._private_fallback()
    assert folder == tmp_path / f"varigain-{uid}"
    assert folder.stat().st_mode & 0o777 == 0o700
    folder.chmod(0o777)  # others could plant code in it: not used
    assert cache._private_fallback() is None
    folder.rmdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / f"varigain-{uid}").symlink_to(tmp_path / "elsewhere")
    assert cache._private_fallback() is None
    (tmp_path / f"varigain-{uid}").unlink()
    if uid != 0:
        pytest.skip("making a folder someone else's needs root")
    other = tmp_path / f"varigain-{uid}"
    other.mkdir(mode=0o700)
    os.chown(other, 12345, 12345)
    assert cache._private_fallback() is None


def test_the_structural_loop_agrees_with_the_others_over_the_paper_run(paper):
    """The counts as constants unroll loops and let LLVM contract other multiply-adds, so the
    loops differ by rounding only: over the paper's 20 s (measured: 1.2e-15 m in x against
    the generic loop, 1.3e-15 m against the robot's)."""
    c = paper.controllers[1]
    a = simulate(paper.plant, c, paper.trajectory, paper.q0, paper.settings, kernel="structure")
    for kernel in ("generic", "robot"):
        b = simulate(paper.plant, c, paper.trajectory, paper.q0, paper.settings, kernel=kernel)
        assert np.abs(a.x - b.x).max() <= 1e-14, kernel


def test_a_robot_as_shipped_is_known_without_loading_the_others(paper, monkeypatch):
    """The paper's PUMA is told shipped by its namesake alone: the URDF arms (whose loading
    checks their inertia with a compiled kernel, 3 s of a cold start) stay unloaded. A robot
    of a registered robot's data under another name is still found, through all of them."""
    from varigain.robots import registry
    from varigain.sim import forms as sim

    loaded = []
    stand_in = paper.robot.with_mismatch(link_mass_scale=[1.0, 1.0, 1.2])  # the "panda" here
    monkeypatch.setattr(sim, "_SHIPPED", {})
    monkeypatch.setitem(registry.MODELS, "panda", lambda: loaded.append("panda") or stand_in)
    assert sim.shipped(paper.robot) and loaded == []
    # a namesake listed after the panda: found without loading the panda
    late = replace(planar2(), name="ur5")
    monkeypatch.setitem(registry.MODELS, "ur5", lambda: loaded.append("ur5") or late)
    assert sim.shipped(late) and loaded == ["ur5"]
    assert sim.shipped(replace(stand_in, name="renamed")) and loaded == ["ur5", "panda"]
    heavier = paper.robot.with_mismatch(link_mass_scale=[1.0, 1.0, 1.1])
    assert not sim.shipped(heavier) and loaded == ["ur5", "panda"]  # each key computed once


def test_auto_generates_kernels_only_for_robots_as_shipped(paper, monkeypatch):
    from varigain.sim import forms as sim

    assert sim.shipped(paper.robot) and sim.shipped(planar2())
    heavier = paper.robot.with_mismatch(link_mass_scale=[1.0, 1.0, 1.1])
    assert not sim.shipped(heavier)
    generated = []
    monkeypatch.setattr(sim, "compiled_loop", lambda *a: generated.append(a) or sim.loop)
    plant = replace(paper.plant, robot=replace(heavier, drives=paper.plant.robot.drives))
    c = replace(paper.controllers[1], model=None)
    short = replace(paper.settings, horizon=0.01)
    simulate(plant, c, paper.trajectory, paper.q0, short)
    assert generated == []  # a varied robot runs the structural loop, no generation
    simulate(paper.plant, c, paper.trajectory, paper.q0, short)
    assert len(generated) == 1


def test_a_generator_failure_falls_back_to_the_structural_loop(paper, monkeypatch):
    from varigain.sim import forms as sim

    def broken(*_):
        raise RuntimeError("the generator broke")

    monkeypatch.setattr(sim, "compiled_loop", broken)
    short = replace(paper.settings, horizon=0.2)
    with pytest.warns(sim.GeneratorFallback, match="the generator broke.*exact but slower"):
        a = simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, short)
    b = simulate(paper.plant, paper.controllers[0], paper.trajectory, paper.q0, short,
                 kernel="structure")  # fmt: skip
    assert a.equal(b)


def test_the_cache_keeps_a_bounded_number_of_generated_modules(tmp_path, monkeypatch):
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    mine = tmp_path / "notes.py"
    mine.write_text("# a file of the user's, not a generated module\n")
    for k in range(cache.KEEP_GENERATED + 3):
        cache.load_generated(f"VALUE = {k}\n", "bounded")
    kept = sorted(tmp_path.glob("bounded_*.py"))
    assert len(kept) == cache.KEEP_GENERATED
    assert mine.read_text().startswith("# a file of the user's")  # only its own files go


def test_an_edited_generated_module_is_not_deleted_with_the_old_ones(tmp_path, monkeypatch):
    """A generated file's name is the digest of its text: one edited after varigain wrote it
    (or of an older varigain, named otherwise) is not varigain's to delete."""
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    first = Path(cache.load_generated("VALUE = 0\n", "edited").__file__)
    first.write_text(first.read_text() + "# my note\n")
    older = tmp_path / f"edited_{'0' * 20}.py"
    older.write_text("VALUE = -1\n")
    for k in range(1, cache.KEEP_GENERATED + 3):
        cache.load_generated(f"VALUE = {k}\n", "edited")
    assert first.read_text().endswith("# my note\n") and older.is_file()
    assert len(list(tmp_path.glob("edited_*.py"))) == cache.KEEP_GENERATED + 2


def test_a_generated_modules_fingerprint_covers_its_import_closure_and_nothing_else():
    """Editing the report must not recompile every loop; editing a kernel the loop calls must."""
    import varigain.sim.loop

    src = Path(varigain.sim.loop.__file__).read_text()
    closure = {p.relative_to(p.parents[1]).as_posix() if p.parent.name == "varigain"
               else p.relative_to(p.parents[2]).as_posix() for p in cache.import_closure(src)}  # fmt: skip
    for needed in ("varigain/bundles.py", "varigain/_numerics.py", "varigain/trajectories.py",
                   "varigain/control/law.py", "varigain/dynamics/kernels.py",
                   "varigain/plant/drives.py", "varigain/__init__.py"):  # fmt: skip
        assert needed in closure, needed
    for apart in ("varigain/app/report.py", "varigain/app/cli.py", "varigain/app/runner.py",
                  "varigain/app/checks.py", "varigain/sweep/store.py",
                  "varigain/design/bounds.py", "varigain/output/plots.py"):  # fmt: skip
        assert apart not in closure, apart
    # the scan follows `from varigain.x import y` to y when y is a module, and plain imports
    assert cache._imported("from varigain.dynamics import kernels\nimport varigain._numerics\n"
                             "import numpy\n", "varigain") == {
        "varigain.dynamics", "varigain.dynamics.kernels", "varigain._numerics"}  # fmt: skip
    # and skips what only a type checker runs
    guarded = (
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from varigain.design import a\n"
    )
    assert cache._imported(guarded, "varigain") == set()


def test_a_new_process_parses_only_the_files_it_has_not_seen(tmp_path, monkeypatch):
    """The closure's parses are kept in the cache folder by the digest of each text: a new
    process (here: the memo emptied) reads them back and parses nothing; an edited text has
    a new digest and is parsed; a damaged file is ignored and written anew."""
    import varigain.sim.loop

    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    src = Path(varigain.sim.loop.__file__).read_text()

    def fresh_process():
        monkeypatch.setattr(cache, "_IMPORTS", {})
        monkeypatch.setattr(cache, "_KNOWN_READ", [])

    fresh_process()
    first = cache.import_closure(src)
    assert (tmp_path / cache.IMPORTS_FILE).is_file()
    parsed = []
    real = cache._parsed_imports
    monkeypatch.setattr(cache, "_parsed_imports",
                        lambda text, package: parsed.append(text) or real(text, package))  # fmt: skip
    fresh_process()
    assert cache.import_closure(src) == first and parsed == []
    edited = src + "\nimport varigain.errors  # an edit\n"
    assert cache.import_closure(edited) == first
    assert parsed == [edited]  # the edit alone
    (tmp_path / cache.IMPORTS_FILE).write_text("{not json")
    fresh_process()
    parsed.clear()
    assert cache.import_closure(src) == first and len(parsed) == len(first) + 1
    assert json.loads((tmp_path / cache.IMPORTS_FILE).read_text())  # written anew


def test_a_pose_tasks_frame_is_read_at_run_time_so_one_module_serves_every_frame(tmp_path,
                                                                                 monkeypatch):  # fmt: skip
    """The generated model of a pose task does not fold its frame in: generated for one frame,
    it computes the generic kernel's terms for another, and the loop key ignores the frame."""
    from scipy.spatial.transform import Rotation

    from varigain.sim.forms import _data_key

    if "slider3" not in ROBOTS:
        pytest.skip("needs pinocchio for the test arm")
    one = Rotation.from_rotvec([2.9, 0.3, -0.4]).as_matrix()
    other = Rotation.from_rotvec([-0.7, 1.9, 0.2]).as_matrix()
    robot = ROBOTS["slider3"]
    a, b = PoseTask((0,), one), PoseTask((0,), other)
    assert _data_key(robot, task=a) == _data_key(robot, task=b)
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    src = emit.model_source(robot.kernel_data(), a.data())
    assert "task.frame[" in src and f"{one[0, 0]!r}" not in src
    header = "import numpy as np\nfrom numba import njit\nfrom varigain.dynamics import kernels\n"
    generated = cache.load_generated(header + src, "pose_test").model_terms
    rng = np.random.default_rng(5)
    for _ in range(30):
        q, qd = rng.uniform(-1.0, 1.0, robot.dof), rng.uniform(-2.0, 2.0, robot.dof)
        x = _terms(generated, robot, q, qd, b.data())
        y = _terms(kernels.chain_terms, robot, q, qd, b.data())
        for u, v in zip(x, y, strict=True):
            assert np.allclose(u, v, rtol=1e-13, atol=1e-13 * max(np.abs(v).max(initial=0), 1.0))


def test_a_chain_longer_than_any_measured_runs_the_generic_loop_and_says_why():
    """No loop is compiled for the size of a chain past the Panda's 7 joints (minutes of
    compiling, growing with the chain): "auto" gives the generic loop, with a warning."""
    import varigain.sim.loop
    from varigain.sim import forms as sim

    n = sim.MAX_UNROLLED_JOINTS + 2
    rod = np.diag([1e-3, 0.01, 0.01])
    robot = replace(planar2(), name="long9", dh=np.tile([0.0, 0.0, 0.2, 0.0], (n, 1)),
                    mass=np.ones(n), com=np.tile([-0.1, 0.0, 0.0], (n, 1)),
                    link_inertia=np.array([rod] * n), motor_inertia=np.zeros(n), gear=np.ones(n),
                    viscous=np.zeros(n), coulomb=np.zeros((n, 2)),
                    joint_limits=np.tile([-np.pi, np.pi], (n, 1)), joints=None, frames=None,
                    prismatic=(False,) * n, joint_names=tuple(f"j{k}" for k in range(n)),
                    drives=None)  # fmt: skip
    with pytest.warns(sim.GeneratorFallback, match="has 9 joints, more than the 7"):
        assert sim.loop_module("auto", robot, robot, task_on(robot)) is varigain.sim.loop
    structure = sim.loop_module("structure", robot, robot, task_on(robot))
    assert structure is not varigain.sim.loop  # still on request


def _defined(source):
    return {n.name for n in ast.parse(source).body if isinstance(n, ast.FunctionDef)}


def test_the_forms_redefine_only_the_templates_marked_hooks(paper):
    """A generated loop is sim/loop's source, then new definitions of the hooks of its marked
    section and of nothing else (the rest is the same code in every form)."""
    import inspect

    import varigain.sim.loop
    from varigain.sim import forms

    template = inspect.getsource(varigain.sim.loop)
    marked = template.split("# -- hooks:")[1].split("\n", 1)[1].split("# -- end of the hooks")[0]
    hooks = _defined("\n".join(line for line in marked.splitlines() if not line.startswith("#")))
    assert hooks == {
        "model_terms",
        "plant_terms",
        "inertia_solve",
        "task_inverse",
        "dimensions",
        "step_bundles",
        "to_inputs",
        "actuation_size",
        "deliver",
        "stage_force",
    }
    from varigain.systems.shipped import maglev

    ball = maglev()
    for module in (forms.compiled_loop(paper.robot), forms.structural_loop(3, 3),
                   forms.structural_loop(3, 2), forms.system_loop(ball, ball)):  # fmt: skip
        source = Path(module.__file__).read_text()
        assert template in source
        added = _defined(source.split(template, 1)[1])
        assert added and added <= hooks, added - hooks


def test_no_kernel_is_compiled_for_a_constant_argument(paper_runs):
    """numba types a constant argument (``True``, a form's n = 3) as a literal, a type of its
    own, and compiles the kernel called with it once more for it: on every new loop form's
    critical path (the two copies of ``singular.damped_inverse``, for ``weighted`` True and
    False, were 1 s of the paper PUMA's 18 s). After the paper's runs no kernel of varigain,
    generated or not, has a signature with a literal argument."""
    import sys

    from numba.core import types
    from numba.core.registry import CPUDispatcher

    assert paper_runs
    literal = []
    for name, module in list(sys.modules.items()):
        if not name.startswith("varigain"):  # varigain and varigain_generated
            continue
        for obj in list(vars(module).values()):
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name:
                literal += [f"{name}.{obj.py_func.__name__}{sig}" for sig in obj.signatures
                            if any(isinstance(a, types.Literal) for a in sig)]  # fmt: skip
    assert not literal, literal
