"""The generated per-robot kernels compute what the generic ones do; their cache is safe."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from varigain.models import codegen, kernels, planar2, puma560
from varigain.numerics import tanh
from varigain.simulate import compiled_loop, simulate

ROBOTS = {"puma560": puma560(), "planar2": planar2()}


def _terms(fn, robot, q, qd, generic):
    n, m = robot.dof, len(robot.task_axes)
    out = (np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m), np.zeros((m, n)), np.zeros(m))
    args = tuple(np.ascontiguousarray(a) for a in robot.kernel_args())
    ws = kernels.workspace(n)
    if generic:
        fn(*args, q, qd, ws, *out)
    else:
        fn(args, q, qd, ws, *out)
    return out


@pytest.mark.parametrize("name", ROBOTS)
def test_generated_model_equals_the_generic_kernel(name):
    robot = ROBOTS[name]
    generated = compiled_loop(robot).model_terms
    rng = np.random.default_rng(7)
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, robot.dof)
        qd = rng.uniform(-3.0, 3.0, robot.dof)
        a = _terms(generated, robot, q, qd, generic=False)
        b = _terms(kernels.evaluate, robot, q, qd, generic=True)
        # the same operations in the same order: for these robots even the folded constant
        # products round alike
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y), (q, qd)


def test_generated_source_is_straight_line_on_constants():
    src = codegen.model_source(puma560().kernel_args())
    body = src.split("\n", 2)[2]
    assert "for " not in body and "dh[" not in body and "mass[" not in body
    assert body.count("np.cos(") == 3 and body.count("np.sin(") == 3  # one pair per joint


@pytest.mark.parametrize("name", ["constant", "variable"])
def test_the_specialised_loop_equals_the_generic_loop(paper, name):
    c = next(c for c in paper.controllers if c.name == name)
    settings_ = replace(paper.settings, horizon=0.5)
    a = simulate(paper.plant, c, paper.trajectory, paper.q0, settings_)
    b = simulate(paper.plant, c, paper.trajectory, paper.q0, settings_, specialised=False)
    for key in ("q", "qd", "x", "error", "kp", "kv", "force", "tau_cmd", "tau", "lyapunov"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key


def test_generated_modules_are_keyed_by_source_and_written_once(tmp_path, monkeypatch):
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(tmp_path))
    src = "VALUE = 1\n"
    first = codegen.load_generated(src, "probe")
    files = list(tmp_path.glob("probe_*.py"))
    assert len(files) == 1 and first.VALUE == 1
    stamp = files[0].stat().st_mtime_ns
    codegen._MODULES.clear()  # as a new process would
    again = codegen.load_generated(src, "probe")
    assert again.VALUE == 1 and files[0].stat().st_mtime_ns == stamp
    other = codegen.load_generated("VALUE = 2\n", "probe")
    assert other.VALUE == 2 and len(list(tmp_path.glob("probe_*.py"))) == 2


def test_an_unwritable_cache_folder_falls_back_to_the_temporary_folder(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(blocked / "sub"))
    module = codegen.load_generated("VALUE = 3\n", "fallback")
    assert module.VALUE == 3 and not str(module.__file__).startswith(str(blocked))


def test_fast_tanh_is_within_two_ulp_of_numpy():
    u = np.concatenate([np.linspace(-30, 30, 400_001), np.geomspace(1e-12, 25, 100_000)])
    u = np.concatenate([u, -u, [0.0, 0.55, -0.55, 19.1, -19.1, np.inf, -np.inf]])
    got = np.array([tanh(x) for x in u])
    ref = np.tanh(u)
    ulp = np.abs(got - ref) / np.spacing(np.abs(ref))
    assert ulp.max() <= 2.0, u[np.argmax(ulp)]


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(1, 6),
    seed=st.integers(0, 2**32 - 1),
)
def test_ldl_solve_matches_numpy_on_spd_matrices(n, seed):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n))
    A = B @ B.T + 0.1 * np.eye(n)
    b = rng.normal(size=n)
    x = np.zeros(n)
    assert kernels.ldl_solve(A, b, np.zeros((n, n)), x)
    ref = np.linalg.solve(A, b)
    assert np.allclose(x, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_ldl_solve_refuses_what_is_not_positive_definite():
    x = np.zeros(2)
    assert not kernels.ldl_solve(np.diag([1.0, -1.0]), np.ones(2), np.zeros((2, 2)), x)
    assert not kernels.ldl_solve(np.full((2, 2), np.nan), np.ones(2), np.zeros((2, 2)), x)
