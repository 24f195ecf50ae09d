"""The Markdown table of a calibration study's trials (docs/calibration.md), from its
folder.

    python validation/study_table.py DIR [--first N] [--plots OUT --spec SPEC.toml]
    python validation/study_table.py DIR --confirm

One row per finished trial of DIR/trials.csv (from trial N on): its parameters (a
scale-form one as its multiplier), the six statistics, the objective, and the steps its
first seed's relaxation took (analysis.relaxation_steps; 2,000,000 is the paper preset's
relax_max_steps: the bed was cut there, still settling), then a line with the study's
best trial.
--confirm prints instead the table of DIR/confirm.csv (`stickslip calibrate --confirm`):
one row per confirmed trial, each statistic pooled over its seeds +- the standard error.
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

from stickslip.analysis.runs import relaxation_steps
from stickslip.calibrate import STATISTICS
from stickslip.calibrate.study import run_path
from stickslip.model.errors import StickslipError

LABELS = {"box_width": "Lx (d)", "top_wall_spacing": "top-wall spacing (d)",
          "top_wall_mass": "top-wall mass (x)", "gamma_t_over_gamma_n": "gamma_t/gamma_n",
          "wall_rotation": "wall rotation", "rate": "slips per 1e4 tau_c",
          "peak_vx": "median peak v_x", "v_fine": "v_f", "force_drop": "mean drop",
          "duration": "mean duration (tau_c)", "y_jump_fraction": "y-jump fraction",
          "v_s": "v_s (x)", "pressure": "p (x)", "k_s": "k_s (x)", "restitution": "e"}  # fmt: skip
FORMATS = {"rate": "{:.1f}", "peak_vx": "{:.2e}", "v_fine": "{:.1e}", "force_drop": "{:.1e}",
           "duration": "{:.0f}", "y_jump_fraction": "{:.2f}", "sticking": "{:.2f}",
           "objective": "{:.2f}"}  # fmt: skip


def parameters(table: pd.DataFrame) -> list[str]:
    """The searched parameters: the columns between status and seeds, multipliers only."""
    columns = list(table.columns)
    inside = columns[columns.index("status") + 1 : columns.index("seeds")]
    return [c for c in inside if not c.endswith("_value")]


def cell(value, fmt: str = "{:.3g}") -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else fmt.format(value)
    return str(value)


def first_run(out: Path, number, seeds) -> Path:
    """The run file of a trial's first seed (seeds: trials.csv's space-separated list)."""
    return run_path(out, int(number), int(str(seeds).split()[0]))


def row(values) -> str:
    """One Markdown table row."""
    return "| " + " | ".join(values) + " |"


def header(columns) -> list[str]:
    """A Markdown table's header and rule."""
    return [row(columns), "|" + "---|" * len(columns)]


def relax_steps(path: Path) -> str:
    """The steps of a run's relaxation, "-" if its file is missing or unreadable."""
    try:
        steps = relaxation_steps(path)
    except (OSError, StickslipError):
        return "-"
    return "-" if steps is None else f"{steps:,}"


def markdown(out: Path, first: int = 0) -> str:
    try:
        table = pd.read_csv(out / "trials.csv")
    except (FileNotFoundError, pd.errors.EmptyDataError):
        return f"{out}: no trials yet"
    done = table[(table["status"] != "running") & (table["number"] >= first)]
    params = parameters(table)
    stats = [s for s in STATISTICS if s in table.columns]  # sticking: since Study C
    marked = "unscored" in table.columns  # [protocol] steady = true
    columns = ["trial", *params, *stats, "objective", "relaxation steps"]
    lines = header([LABELS.get(c, c) for c in columns] + ["unscored"] * marked)
    for trial in done.to_dict("records"):
        values = [str(trial["number"]), *(cell(trial[p]) for p in params)]
        values += [cell(trial[s], FORMATS[s]) for s in (*stats, "objective")]
        values.append(relax_steps(first_run(out, trial["number"], trial["seeds"])))
        if marked:
            values.append(trial["unscored"] if isinstance(trial["unscored"], str) else "")
        lines.append(row(values))
    complete = table[table["status"] == "complete"]
    if len(complete):
        best = complete.loc[complete["objective"].idxmin()]
        lines.append(f"\nBest: trial {best['number']}, objective {best['objective']:.2f} "
                     f"({len(complete)} of {len(table)} trials complete).")  # fmt: skip
    return "\n".join(lines)


def confirm_markdown(out: Path) -> str:
    """The Markdown table of DIR/confirm.csv: pooled statistics +- their standard errors."""
    try:
        table = pd.read_csv(out / "confirm.csv")
    except FileNotFoundError:
        return f"{out}: no confirm.csv (run stickslip calibrate --confirm K)"
    columns = ["trial", "seeds", "study objective", "pooled objective", "slips"]
    columns += [LABELS[s] for s in STATISTICS]
    lines = header(columns)
    for trial in table.to_dict("records"):
        values = [str(trial["number"]), str(trial["seeds"]),
                  cell(trial["study_objective"], "{:.2f}"), cell(trial["objective"], "{:.2f}"),
                  cell(trial["slips"], "{:.0f}")]  # fmt: skip
        for s in STATISTICS:
            fmt, se = FORMATS[s], trial[f"{s}_se"]
            values.append(cell(trial[s], fmt) + ("" if math.isnan(se) else " +- " + fmt.format(se)))
        lines.append(row(values))
    return "\n".join(lines)


def plots(out: Path, spec_path: Path, into: Path) -> list[Path]:
    """The study's plots into `into`, read from a copy of its journal."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    from stickslip.calibrate import load_spec
    from stickslip.calibrate.plots import write_plots
    from stickslip.calibrate.study import JOURNAL, STUDY_NAME, _drop_partial_line, trials_table

    spec = load_spec(spec_path)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / JOURNAL
        shutil.copyfile(out / JOURNAL, copy)
        _drop_partial_line(copy)  # a copy taken while the study writes a line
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
    ap.add_argument("--confirm", action="store_true", help="the table of DIR/confirm.csv")
    args = ap.parse_args()
    if args.confirm:
        print(confirm_markdown(args.dir))
        return
    if args.plots and not args.spec:
        ap.error("--plots needs --spec")
    print(markdown(args.dir, args.first))
    if args.plots:
        for path in plots(args.dir, args.spec, args.plots):
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
