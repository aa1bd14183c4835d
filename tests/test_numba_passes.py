"""Numba's SSA and liveness passes in linear time (varigain._numba_passes): the same results."""

import copy

import numba
import pytest
from fresh_compile import chain_terms_compiled_afresh_match_the_cached_kernel
from numba.core import analysis, ir_utils, ssa

from varigain import _numba_passes as passes


def test_the_rewrites_are_in_place_for_the_numba_they_were_written_for():
    if not numba.__version__.startswith("0.68."):
        pytest.skip(f"numba {numba.__version__}: check numba_passes against its source")
    assert passes.apply() is True
    assert ssa._run_ssa is not passes.ORIGINAL["_run_ssa"]
    assert analysis.compute_live_map is passes.compute_live_map
    assert ir_utils.compute_live_map is passes.compute_live_map


def _text(blocks):
    return [(label, [str(stmt) for stmt in blk.body]) for label, blk in blocks.items()]


def test_a_kernels_compile_gets_the_same_ssa_and_live_variables_from_both(monkeypatch):
    """Every SSA and liveness call while the generic chain kernel compiles, run both ways.

    The kernel has loops over joints, branches and many variables assigned more than once:
    each call's result must be the same IR (statements, names, phi nodes, in order) and the
    same sets of live variables, and the compiled kernel the same numbers.
    """
    if not passes.apply():
        pytest.skip("numba_passes is not in place for this numba")
    rewritten_ssa = ssa._run_ssa
    calls = {"ssa": 0, "live": 0}

    def both_ssa(blocks):
        ours, theirs = copy.deepcopy(blocks), copy.deepcopy(blocks)  # each names afresh
        a, b = rewritten_ssa(ours), passes.ORIGINAL["_run_ssa"](theirs)
        assert list(a) == list(b) and _text(a) == _text(b)
        calls["ssa"] += 1
        return rewritten_ssa(blocks)

    def both_live(cfg, blocks, uses, defs):
        a = passes.compute_live_map(cfg, blocks, uses, defs)
        assert a == passes.ORIGINAL["compute_live_map"](cfg, blocks, uses, defs)
        calls["live"] += 1
        return a

    monkeypatch.setattr(ssa, "_run_ssa", both_ssa)
    monkeypatch.setattr(analysis, "compute_live_map", both_live)
    monkeypatch.setattr(ir_utils, "compute_live_map", both_live)
    chain_terms_compiled_afresh_match_the_cached_kernel()
    assert calls["ssa"] >= 1 and calls["live"] >= 10


def test_the_live_map_of_a_loop_with_a_branch_is_numbas():
    """A small function whose variables live across a loop's back edge and a branch."""
    if not passes.apply():
        pytest.skip("numba_passes is not in place for this numba")

    def f(x, k):
        s, t = 0.0, 1.0
        for i in range(k):
            if x[i] > 0.0:
                s += x[i]
            else:
                t *= x[i]
        return s - t

    from numba.core import compiler

    func_ir = compiler.run_frontend(f)
    cfg = analysis.compute_cfg_from_blocks(func_ir.blocks)
    usedefs = analysis.compute_use_defs(func_ir.blocks)
    ours = passes.compute_live_map(cfg, func_ir.blocks, usedefs.usemap, usedefs.defmap)
    theirs = passes.ORIGINAL["compute_live_map"](cfg, func_ir.blocks, usedefs.usemap,
                                                 usedefs.defmap)  # fmt: skip
    assert ours == theirs and any(ours.values())
