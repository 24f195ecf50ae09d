"""Throughput of slip detection (Sec. 3.1) and of the superposed-epoch averages.

    python benchmarks/events.py [--samples 300000] [--slips 500] [--repeats 5]

A synthetic wall series of the paper's length (3e5 samples, 0.2 tau_c apart) sticks at a
noisy creep speed and slips `--slips` times; a measure table of the same length carries
every measure column. Prints one JSON line per case with the best wall time over the
repeats: `detect_slips` on the series, and `epoch_average` of the table over the 20 tau_c
windows before the onsets; and the verdict (bootstrap included) over those events
pooled from 13 realizations, on the fixed, cycle and all windows with as many control
times.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pandas as pd

from stickslip.analysis.effects import Epochs
from stickslip.analysis.epochs import epoch_average
from stickslip.analysis.slips import detect_slips
from stickslip.analysis.verdict import WindowSet, verdict_table
from stickslip.measures.registry import COLUMNS

DT = 0.2  # tau_c between samples (the paper's sampling)


def wall_series(n: int, slips: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time, v_x, onsets): creep at 1e-4 with noise, a 30-sample slip at 2e-2 each time."""
    rng = np.random.default_rng(seed)
    vx = 1e-4 + 5e-5 * rng.standard_normal(n)
    onsets = np.sort(rng.choice(np.arange(200, n - 200, 400), size=slips, replace=False))
    for o in onsets:
        vx[o - 1] = 0.0
        vx[o : o + 30] = 2e-2
    return np.arange(n) * DT, vx, onsets


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300_000)
    ap.add_argument("--slips", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    t, vx, _ = wall_series(args.samples, args.slips)
    events = detect_slips(t, vx)
    seconds = best(lambda: detect_slips(t, vx), args.repeats)
    print(json.dumps({"case": "detect_slips", "samples": args.samples, "slips": len(events),
                      "ms": round(seconds * 1e3, 2),
                      "samples_per_s": round(args.samples / seconds)}), flush=True)  # fmt: skip
    rng = np.random.default_rng(1)
    table = pd.DataFrame(rng.standard_normal((args.samples, len(COLUMNS))), columns=COLUMNS)
    table["time"] = t
    window = round(20.0 / DT)
    previous = events.previous_ends()
    seconds = best(lambda: epoch_average(table, events.onsets, window=window,
                                         previous_ends=previous, dt=DT), args.repeats)  # fmt: skip
    result = {"case": "epoch_average", "events": len(events), "window": window,
              "columns": len(COLUMNS), "ms": round(seconds * 1e3, 2)}  # fmt: skip
    print(json.dumps(result), flush=True)
    stats = epoch_average(table, events.onsets, window=window, dt=DT, exclude_overlap=False)
    groups = np.arange(stats.n_used) % 13
    ep = Epochs(stats.values, stats.delta_t, stats.measures, groups)
    windows = [WindowSet(name, ep, ep, 20.0, 0.15) for name in ("fixed", "cycle", "all")]
    seconds = best(lambda: verdict_table(windows), 1)
    print(json.dumps({"case": "verdict", "events": stats.n_used, "controls": stats.n_used,
                      "windows": len(windows), "s": round(seconds, 2)}), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
