"""The benchmark keeps working (smoke mode: short horizons; no timing is asserted)."""

import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_bench_smoke_runs_and_the_pinocchio_peer_computes_the_same_loop(tmp_path):
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(ROOT / "bench" / "run.py"), "--smoke", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = json.loads(out.read_text())
    assert set(data["varigain"]) >= {"constant", "variable", "step_latency_us"}
    panda = data["other_arms"]["panda"]  # so is the robots extra
    assert panda["pinocchio"]["max_error_difference_m"] < 1e-9 and panda["varigain_speedup"] > 0
    for c in ("constant", "variable"):
        mj = data["varigain"]["mujoco_plant"][c]  # the mujoco extra is part of the tests'
        assert mj["real_time_factor"] > 0 and mj["builtin_faster"] > 0
        row = data["peers"]["pinocchio"][c]
        assert row["agrees"] and row["max_error_difference_m"] <= row["tolerance_m"]
    # TSID's row: measured where tsid works (the CI builds it), and said why where it does not
    tsid = data["tsid"]
    assert "skipped" in tsid or tsid["compiled_drives_over_tsid"] > 0


def test_kernel_latency_bench_runs():
    # bench/kernels.py had fallen behind the model's bundle (ModelTerms gained G) unnoticed
    cmd = [sys.executable, str(ROOT / "bench" / "kernels.py"), "--count", "1000"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [line.rsplit(None, 4) for line in proc.stdout.splitlines() if "ns per call" in line]
    assert len(rows) == 10 and all(float(r[1]) > 0 for r in rows), proc.stdout
