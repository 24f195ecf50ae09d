"""Wall time of an ensemble against one realization alone, as a user runs them.

    python benchmarks/ensemble.py [--realizations 4] [--workers 2] [--samples 20000]

Times `stickslip run demo --set threads=1` (one realization, one engine thread, as a
Dask worker runs it) and `stickslip run demo --realizations K --workers W`, both with
the same shortened production, each a fresh process (imports, cluster start, analysis
and report included), after a warm-up that fills numba's cache. The target: the
ensemble within 15 % of ceil(K / W) times the single realization.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(args: list[str]) -> float:
    """Seconds of wall time of `stickslip ARGS` in a fresh process."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "stickslip.cli", *args], check=True,
                   stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realizations", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--samples", type=int, default=20000, help="production samples")
    args = parser.parse_args()
    short = ["--set", f"samples={args.samples}", "-q"]
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        timed(["simulate", "demo", "-o", str(out / "warm.h5"), "-q", "--set", "samples=10"])
        one = timed(["run", "demo", "-o", str(out / "one"), "--set", "threads=1", *short])
        many = timed(["run", "demo", "-o", str(out / "many"), "--realizations",
                      str(args.realizations), "--workers", str(args.workers), *short])  # fmt: skip
    target = math.ceil(args.realizations / args.workers) * one
    print(f"load average (1 min) before {load:.2f}, after {os.getloadavg()[0]:.2f}; "
          f"{os.cpu_count()} cores")  # fmt: skip
    print(f"one realization alone (threads=1): {one:.1f} s")
    print(f"{args.realizations} realizations on {args.workers} workers: {many:.1f} s")
    print(f"ratio to ceil(K/W) x one = {target:.1f} s: {many / target:.3f} (target <= 1.15)")


if __name__ == "__main__":
    main()
