"""Cold and warm ``varigain paper``: wall time of the whole command, with empty caches and again.

    python bench/cold.py            # bench/cold.json; the table on stdout

"Cold" is a fresh, empty compiled-code cache (numba's and varigain's generated modules) and
design cache, as on a new machine after ``pip install``; "warm" is the same command run again
with those caches filled. Each run writes into a temporary folder, which is removed. The
machine and the times go to ``bench/cold.json``.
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
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(args: list[str], env: dict[str, str]) -> float:
    """Wall seconds of ``varigain ARGS`` in a subprocess; raises if it fails."""
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "varigain.app.entry", *args], env=env,
                          capture_output=True, text=True)  # fmt: skip
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"varigain {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "cold.json"))
    ap.add_argument("--warm-repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        caches = {"VARIGAIN_CACHE_DIR": "varigain", "NUMBA_CACHE_DIR": "numba",
                  "VARIGAIN_DESIGN_CACHE": "designs"}  # fmt: skip
        env = {**os.environ, **{k: f"{tmp}/{v}" for k, v in caches.items()}}
        cold = timed(["paper", "--out", f"{tmp}/cold"], env)
        warm = [timed(["paper", "--out", f"{tmp}/warm{k}"], env)
                for k in range(args.warm_repeats)]  # fmt: skip
    doc = {
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cores": os.cpu_count(),
        },  # fmt: skip
        "paper_cold_s": cold,
        "paper_warm_s": warm,
        "paper_warm_median_s": sorted(warm)[len(warm) // 2],
    }
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    print(f"varigain paper: cold {cold:.1f} s, warm {doc['paper_warm_median_s']:.1f} s "
          f"(median of {len(warm)})")  # fmt: skip


if __name__ == "__main__":
    main()
