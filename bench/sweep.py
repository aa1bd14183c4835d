"""Throughput of varigain sweep: a 2000-point sweep of the paper scenario on Dask.

    python bench/sweep.py            # writes bench/sweep.json
    python bench/sweep.py --points 200

Points: coulomb_scale over POINTS/2 values, both controllers, metrics only, 20 s runs. Measured
in one process, one after the other: the bare loop (build and streamed metrics, serially, no
engine, no store) on a sample of the points; the sweep with one local worker; the sweep with
two. Reported: runs per minute, the two-worker speed-up, and the engine's and store's cost
per run over the bare loop.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# the bare loop runs on one core, as each Dask worker does (Dask's nanny sets these for its
# workers); left alone, OpenBLAS spins a second thread and the bare figure uses two cores
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--out", default=str(HERE / "sweep.json"))
    args = ap.parse_args()

    from varigain import scenario
    from varigain.sweep import sweep
    from varigain.sweep.evaluate import run_point
    from varigain.sweep.points import expand

    base, _ = scenario.load_document("paper")
    grid = [f"plant.friction.coulomb_scale=0:0.2:{args.points // 2}"]
    sample = expand(base, grid, [], 0, 0, None)[:: max(1, args.points // 100)]
    for p in sample[:2]:
        run_point(base, p)  # warm the compiled kernels
    t0 = time.perf_counter()
    for p in sample:
        run_point(base, p)
    bare = (time.perf_counter() - t0) / len(sample)
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version()},
           "points": args.points, "bare_loop_s_per_run": bare,
           "bare_runs_per_min_one_core": 60.0 / bare}  # fmt: skip
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = sweep(base, Path(tmp) / "store", grid, workers=workers, progress=lambda _: None)
            wall = time.perf_counter() - t0
        assert res.ran == args.points and res.failed == 0
        out[f"workers_{workers}"] = {
            "wall_s": wall, "runs_per_min": 60.0 * args.points / wall,
            "overhead_s_per_run": wall * workers / args.points - bare,
        }  # fmt: skip
        print(f"{workers} worker(s): {wall:.1f} s, {60 * args.points / wall:.0f} runs/min",
              flush=True)  # fmt: skip
    out["speedup_two_workers"] = out["workers_1"]["wall_s"] / out["workers_2"]["wall_s"]
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"bare loop {bare * 1e3:.1f} ms a run ({60 / bare:.0f} runs/min on one core); "
        f"two workers {out['speedup_two_workers']:.2f}x one; written {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
