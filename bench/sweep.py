"""Throughput of varigain sweep: a 2000-point sweep of the paper scenario on Dask.

    python bench/sweep.py            # writes bench/sweep.json
    python bench/sweep.py --points 200 --repeat 1
    python bench/sweep.py --memory   # the client's peak memory at 1k, 10k and 100k points

Points: coulomb_scale over 0 .. 0.2 in POINTS/L values, each of the scenario's L controllers,
metrics only, 20 s runs (the plant's RK4 steps a period follow the friction's stiffness: 2 at
the scenario's 0.03, more above). Measured in one process, one after the other: the bare loop
(build and streamed metrics, serially, no engine, no store) on a sample of the points; the
sweep with one local worker; the sweep with two, each the best of ``--repeat`` sweeps (the host
is shared and noisy). Reported: runs per minute, the two-worker speed-up, and the engine's and
store's cost per run over the bare loop. :func:`throughput` is also a part of bench/run.py.

``--memory``: sweeps of 1k, 10k and 100k points of a 10 ms run (the engine and the store, not
the loop), each in a fresh process, and the client process's peak resident memory in each:
flat in the number of points if the client holds no results.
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


def throughput(points: int = 2000, repeat: int = 2) -> dict:
    """Runs per minute of the sweep with one and two local workers, and the bare loop's (doc)."""
    from varigain import scenario
    from varigain.sweep import sweep
    from varigain.sweep.evaluate import run_point
    from varigain.sweep.points import expand

    base, _ = scenario.load_document("paper")
    laws = len(base["controllers"])  # every point runs each of the scenario's controllers
    grid = [f"plant.friction.coulomb_scale=0:0.2:{points // laws}"]
    points = points // laws * laws
    sample = expand(base, grid, [], 0, 0, None)[:: max(1, points // 100)]
    for p in sample[:2]:
        run_point(base, p)  # warm the compiled kernels
    t0 = time.perf_counter()
    for p in sample:
        run_point(base, p)
    bare = (time.perf_counter() - t0) / len(sample)
    out = {"points": points, "bare_loop_s_per_run": bare,
           "bare_runs_per_min_one_core": 60.0 / bare}  # fmt: skip
    for workers in (1, 2):
        walls = []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                res = sweep(base, Path(tmp) / "store", grid, workers=workers,
                            progress=lambda _: None)  # fmt: skip
                walls.append(time.perf_counter() - t0)
            assert res.ran == points and res.failed == 0
        wall = min(walls)
        out[f"workers_{workers}"] = {
            "wall_s": wall, "runs_per_min": 60.0 * points / wall,
            "overhead_s_per_run": wall * workers / points - bare, "walls_s": walls,
        }  # fmt: skip
        print(f"{workers} worker(s): {wall:.1f} s, {60 * points / wall:.0f} runs/min",
              flush=True)  # fmt: skip
    out["speedup_two_workers"] = out["workers_1"]["wall_s"] / out["workers_2"]["wall_s"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "sweep.json"))
    ap.add_argument("--memory", action="store_true")
    ap.add_argument("--memory-points", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_points:
        return _one_memory(args.memory_points)
    if args.memory:
        return _memory(Path(args.out).with_name("sweep_memory.json"))

    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version()},
           **throughput(args.points, args.repeat)}  # fmt: skip
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    bare = out["bare_loop_s_per_run"]
    print(
        f"bare loop {bare * 1e3:.1f} ms a run ({60 / bare:.0f} runs/min on one core); "
        f"two workers {out['speedup_two_workers']:.2f}x one; written {args.out}"
    )
    return 0


def _one_memory(points: int) -> int:
    """One sweep of ``points`` points (half the scales, two controllers); prints the peak RSS."""
    import resource

    from varigain import scenario
    from varigain.sweep import sweep

    doc, _ = scenario.load_document("planar")
    doc = scenario.apply_overrides(doc, ["simulation.horizon=0.01", "metrics.steady_start=0.005"])
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = sweep(doc, Path(tmp) / "s", [f"plant.friction.coulomb_scale=0:0.3:{points // 2}"],
                    progress=lambda _: None)  # fmt: skip
        wall = time.perf_counter() - t0
    assert res.ran == points and res.failed == 0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB
    print(json.dumps({"points": points, "peak_rss_bytes": peak, "wall_s": wall}))
    return 0


def _memory(path: Path) -> int:
    import subprocess

    rows = []
    for n in (1_000, 10_000, 100_000):
        done = subprocess.run([sys.executable, __file__, "--memory-points", str(n)], check=True,
                              capture_output=True, text=True)  # fmt: skip
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(f"{n} points: client peak {rows[-1]['peak_rss_bytes'] / 2**20:.0f} MiB, "
              f"{rows[-1]['wall_s']:.0f} s", flush=True)  # fmt: skip
    growth = (rows[-1]["peak_rss_bytes"] - rows[0]["peak_rss_bytes"]) / (99_000)
    out = {"runs": rows, "growth_bytes_per_point": growth}
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"growth {growth:.0f} B a point from 1k to 100k points; written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
