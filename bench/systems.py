"""Speed of a user's system in varigain's loop, beside SciPy's integration of the same model.

    python bench/systems.py              # writes bench/systems.json
    python bench/systems.py --repeat 3

For each shipped system (varigain.systems.shipped): the closed loop's real-time factor,
the median of ``--repeat`` runs (the compiled loop loaded first, so compiling is not timed);
and the peer a user would otherwise write, SciPy's ``solve_ivp`` (DOP853) of the model's
functions as written, period by period with the loop's inputs held, over the first
``SCIPY_SECONDS`` of the run, as a real-time factor too. Both in one process, one after the
other: the ratio is what the loop gains.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
SCIPY_SECONDS = 0.2  # simulated seconds SciPy integrates (it is some 1000x slower)


def _cases():
    from varigain.control.controller import Controller
    from varigain.control.gains import saturating_gains
    from varigain.control.impedance import Impedance
    from varigain.systems.shipped import fivebar, maglev, spacecraft
    from varigain.trajectories import min_jerk

    def law(m, kp, kmax):
        imp = Impedance(np.eye(m), 10 * np.eye(m), 25 * np.eye(m))
        return Controller("tanh", saturating_gains([kp] * m, [kmax] * m), imp)

    goal = np.tan(np.radians(120.0) / 4) * np.ones(3) / np.sqrt(3)
    return {
        "maglev": (maglev(), law(1, 400.0, 5.0), min_jerk([0.01], [0.015], 0.5, t0=0.1),
                   [0.01], 2.0),
        "spacecraft": (spacecraft(), law(3, 0.5, 0.01), min_jerk(np.zeros(3), goal, 20.0, 0.5),
                       np.zeros(3), 25.0),
        "fivebar": (fivebar(), law(2, 2500.0, 6.0), min_jerk([0.1, 0.35193888], [0.12, 0.31],
                    0.5, 0.05), [2.0, np.pi - 2.0], 2.0),
    }  # fmt: skip


def _scipy_rate(system, res) -> float:
    n, dt = system.dof, res.t[1] - res.t[0]
    periods = int(round(SCIPY_SECONDS / dt))
    start = time.perf_counter()
    for k in range(periods):
        u = res.tau[k].copy()

        def rhs(_t, s, u=u):
            return np.concatenate([s[n:], system.accelerations(s[:n], s[n:], u)])

        solve_ivp(rhs, (0.0, dt), np.concatenate([res.q[k], res.qd[k]]), method="DOP853",
                  rtol=1e-12, atol=1e-15)  # fmt: skip
    return periods * dt / (time.perf_counter() - start)


def system_rows(repeat: int = 7) -> dict:
    """Each shipped system's loop and SciPy's real-time factors, and their ratio (doc)."""
    from varigain.sim.settings import Settings
    from varigain.sim.simulate import simulate

    rows = {}
    for name, (system, law, path, q0, horizon) in _cases().items():
        settings = Settings(horizon=horizon)
        simulate(system.plant(), law, path, q0, Settings(horizon=0.01))  # load or compile
        rates, res = [], None
        for _ in range(repeat):
            res = simulate(system.plant(), law, path, q0, settings)
            rates.append(horizon / res.wall_time)
        assert res is not None
        loop = statistics.median(rates)
        scipy = _scipy_rate(system, res)
        rows[name] = {
            "horizon_s": horizon,
            "loop_real_time": round(loop, 1),
            "scipy_real_time": round(scipy, 3),
            "ratio": round(loop / scipy),
        }
        print(f"{name:11s} loop {loop:7.1f}x real time, SciPy {scipy:6.3f}x: "
              f"{loop / scipy:,.0f} times faster")  # fmt: skip
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", type=Path, default=HERE / "systems.json")
    args = ap.parse_args()
    rows = system_rows(args.repeat)
    report = {"machine": f"{platform.machine()}, Python {platform.python_version()}",
              "repeat": args.repeat, "systems": rows}  # fmt: skip
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
