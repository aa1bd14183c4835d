"""Two of numba's front-end passes, made to take time linear in the function's size.

The loop's kernels are inlined into one function per loop form (:mod:`varigain._numba_inline`
says why), about 1200 blocks and 19,000 statements for the paper's PUMA. Two of numba 0.68's
passes over it are quadratic in that size:

* **SSA reconstruction** (``ssa._run_ssa``) fixes one variable with several definitions at a
  time, and each time rewrites every block twice (fresh names for its definitions, then its
  uses bound to the reaching definition): O(variables x statements), 6.8 s of the paper's
  loop form. A block where the variable is neither assigned nor used comes out of both
  rewrites as it went in, so this version rewrites only the blocks where it occurs, found once
  for all variables before the first: the same statements in the same order, the same fresh
  names, the same phi nodes (0.3 s). A block that receives a phi node is a new block, as in
  numba's version, so the IR passed in is never changed.
* **Liveness** (``analysis.compute_live_map``, run after every IR rewrite) unions sets of
  variable names along every edge until nothing changes: O(blocks x variables) set work per
  call. This version runs the same fixed points on bit sets (Python integers, one bit per
  variable), and returns the same sets.

:func:`apply` installs both when the installed numba's functions are the ones they were
written against (their source compared); otherwise numba is left as it is. They are installed
for the whole process, as numba has one compiler: other numba code in it compiles with them
too, to the same IR. The tests compare each with numba's own on a kernel's compile.
"""

from __future__ import annotations

import hashlib
import inspect
from collections import defaultdict
from typing import Any

#: sha256 of the source of the numba 0.68 functions replaced or relied on: another numba,
#: another algorithm perhaps, and then nothing is patched.
_SSA = {
    "_run_ssa": "c497422bcf049990385d56f5f80ea09333611256e7aae6d44645a76dc482c89a",
    "_fresh_vars": "4a4d13bc0ec57cfb746668f40dca0f198870651df0f81b94f96fee5862836987",
    "_fix_ssa_vars": "3f183045a5355bf4eac8b8c0bea8537abf78f73cb2c274700670f01b67e94ac4",
    "_run_block_rewrite": "d17efdbed57062bf010a00aff1cffcf86edd06c55a9a48fa740845513f4b1a3c",
    "_run_ssa_block_pass": "b48d590f81cc8b20eec89e93e56d484f0d45210c5646bdb10850afecafa7fe24",
    "_FreshVarHandler": "8b6650f7113790e5126335f84a7bc903bcfd3715fd88183b810bf09b99385106",
    "_FixSSAVars": "4113314a369d1dea062a3ccca2c59d95c9c203713f28311f8f20a4f3aa48ba18",
}
_ANALYSIS = {
    "compute_live_map": "713c4c094977e93b7ade48a478eb9b94168786ad9b440906b8e95b7fc0487a2a",
}

_APPLIED: list[bool] = []
#: numba's own functions, by name, kept for the tests that compare them with these.
ORIGINAL: dict[str, Any] = {}


def source_digest(obj: object) -> str:
    """sha256 of ``obj``'s source: which numba a patch was written against."""
    return hashlib.sha256(inspect.getsource(obj).encode()).hexdigest()  # type: ignore[arg-type]


def _occurrences(blocks: dict[int, Any], names: Any) -> dict[str, list[int]]:
    """The labels of the blocks in which each of ``names`` is assigned or used, in block order."""
    wanted = set(names)
    where: dict[str, list[int]] = defaultdict(list)
    for label, blk in blocks.items():
        seen = set()
        for stmt in blk.body:
            for var in stmt.list_vars():
                name = var.name
                if name in wanted and name not in seen:
                    seen.add(name)
                    where[name].append(label)
    return where


def _make_run_ssa(ssa: Any) -> Any:
    ir = ssa.ir

    def rewrite(blocks: dict[int, Any], labels: list[int], states: dict[str, Any],
                handler: Any) -> dict[int, Any]:  # fmt: skip
        """``ssa._run_block_rewrite`` on the blocks of ``labels`` only; the others kept."""
        newblocks = dict(blocks)
        for label in labels:
            blk = blocks[label]
            newblk = ir.Block(scope=blk.scope, loc=blk.loc)
            states["label"] = label
            states["block"] = blk
            newblk.body = list(ssa._run_ssa_block_pass(states, blk, handler))
            newblocks[label] = newblk
        return newblocks

    def fresh_vars(blocks: dict[int, Any], varname: str, labels: list[int]) -> Any:
        states = ssa._make_states(blocks)
        states["varname"] = varname
        states["defmap"] = defmap = defaultdict[int, list[Any]](list)
        return rewrite(blocks, labels, states, ssa._FreshVarHandler()), defmap

    def fix_ssa_vars(blocks: dict[int, Any], varname: str, defmap: Any, cfg: Any,
                     df_plus: Any, cache_list_vars: Any, labels: list[int]) -> Any:  # fmt: skip
        states = ssa._make_states(blocks)
        states["varname"] = varname
        states["defmap"] = defmap
        states["phimap"] = phimap = defaultdict[int, list[Any]](list)
        states["cfg"] = cfg
        states["phi_locations"] = ssa._compute_phi_locations(df_plus, defmap)
        newblocks = rewrite(blocks, labels, states, ssa._FixSSAVars(cache_list_vars))
        for label, philist in phimap.items():
            cur = newblocks[label]
            newblk = ir.Block(scope=cur.scope, loc=cur.loc)  # never the caller's block
            newblk.body = philist + cur.body
            newblocks[label] = newblk
        return newblocks

    def run_ssa(blocks: dict[int, Any]) -> dict[int, Any]:
        """``ssa._run_ssa``, each variable's rewrites on the blocks where it occurs."""
        if not blocks:
            return {}
        cfg = ssa.compute_cfg_from_blocks(blocks)
        df_plus = ssa._iterated_domfronts(cfg)
        violators = ssa._find_defs_violators(blocks, cfg)
        cache_list_vars = ssa._CacheListVars()
        # a variable's rewrites add and rename only its own versions, so where the others
        # occur does not change from one variable to the next
        where = _occurrences(blocks, violators)
        for varname in violators:
            labels = where[varname]
            blocks, defmap = fresh_vars(blocks, varname, labels)
            blocks = fix_ssa_vars(blocks, varname, defmap, cfg, df_plus, cache_list_vars,
                                  labels)  # fmt: skip
        if ssa.compute_cfg_from_blocks(blocks) != cfg:
            raise ssa.errors.CompilerError("CFG mutated in SSA pass")
        return blocks

    return run_ssa


def _bits_of(names: Any, index: dict[str, int]) -> int:
    b = 0
    for name in names:
        i = index.get(name)
        if i is None:
            i = index[name] = len(index)
        b |= 1 << i
    return b


def compute_live_map(cfg: Any, blocks: Any, var_use_map: Any, var_def_map: Any) -> Any:
    """``analysis.compute_live_map`` on bit sets: the variables alive at each block's entry.

    The same two fixed points: the definitions and uses that reach each block's entry, pushed
    forward along the edges; then the live variables, pushed backward, kept where a definition
    reaches the predecessor and not defined in it.
    """
    topo = cfg.topo_order()
    index: dict[str, int] = {}
    use = {k: _bits_of(v, index) for k, v in var_use_map.items()}
    defs = {k: _bits_of(v, index) for k, v in var_def_map.items()}
    reach: dict[Any, int] = defaultdict(int)
    changed = True
    while changed:
        changed = False
        for k in topo:
            here = reach[k] | defs[k] | use[k]
            if here != reach[k]:
                reach[k], changed = here, True
            for out, _ in cfg.successors(k):
                after = reach[out] | here
                if after != reach[out]:
                    reach[out], changed = after, True
    live = {k: _bits_of(var_use_map[k], index) for k in blocks}
    changed = True
    while changed:
        changed = False
        for k in reversed(topo):
            here = live[k]
            for inc, _ in cfg.predecessors(k):
                after = live[inc] | (here & reach[inc] & ~defs[inc])
                if after != live[inc]:
                    live[inc], changed = after, True
    names = sorted(index, key=index.__getitem__)
    return {k: _names_of(b, names) for k, b in live.items()}


def _names_of(b: int, names: list[str]) -> set[str]:
    out = set()
    while b:
        low = b & -b
        out.add(names[low.bit_length() - 1])
        b ^= low
    return out


def apply() -> bool:
    """Install both rewrites once per process; True when they are in place."""
    if _APPLIED:
        return _APPLIED[0]
    from numba.core import analysis, ir_utils, ssa

    try:
        same = all(source_digest(getattr(ssa, n)) == d for n, d in _SSA.items())
        same = same and all(source_digest(getattr(analysis, n)) == d for n, d in _ANALYSIS.items())
    except (OSError, TypeError):  # no source to read (a frozen install): leave numba alone
        same = False
    if not same or ir_utils.compute_live_map is not analysis.compute_live_map:
        _APPLIED.append(False)
        return False
    ORIGINAL.update(_run_ssa=ssa._run_ssa, compute_live_map=analysis.compute_live_map)
    ssa._run_ssa = _make_run_ssa(ssa)
    analysis.compute_live_map = ir_utils.compute_live_map = compute_live_map
    _APPLIED.append(True)
    return True
