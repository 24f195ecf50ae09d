"""The table of regime variants in docs/validation.md, from the saved wall series.

    python validation/regime_table.py [NAME ...]      (default: every validation/out/*.npy)

One Markdown row per variant: shearing time counted (the last 80 % of the run, as
validation/regime.py counts), onsets by the paper's rule and their rate, how many are
large (peak v_x > 1e-2), the median peak v_x, the mean spring-force drop (all / large),
v_f, the fraction of onsets whose slip raises the wall (y jump > 0), and the time of the
first crossing of v*_f after the spring is attached.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from stickslip.analysis.slips import detect_slips

OUT = Path(__file__).parent / "out"


def row(name: str) -> str:
    t, x, y, vx, f = np.load(OUT / f"{name}.npy").T
    first = t[np.argmax(vx > 2e-3)] - t[0] if np.any(vx > 2e-3) else np.nan
    k = len(t) // 5
    table = detect_slips(t[k:], vx[k:], x=x[k:], y=y[k:], spring_force=f[k:]).table
    events = detect_slips(t[k:], vx[k:])
    span = t[-1] - t[k]
    big = table[table["peak_vx"] > 1e-2]
    n = len(table)
    drop_all = f"{table['force_drop'].mean():.3f}" if n else "-"
    drop_big = f"{big['force_drop'].mean():.3f}" if len(big) else "-"
    cells = [name, f"{span:,.0f}", str(n), f"{n / span * 1e4:.1f}", str(len(big)),
             f"{np.median(table['peak_vx']):.1e}" if n else "-", f"{drop_all} / {drop_big}",
             f"{events.v_fine:.1e}", f"{(table['y_jump'] > 0).mean():.0%}" if n else "-",
             f"{first:,.0f}"]  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    names = sys.argv[1:] or sorted(p.stem for p in OUT.glob("*.npy"))
    print(
        "| variant | tau_c counted | onsets | per 1e4 tau_c | large | median peak v_x "
        "| mean drop (all / large) | v_f | y jump > 0 | first slip at tau_c |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        print(row(name))


if __name__ == "__main__":
    main()
