"""Latency of the kernels on the loop's critical path: each call waits for the previous one.

    python bench/kernels.py
    python bench/kernels.py --count 1000   # a smoke run (the tests'): the kernels still build

The closed loop is one long chain of dependent operations (state -> model -> solve -> next
Runge-Kutta stage), so what counts is how long one call takes when its input is the previous
call's output, not how many independent calls fit in a second; the sine and cosine are also
timed as independent calls, which is how the model's three pairs meet the CPU. Prints ns per
call.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from varigain._numerics import sincos, tanh
from varigain.bundles import ModelTerms
from varigain.dynamics import kernels
from varigain.robots import puma560
from varigain.sim.forms import compiled_loop


@njit(inline="always")
def _np_tanh(u):
    return np.tanh(u)


@njit(inline="always")
def _np_sincos(x):
    return np.sin(x), np.cos(x)


def _tanh_chain(fn, offset):
    """Dependent calls of ``fn`` at about 40 * offset: 2 (the exp branch), 0.2 (the rational)."""

    @njit
    def run(u, count):
        for _ in range(count):
            u = offset + 1e-3 * fn(40.0 * u)
        return u

    return run


def _sincos_chain(fn):
    @njit
    def run(x, count):
        for _ in range(count):
            s, c = fn(x)
            x = 0.7 + 1e-3 * (s + c)
        return x

    return run


def _sincos_many(fn):
    @njit
    def run(x, count):
        acc = 0.0
        for k in range(count):  # independent calls: what they cost where the CPU overlaps them
            s, c = fn(x + 1e-7 * k)
            acc += s * c
        return acc

    return run


@njit
def _terms(n):
    # an arm's terms: no actuation map (G is (0, 0), varigain.bundles.ModelTerms)
    return ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(3), np.zeros((3, n)),
                      np.zeros(3), np.eye(3), np.zeros((0, 0)))  # fmt: skip


@njit(cache=True)
def _chain_generic(args, q, qd, count):
    chain, task = args
    n = q.shape[0]
    ws = kernels.workspace(n)
    out = _terms(n)
    for _ in range(count):
        kernels.chain_terms(chain, task, q, qd, ws, out)
        q[0] = 0.3 + 1e-6 * out.M[0, 0]
    return q[0]


def _chain_generated(model):
    @njit
    def run(args, q, qd, count):
        chain, task = args
        n = q.shape[0]
        ws = np.zeros(1)
        out = _terms(n)
        for _ in range(count):
            model(chain, task, q, qd, ws, out)
            q[0] = 0.3 + 1e-6 * out.M[0, 0]
        return q[0]

    return run


def _ns(fn, *args, count=200_000, repeats=7):
    fn(*args, 10)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args, count)
        best = min(best, time.perf_counter() - t0)
    return 1e9 * best / count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--count",
        type=int,
        default=2_000_000,
        help="calls per timing of the scalar functions (the model's: a tenth)",
    )
    count = ap.parse_args().count
    robot = puma560()
    args = (robot.kernel_data(), robot.tool_point())
    q, qd = np.array([0.3, 0.5, -0.2]), np.array([0.1, 0.2, -0.3])
    generated = _chain_generated(compiled_loop(robot).model_terms)
    n = count
    rows = [
        ("np.tanh (glibc)", _ns(_tanh_chain(_np_tanh, 0.05), 0.05, count=n)),
        ("varigain._numerics.tanh", _ns(_tanh_chain(tanh, 0.05), 0.05, count=n)),
        ("np.tanh, |u| < 0.625", _ns(_tanh_chain(_np_tanh, 0.005), 0.005, count=n)),
        ("_numerics.tanh, |u| < 0.625", _ns(_tanh_chain(tanh, 0.005), 0.005, count=n)),
        ("np.sin + np.cos (glibc)", _ns(_sincos_chain(_np_sincos), 0.7, count=n)),
        ("varigain._numerics.sincos", _ns(_sincos_chain(sincos), 0.7, count=n)),
        ("np.sin + np.cos, independent calls", _ns(_sincos_many(_np_sincos), 0.7, count=n)),
        ("_numerics.sincos, independent calls", _ns(_sincos_many(sincos), 0.7, count=n)),
        ("model terms, generic kernel", _ns(_chain_generic, args, q.copy(), qd, count=n // 10)),
        ("model terms, generated for the PUMA", _ns(generated, args, q.copy(), qd, count=n // 10)),
    ]
    for name, ns in rows:
        print(f"{name:38s} {ns:8.1f} ns per call")


if __name__ == "__main__":
    main()
