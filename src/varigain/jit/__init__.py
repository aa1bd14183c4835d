"""The code generator: kernels traced on symbols, emitted as Python, compiled and cached.

:mod:`.trace` and :mod:`.polynomial` run the kernels on symbols, :mod:`.emit` writes the
straight-line modules, :mod:`.cache` keeps them as files.

Its contract:

* **One algorithm.** :func:`varigain.dynamics.kernels.chain_terms` is the only model code;
  :mod:`.emit` specialises it for one robot and never holds a second copy.
* **Number types.** The kernel's Python original (:func:`.trace.chain_terms_twin`) runs on
  any number type with ``+ - * /``, negation, comparisons and ``.sincos()``: floats (compiled
  by numba), the tracer's symbols (``trace._Sym``), polynomials in the joints' sines
  and cosines (:mod:`.polynomial`), and the design's intervals
  (:mod:`varigain.design.interval`). Each is tested (tests/test_codegen.py, test_design.py).
* **Equal results.** A generated model equals the generic kernel to a few ulp of each
  output's range (polynomials) or bit for bit (the traced tape), tested per shipped robot.
* **Keys.** A generated module is keyed by its source and the hash of the varigain files
  its import closure reaches (:func:`.cache.source_fingerprint`), so a changed kernel never
  runs stale and a changed report recompiles nothing.
* **Failure.** A loop that cannot be generated runs the loop for its shape and warns with
  :class:`varigain.sim.forms.GeneratorFallback`, which names the cost.
"""
