"""Speed of the paper's closed loop: varigain against the peers, in one run on one machine.

Also, in the full run: the whole `varigain paper` cold and warm, a sweep's throughput
(bench/sweep.py) and the shipped systems against SciPy (bench/systems.py).

    python bench/run.py            # full run, writes bench/results.json
    python bench/run.py --smoke    # short horizons, only installed peers (CI keeps it working);
                                   # writes bench/results-smoke.json, never the full run's table

Every peer computes the same closed loop (bench/peers.py); its tracking errors are compared
with varigain's over the same horizon before its speed is reported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))  # the Pinocchio model builder of the tests
sys.path.insert(0, str(HERE))

from varigain import scenario  # noqa: E402
from varigain.sim.simulate import simulate  # noqa: E402
from varigain.sim.step import ControllerStep  # noqa: E402

# agreement of each peer's task errors with varigain's, max over the horizon [m]. Pinocchio and
# the Robotics Toolbox run the same RK4 stages, so they agree to rounding. MuJoCo cannot
# re-evaluate friction and contact inside its RK4 stages (they are held over each 1 ms step):
# measured 6e-6 to 7e-5 m with the near-true Coulomb sign (v_s = 1e-4 rad/s; 4e-6 to 2e-5 m at
# the first default 1e-2); 1e-4 m is a sixth of the variable-gain steady RMS error on x.
TOLERANCE = {"pinocchio": 1e-9, "rtb": 1e-9, "mujoco": 1e-4}


def paper_experiment(horizon: float | None = None):
    """The paper's two controllers (the scenario's designed one runs the same loop)."""
    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["constant", "variable"])
    if horizon is not None:
        exp = replace(exp, settings=replace(exp.settings, horizon=horizon))
    return exp


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def cli_time(cache_dir: str | None, out: Path, designs: str, command: str = "paper") -> float:
    """Seconds of one ``varigain COMMAND`` (``paper``, or ``design paper``) in a fresh process.

    ``cache_dir``: an empty compile cache (a cold start), or None for the usual one;
    ``designs``: the a_max = "auto" design cache it uses.
    """
    env = {**os.environ, "VARIGAIN_DESIGN_CACHE": designs}
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "varigain.app.cli", *command.split(), "--out", str(out),
                    "--force"], check=True, env=env, stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def step_latency(exp, repeats: int) -> float:
    c = exp.controllers[1]
    res = simulate(exp.plant, c, exp.trajectory, exp.q0, replace(exp.settings, horizon=1.0))
    st = ControllerStep(exp.robot, c, exp.trajectory, exp.settings.control_period)
    q, qd, f = res.q[500].copy(), res.qd[500].copy(), res.force[500].copy()
    st.step(0.5, q, qd, f)
    batches = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(2000):
            st.step(0.5, q, qd, f)
        batches.append((time.perf_counter() - t0) / 2000)
    return float(np.median(batches))


def drives_ab(horizon: float, repeats: int) -> dict:
    """The drives law against the paper's variable law, A/B interleaved in one run.

    The issue's budget: the loop with "drives" at most 15 % over the variable law, the single
    step at or under 2.5 us. Both with and without the disturbance observer.
    """
    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["variable", "drives"])
    exp = replace(exp, settings=replace(exp.settings, horizon=horizon))
    var, drv = exp.controllers
    plain = replace(drv, room=replace(drv.room, observer=0.0))
    laws = {"variable": var, "drives": drv, "drives without observer": plain}
    walls: dict[str, list[float]] = {k: [] for k in laws}
    for c in laws.values():  # warm-up: compiled and cached
        simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
    for _ in range(repeats):
        for k, c in laws.items():
            t0 = time.perf_counter()
            simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)
            walls[k].append(time.perf_counter() - t0)
    out: dict = {k: {"wall_s": float(np.median(w)), "real_time_factor": horizon / np.median(w)}
                 for k, w in walls.items()}  # fmt: skip
    for k in ("drives", "drives without observer"):
        out[k]["over_variable"] = out[k]["wall_s"] / out["variable"]["wall_s"] - 1.0
    for k, c in (("variable", var), ("drives", drv)):
        out[k]["step_latency_us"] = 1e6 * step_latency(replace(exp, controllers=(c, c)),
                                                       7 if repeats < 5 else 25)  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="short horizons, fewer repeats")
    ap.add_argument(
        "--out",
        help="where to write (default bench/results.json, or "
        "bench/results-smoke.json with --smoke)",
    )
    args = ap.parse_args()
    if args.out is None:  # a smoke run's short horizons must not replace the full table
        args.out = str(HERE / ("results-smoke.json" if args.smoke else "results.json"))
    smoke = args.smoke
    repeats = 2 if smoke else 5
    horizon = 1.0 if smoke else 20.0
    peer_h = {"pinocchio": 0.2 if smoke else 2.0, "rtb": 0.05 if smoke else 0.5,
              "mujoco": 0.2 if smoke else 2.0}  # fmt: skip

    exp = paper_experiment(horizon)
    out: dict = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                             "cpus": os.cpu_count(), "python": platform.python_version()},
                 "smoke": smoke, "varigain": {}, "peers": {}}  # fmt: skip
    print(f"machine: {out['machine']}")
    # 1. varigain's compiled loop, per controller (warm: the kernels are compiled and cached).
    # The wall time is that of the whole simulate() call: arrays, loop and Result.
    for c in exp.controllers:
        for kernel in ("robot", "structure", "generic"):

            def run(c=c, kernel=kernel):
                return simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings,
                                kernel=kernel)  # fmt: skip

            run()  # warm-up
            wall = median_time(run, repeats)
            key = c.name if kernel == "robot" else f"{c.name} ({kernel} loop)"
            out["varigain"][key] = {"horizon_s": horizon, "wall_s": wall,
                                    "real_time_factor": horizon / wall}  # fmt: skip
    out["varigain"]["step_latency_us"] = 1e6 * step_latency(exp, 7 if smoke else 25)
    out["varigain"]["drives_ab"] = drives_ab(horizon, repeats if smoke else 2 * repeats + 1)
    # 2. the whole `varigain paper` job: warm (compiled kernels, its design cached), and cold
    # (empty compile and design caches: the design of its a_max = "auto" controller included);
    # and `varigain design paper`, certificate included (#11 asks for under 30 s)
    if not smoke:
        with tempfile.TemporaryDirectory() as tmp:
            cli_time(None, Path(tmp) / "warmup", tmp + "/designs")
            warm = [cli_time(None, Path(tmp) / "warm", tmp + "/designs") for _ in range(3)]
            out["varigain"]["paper_cli_warm_s"] = float(np.median(warm))
            out["varigain"]["paper_cli_cold_s"] = cli_time(tmp + "/cache", Path(tmp) / "cold",
                                                           tmp + "/cold-designs")  # fmt: skip
            runs = [cli_time(None, Path(tmp) / "design", tmp + "/d", "design paper")
                    for _ in range(2)]  # fmt: skip
            out["varigain"]["design_cli_s"] = {"runs": runs, "best": min(runs)}
    # 3. peers, each on its own horizon, checked against varigain on the same horizon
    import peers

    runners = {"pinocchio": peers.pinocchio_loop, "rtb": peers.rtb_loop,
               "mujoco": peers.mujoco_loop}  # fmt: skip
    for name, fn in runners.items():
        h = peer_h[name]
        short = replace(exp, settings=replace(exp.settings, horizon=h))
        if name == "mujoco":
            short = peers.mujoco_compatible(short)
        try:
            fn(replace(short, settings=replace(short.settings, horizon=0.01)), 0, 0.01)  # warm-up
            for i, c in enumerate(short.controllers):
                ref = simulate(short.plant, c, short.trajectory, short.q0, short.settings)
                t0 = time.perf_counter()
                errors = fn(short, i, h)
                wall = time.perf_counter() - t0
                diff = float(np.abs(errors - ref.error).max())
                ok = diff <= TOLERANCE[name]
                ours = out["varigain"][c.name]["real_time_factor"]
                out["peers"].setdefault(name, {})[c.name] = {
                    "horizon_s": h, "wall_s": wall, "real_time_factor": h / wall,
                    "max_error_difference_m": diff, "tolerance_m": TOLERANCE[name],
                    "agrees": ok, "varigain_speedup": ours / (h / wall) if ok else None,
                }  # fmt: skip
        except ImportError as exc:
            out["peers"][name] = {"skipped": f"not installed ({exc.name}); pip install '.[bench]'"}
    try:
        h = peer_h["mujoco"]
        mj = peers.mujoco_compatible(exp)
        wall = median_time(lambda: peers.mujoco_floor(mj, h), repeats)
        out["peers"]["mujoco_floor"] = {"horizon_s": h, "wall_s": wall,
                                        "real_time_factor": h / wall}  # fmt: skip
    except ImportError:
        pass
    # 4. varigain's own MuJoCo plant (plant.engine = "mujoco"): the same controller through
    # the external-plant interface, one sample at a time in Python, beside the compiled plant
    try:
        from varigain.sim.mujoco_plant import simulate_mujoco

        h = peer_h["mujoco"]
        short = replace(exp, settings=replace(exp.settings, horizon=h))
        for c in short.controllers:

            def run_mj(c=c):
                return simulate_mujoco(short.plant, c, short.trajectory, short.q0, short.settings)

            run_mj()  # warm-up
            wall = median_time(run_mj, repeats)
            ours = out["varigain"][c.name]["real_time_factor"]
            out["varigain"].setdefault("mujoco_plant", {})[c.name] = {
                "horizon_s": h, "wall_s": wall, "real_time_factor": h / wall,
                "builtin_faster": ours / (h / wall)}  # fmt: skip
    except ImportError as exc:
        out["varigain"]["mujoco_plant"] = {"skipped": f"not installed ({exc.name})"}
    # 5. another arm: the Panda (7 dof, redundant) scenario, varigain's loop against the same
    # loop written over Pinocchio (the NumpyLoop with its terms and ABA), median of 7
    try:
        out["other_arms"] = {"panda": panda_row(smoke, 3 if smoke else 7)}
    except ImportError as exc:
        out["other_arms"] = {"panda": {"skipped": f"not installed ({exc.name})"}}
    # 6. TSID's torque-bounded QP (the report's peer row) and the drives law, in the same run:
    # the QP loop in Python behind the stepped plant, the drives law compiled and, to separate
    # the plant's share, through the same stepped plant and Python loop
    out["tsid"] = tsid_row(1.0 if smoke else 5.0, repeats)
    # 7. a sweep's throughput on Dask (bench/sweep.py) and 8. the shipped systems against
    # SciPy (bench/systems.py), so that the table holds everything from one run; minutes
    # each, so not in the smoke run
    if not smoke:
        import sweep
        import systems

        out["sweep"] = sweep.throughput()
        out["systems"] = systems.system_rows()
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print_table(out)
    print(f"written {args.out}")
    bad = [n for n, r in out["peers"].items() for c in r.values()
           if isinstance(c, dict) and c.get("agrees") is False]  # fmt: skip
    if bad:
        print(f"peers that do not compute the same loop: {sorted(set(bad))}")
        return 1
    return 0


def tsid_row(horizon: float, repeats: int) -> dict:
    """Real-time factors of TSID's QP loop and of the drives law on the paper scenario."""
    from varigain.errors import ConfigError
    from varigain.peers.tsid_qp import TsidPeer
    from varigain.sim.external import SteppedPlant, simulate_external

    doc, _ = scenario.load_document("paper")
    exp = scenario.build(doc, only=["drives"])
    exp = replace(exp, settings=replace(exp.settings, horizon=horizon))
    (drives,) = exp.controllers
    peer = TsidPeer("tsid", drives.gains.kp, drives.room.utilisation, model=exp.robot)

    def external(c):
        return simulate_external(SteppedPlant(exp.plant, exp.settings.plant_substeps),
                                 exp.plant.robot, c, exp.trajectory, exp.q0, exp.settings,
                                 sensor=exp.plant.sensor)  # fmt: skip

    try:
        external(peer)  # warm-up (and the check that tsid works)
    except ConfigError as exc:
        return {"skipped": str(exc)}
    runs = {"tsid QP (Python loop, stepped plant)": lambda: external(peer),
            "drives law (Python loop, stepped plant)": lambda: external(drives),
            "drives law (compiled loop)": lambda: simulate(exp.plant, drives, exp.trajectory,
                                                           exp.q0, exp.settings)}  # fmt: skip
    for fn in runs.values():
        fn()
    row = {k: {"horizon_s": horizon, "real_time_factor": horizon / median_time(fn, repeats)}
           for k, fn in runs.items()}  # fmt: skip
    row["compiled_drives_over_tsid"] = (row["drives law (compiled loop)"]["real_time_factor"]
                                        / row["tsid QP (Python loop, stepped plant)"]
                                        ["real_time_factor"])  # fmt: skip
    return row


def panda_row(smoke: bool, repeats: int) -> dict:
    """The panda scenario's variable law: varigain's real-time factor beside Pinocchio's."""
    import peers

    from varigain.robots.urdf import packaged_urdf

    packaged_urdf("panda")  # the robots extra, or a ConfigError naming it
    doc, _ = scenario.load_document("panda")
    horizon = 1.0 if smoke else 20.0
    exp = scenario.build(scenario.apply_overrides(doc, [f"simulation.horizon={horizon}",
                                                        "metrics.steady_start=0.5"]))  # fmt: skip
    i = [c.name for c in exp.controllers].index("variable")
    c = exp.controllers[i]

    def run():
        return simulate(exp.plant, c, exp.trajectory, exp.q0, exp.settings)

    ref = run()  # warm-up (compiles the Panda's loop)
    wall = median_time(run, repeats)
    h = 0.2 if smoke else 2.0
    short = replace(exp, settings=replace(exp.settings, horizon=h))
    t0 = time.perf_counter()
    errors = peers.pinocchio_loop(short, i, h)
    peer_wall = time.perf_counter() - t0
    diff = float(np.abs(errors - ref.error[: errors.shape[0]]).max())
    ours = horizon / wall
    return {"horizon_s": horizon, "wall_s": wall, "real_time_factor": ours,
            "pinocchio": {"horizon_s": h, "wall_s": peer_wall, "real_time_factor": h / peer_wall,
                          "max_error_difference_m": diff},
            "varigain_speedup": ours / (h / peer_wall)}  # fmt: skip


def print_table(out: dict) -> None:
    print(f"\n{'loop':<28} {'controller':<10} {'real-time x':>12} {'varigain faster':>16} "
          f"{'max |de| [m]':>13}")  # fmt: skip
    for name, r in out["varigain"].items():
        if isinstance(r, dict) and "real_time_factor" in r:
            kind = name.split("(")[1].split()[0] if "(" in name else "robot"
            label = {"robot": "varigain, loop for the robot",
                     "structure": "varigain, loop for the shape",
                     "generic": "varigain, generic loop"}[kind]  # fmt: skip
            print(f"{label:<28} {name.split()[0]:<10} {r['real_time_factor']:>12.0f}")
    for peer, rows in out["peers"].items():
        if "skipped" in rows:
            print(f"{peer:<28} skipped: {rows['skipped']}")
            continue
        if "real_time_factor" in rows:
            print(f"{peer:<28} {'-':<10} {rows['real_time_factor']:>12.1f}")
            continue
        for c, r in rows.items():
            sp = f"{r['varigain_speedup']:.0f}x" if r["varigain_speedup"] else "n/a"
            print(f"{peer:<28} {c:<10} {r['real_time_factor']:>12.1f} {sp:>16} "
                  f"{r['max_error_difference_m']:>13.2e}")  # fmt: skip
    v = out["varigain"]
    for c, r in v.get("mujoco_plant", {}).items():
        if isinstance(r, dict):
            print(f"{'varigain, MuJoCo plant':<28} {c:<10} {r['real_time_factor']:>12.1f} "
                  f"{r['builtin_faster']:>15.0f}x (the built-in plant's)")  # fmt: skip
    panda = out.get("other_arms", {}).get("panda", {})
    if "real_time_factor" in panda:
        p = panda["pinocchio"]
        ours, faster = panda["real_time_factor"], panda["varigain_speedup"]
        print(f"{'varigain, panda (7 dof)':<28} {'variable':<10} {ours:>12.0f}")
        print(f"{'pinocchio, panda':<28} {'variable':<10} {p['real_time_factor']:>12.1f} "
              f"{faster:>15.0f}x {p['max_error_difference_m']:>13.2e}")  # fmt: skip
    tsid = out.get("tsid", {})
    if "skipped" in tsid:
        print(f"{'tsid':<28} skipped: {tsid['skipped']}")
    for k, r in tsid.items():
        if isinstance(r, dict):
            print(f"{k:<40} {r['real_time_factor']:>8.1f}x real time")
    if "compiled_drives_over_tsid" in tsid:
        print(f"the compiled drives law is {tsid['compiled_drives_over_tsid']:.0f}x TSID's loop")
    print(f"\nsingle step (Python call): {v['step_latency_us']:.2f} us median")
    ab = v.get("drives_ab", {})
    for k, r in ab.items():
        over = (
            f", {100 * r['over_variable']:+.1f} % over the variable law" if k != "variable" else ""
        )
        step = f", step {r['step_latency_us']:.2f} us" if "step_latency_us" in r else ""
        print(f"drives A/B: {k:<24} {r['real_time_factor']:>8.0f}x real time{over}{step}")
    sw = out.get("sweep")
    if sw:
        one, two = sw["workers_1"]["runs_per_min"], sw["workers_2"]["runs_per_min"]
        print(f"sweep of {sw['points']} paper runs: {two:.0f} runs/min on two workers, "
              f"{one:.0f} on one")  # fmt: skip
    for name, r in out.get("systems", {}).items():
        print(f"system {name:<21} {r['loop_real_time']:>8.0f}x real time, "
              f"{r['ratio']:,}x SciPy's")  # fmt: skip
    if "paper_cli_warm_s" in v:
        print(f"varigain paper end to end: warm {v['paper_cli_warm_s']:.1f} s, "
              f"cold {v['paper_cli_cold_s']:.1f} s (its a_max design included)")  # fmt: skip
        print(f"varigain design paper, certificate included: best of 2 "
              f"{v['design_cli_s']['best']:.1f} s")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
