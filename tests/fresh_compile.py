"""A kernel compiled afresh in the test's process, for the tests of numba's patched passes."""

import numpy as np
from numba import njit

from varigain.bundles import ModelTerms
from varigain.dynamics import kernels
from varigain.robots import puma560


def chain_terms_compiled_afresh_match_the_cached_kernel() -> None:
    """Compile the generic chain kernel here (not from numba's cache: the patched passes run)
    and check its outputs on the PUMA equal, bit for bit, those of the cached kernel.

    The kernel has loops over joints, branches, arrays, tuples and thousands of arithmetic
    calls: a broad exercise of numba's front end."""
    robot = puma560()
    task = robot.tool_point()
    fresh = njit(kernels.chain_terms.py_func)
    n, m = robot.dof, task.rows.shape[0]
    q, qd = np.array([0.3, -0.5, 1.1]), np.array([0.2, 0.1, -0.4])

    def terms(fn):
        out = ModelTerms(np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros(m),
                         np.zeros((m, n)), np.zeros(m), np.eye(3), np.zeros((0, 0)))  # fmt: skip
        fn(robot.kernel_data(), task, q, qd, kernels.workspace(n), out)
        return out

    got, want = terms(fresh), terms(kernels.chain_terms)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)
