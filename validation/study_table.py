"""The Markdown table of a calibration study's trials (docs/calibration.md), from its
folder.

    python validation/study_table.py DIR [--first N] [--plots OUT --spec SPEC.toml]

One row per finished trial of DIR/trials.csv (from trial N on): its parameters (a
scale-form one as its multiplier), the six statistics, the objective, and the steps its
first seed's relaxation took (from the run file's phases; "2e6" is the paper preset's
relax_max_steps: the bed was still settling), then a line with the study's best trial.
--plots also writes the study's plots (stickslip.calibrate.plots) into OUT, from a copy
of its journal, so it is safe while the study runs.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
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


def plots(out: Path, spec_path: Path, into: Path) -> list[Path]:
    """The study's plots into `into`, read from a copy of its journal."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    from stickslip.calibrate import load_spec
    from stickslip.calibrate.plots import write_plots
    from stickslip.calibrate.study import JOURNAL, STUDY_NAME, trials_table

    spec = load_spec(spec_path)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / JOURNAL
        shutil.copyfile(out / JOURNAL, copy)
        storage = JournalStorage(JournalFileBackend(str(copy)))
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
        into.mkdir(parents=True, exist_ok=True)
        return write_plots(study, spec, trials_table(study, spec), into)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--first", type=int, default=0, help="the first trial shown")
    ap.add_argument("--plots", type=Path, metavar="OUT", help="also the plots, into OUT")
    ap.add_argument("--spec", type=Path, help="the study's spec (with --plots)")
    args = ap.parse_args()
    if args.plots and not args.spec:
        ap.error("--plots needs --spec")
    print(markdown(args.dir, args.first))
    if args.plots:
        for path in plots(args.dir, args.spec, args.plots):
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
