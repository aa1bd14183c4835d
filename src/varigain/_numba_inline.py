"""Numba's inliner, made to copy a callee's IR in linear time (the loop compiles in 0.6x).

The loop's kernels are inlined into it at the level of numba's IR (``inline="always"``), so
that the generated loop's n and m are constants in the law's code: measured with
``bench/run.py``'s drives A/B, the loop runs 2x slower with the kernels called out of line.
Numba 0.68's ``InlineWorker.inline_ir`` copies the callee's IR block by block, each block with
``copy.deepcopy`` and a memo of its own, so every block copies the whole scope (every variable
of the callee) again: O(blocks x variables) per call site, numba issue #8989. For the fully
inlined ``_samples`` of a generated loop that copying was half of numba's time.

:func:`apply` rewrites that one loop of ``inline_ir`` to copy all blocks with one memo: the
copy is the same IR (one scope shared by the blocks, as in the callee itself), made once.
Measured on the PUMA 560's paper run (``varigain run paper --controller variable``, this
project's 2-core machine): a new loop form 64 s -> 50 s with numba's cache warm, 143 s ->
88 s cold, peak memory 1.5 GB -> 0.86 GB; the metrics are the same bit for bit. Where the
installed numba's source differs from the one rewritten, nothing is patched: the compile is
then as slow as numba's own, never different.
"""

from __future__ import annotations

import inspect
import textwrap

#: The loop of numba 0.68's ``InlineWorker.inline_ir.copy_ir`` (dedented by one level) and
#: its rewrite with one memo for all blocks.
_COPY_PER_BLOCK = """\
        for block_label, block in the_ir.blocks.items():
            new_block = copy.deepcopy(the_ir.blocks[block_label])
"""
_COPY_WITH_ONE_MEMO = """\
        memo = {}
        for block_label, block in the_ir.blocks.items():
            new_block = copy.deepcopy(the_ir.blocks[block_label], memo)
"""

_APPLIED: list[bool] = []
#: numba's own ``inline_ir``, kept for the test that compares the two.
_ORIGINAL: list[object] = []


def apply() -> bool:
    """Patch numba's inliner once per process; True when the patch is in place."""
    if _APPLIED:
        return _APPLIED[0]
    from numba.core import inline_closurecall

    worker = inline_closurecall.InlineWorker
    try:
        source = textwrap.dedent(inspect.getsource(worker.inline_ir))
    except (OSError, TypeError):  # no source to read (a frozen install): leave numba as it is
        _APPLIED.append(False)
        return False
    if source.count(_COPY_PER_BLOCK) != 1:
        _APPLIED.append(False)
        return False
    namespace: dict[str, object] = {}
    code = compile(source.replace(_COPY_PER_BLOCK, _COPY_WITH_ONE_MEMO),
                   inline_closurecall.__file__, "exec")  # fmt: skip
    exec(code, vars(inline_closurecall), namespace)  # noqa: S102 -- numba's own source, rewritten
    _ORIGINAL.append(worker.inline_ir)
    worker.inline_ir = namespace["inline_ir"]
    _APPLIED.append(True)
    return True
