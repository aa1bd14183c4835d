"""Start-up cost of data that change: a sweep over the PUMA's link-3 mass, 10 variants.

Each variant is a robot whose data no compiled kernel has seen. With ``kernel="auto"`` it runs
the loop compiled for the robot's shape (3 joints, 3 task rows), whose data are arrays, so a
new variant costs no compilation; ``kernel="robot"`` generates and compiles a loop for each
variant's data (the way every run went before). The table gives, per variant, the wall time of
its first simulate() call minus that of a second identical call (the start-up), and the
real-time factor of the second.

    python bench/variants.py            # 10 variants, auto against robot
    python bench/variants.py --quick    # 3 variants, auto only
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from varigain import scenario
from varigain.sim.simulate import simulate


def variants(count: int) -> list[float]:
    return [1.0 + 0.02 * (k + 1) for k in range(count)]  # link-3 mass scale: 1.02 .. 1.20


def sweep(exp, kernel: str, scales: list[float]) -> list[dict]:
    rows = []
    c = replace(exp.controllers[1], model=None)  # the controller knows each variant exactly
    for s in scales:
        robot = exp.robot.with_mismatch(link_mass_scale=[1.0, 1.0, s])
        plant = replace(exp.plant, robot=replace(robot, drives=exp.plant.robot.drives))
        t0 = time.perf_counter()
        simulate(plant, c, exp.trajectory, exp.q0, exp.settings, kernel=kernel)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = simulate(plant, c, exp.trajectory, exp.q0, exp.settings, kernel=kernel)
        second = time.perf_counter() - t0
        rows.append({"link3_mass_scale": s, "startup_s": first - second,
                     "real_time_factor": res.real_time_factor})  # fmt: skip
        print(
            f"  {kernel:<6} scale {s:.2f}: start-up {first - second:6.2f} s, "
            f"{res.real_time_factor:6.0f}x real time",
            flush=True,
        )
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 variants, auto only")
    parser.add_argument("--out", default=str(Path(__file__).with_name("variants.json")))
    args = parser.parse_args()
    exp = scenario.build(scenario.load_document("paper")[0])
    simulate(exp.plant, exp.controllers[1], exp.trajectory, exp.q0, exp.settings)  # warm
    scales = variants(3 if args.quick else 10)
    out = {"auto": sweep(exp, "auto", scales)}
    if not args.quick:
        import os

        # the per-variant generation compiles into a fresh cache, as for a new user
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["VARIGAIN_CACHE_DIR"] = tmp
            out["robot"] = sweep(exp, "robot", scales)
    for kind, rows in out.items():
        start = statistics.median(r["startup_s"] for r in rows)
        rtf = statistics.median(r["real_time_factor"] for r in rows)
        print(f"{kind:<6}: median start-up per variant {start:.2f} s, {rtf:.0f}x real time")
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
