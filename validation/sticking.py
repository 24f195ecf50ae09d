"""Does the top wall stick between slips? The distribution of its v_x against v_s.

    python validation/sticking.py RUN.h5 [RUN.h5 ...] [--last TAU]
    python validation/sticking.py --study DIR [--last TAU]

For each run (with --study: the first seed's run of every complete trial of a
calibration study), over its last TAU tau_c (default 2e4, the paper studies' count): the
spring's speed v_s (d / tau_c), the median of v_x / v_s, the fraction of samples with
v_x < v_s / 2 (the wall sticking: in the paper's stick phase v_f is v_s / 6), the same
over the stick samples only (outside the detected slips: the calibration's `sticking`
statistic, stickslip.analysis.slips.sticking_fraction) and the fraction above the
detection's v*_f (SlipDetection.v_rough). A wall that creeps has a median near 1 and
hardly a sample below v_s / 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from study_table import first_run  # this folder's (the script's folder is on sys.path)

from stickslip.analysis.slips import SlipDetection, detect_slips, sticking_fraction
from stickslip.store.reader import open_run


def sticking(path, last: float) -> dict:
    """The wall's v_x over the run's last `last` tau_c, as multiples of v_s."""
    with open_run(path) as run:
        time = np.asarray(run.wall["time"])
        vx = np.asarray(run.wall["vx"])
        v_s = float(run.config["v_s"])
    vx = vx[time >= time[-1] - last]
    events = detect_slips(time[-vx.size :], vx)
    return {"v_s": v_s, "median v_x / v_s": float(np.median(vx)) / v_s,
            "below v_s / 2": float(np.mean(vx < v_s / 2)),
            "stick samples below v_s / 2": sticking_fraction(vx, events, v_s),
            "above v*_f": float(np.mean(vx > SlipDetection().v_rough))}  # fmt: skip


def study_runs(out: Path) -> dict[str, Path]:
    """The first seed's run file of every complete trial of the study in `out`."""
    table = pd.read_csv(out / "trials.csv")
    done = table[table["status"] == "complete"]
    return {f"trial {n}": first_run(out, n, seeds)
            for n, seeds in zip(done["number"], done["seeds"], strict=True)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--study", type=Path, metavar="DIR")
    ap.add_argument("--last", type=float, default=2e4, help="tau_c at the run's end")
    args = ap.parse_args()
    runs = {str(p): p for p in args.runs} | (study_runs(args.study) if args.study else {})
    if not runs:
        ap.error("name run files or --study DIR")
    rows = {name: sticking(path, args.last) for name, path in runs.items()}
    print(pd.DataFrame.from_dict(rows, orient="index").to_string(float_format="{:.3g}".format))


if __name__ == "__main__":
    main()
