"""The Markdown table of a calibration study's trials (docs/calibration.md), from its
folder.

    python validation/study_table.py DIR [--first N]

One row per finished trial of DIR/trials.csv (from trial N on): its parameters (a
scale-form one as its multiplier), the six statistics, the objective, and the steps its
first seed's relaxation took (from the run file's phases; "2e6" is the paper preset's
relax_max_steps: the bed was still settling), then a line with the study's best trial.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from stickslip.calibrate import STATISTICS
from stickslip.errors import StickslipError
from stickslip.store import open_run

FORMATS = {"rate": "{:.1f}", "peak_vx": "{:.2e}", "v_fine": "{:.1e}", "force_drop": "{:.3f}",
           "duration": "{:.0f}", "y_jump_fraction": "{:.2f}", "objective": "{:.2f}"}  # fmt: skip


def parameters(table: pd.DataFrame) -> list[str]:
    """The searched parameters: the columns between status and seeds, multipliers only."""
    columns = list(table.columns)
    inside = columns[columns.index("status") + 1 : columns.index("seeds")]
    return [c for c in inside if not c.endswith("_value")]


def cell(value, fmt: str = "{:.3g}") -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else fmt.format(value)
    return str(value)


def relax_steps(out: Path, number: int, seed: str) -> str:
    path = out / "trials" / f"trial-{number:05d}-seed-{seed}.h5"
    try:
        with open_run(path) as run:
            relax = [p for p in run.phases if p["name"] == "relax"]
    except (OSError, StickslipError):  # a run file that is missing or unreadable
        return "-"
    return f"{relax[0]['last_step'] - relax[0]['first_step']:,}" if relax else "-"


def markdown(out: Path, first: int = 0) -> str:
    table = pd.read_csv(out / "trials.csv")
    done = table[(table["status"] != "running") & (table["number"] >= first)]
    params = parameters(table)
    columns = ["trial", *params, *STATISTICS, "objective", "relax steps"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in done.itertuples(index=False):
        row = row._asdict()
        seed = str(row["seeds"]).split()[0]
        values = [str(row["number"]), *(cell(row[p]) for p in params)]
        values += [cell(row[s], FORMATS[s]) for s in (*STATISTICS, "objective")]
        values.append(relax_steps(out, row["number"], seed))
        lines.append("| " + " | ".join(values) + " |")
    complete = table[table["status"] == "complete"]
    if len(complete):
        best = complete.loc[complete["objective"].idxmin()]
        lines.append(f"\nBest: trial {best['number']}, objective {best['objective']:.2f} "
                     f"({len(complete)} of {len(table)} trials complete).")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--first", type=int, default=0, help="the first trial shown")
    args = ap.parse_args()
    print(markdown(args.dir, args.first))


if __name__ == "__main__":
    main()
