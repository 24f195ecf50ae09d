"""Wall x, y and v_x of a run file or a regime scan, with detected onsets, as a PNG.

python validation/plot_wall.py RUN.h5|SCAN.npy OUT.png [--from T0] [--to T1]
"""

from __future__ import annotations

import argparse

import numpy as np

from stickslip.analysis.slips import detect_slips
from stickslip.present import plots
from stickslip.store import open_run


def wall_series(path: str) -> tuple[np.ndarray, ...]:
    """(time, x, y, vx) of a run file, or of a validation/regime.py .npy scan."""
    if path.endswith(".npy"):
        t, x, y, vx, _ = np.load(path).T
        return t, x, y, vx
    with open_run(path) as run:
        return tuple(np.asarray(run.wall[k]) for k in ("time", "x", "y", "vx"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source")
    ap.add_argument("out")
    ap.add_argument("--from", dest="t0", type=float, default=-np.inf)
    ap.add_argument("--to", dest="t1", type=float, default=np.inf)
    args = ap.parse_args()
    t, x, y, vx = wall_series(args.source)
    keep = (t >= args.t0) & (t <= args.t1)
    t, x, y, vx = t[keep], x[keep], y[keep], vx[keep]
    onsets = detect_slips(t, vx).onsets
    axes = plots.plot_wall(t, x, y, vx, onsets)
    axes[-1].axhline(2e-3, color="0.5", lw=0.6, ls="--")
    axes[0].figure.set_size_inches(9, 5.4)
    axes[0].figure.savefig(args.out, dpi=90)


if __name__ == "__main__":
    main()
