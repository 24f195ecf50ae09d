"""The `stickslip` command line: parse, call the library, print. No physics here."""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from stickslip import __version__
from stickslip.model.errors import DiskFullError, StickslipError, disk_full, one_line_warnings

EPILOG = """examples:
  stickslip run                                 the main job on the demo cell
  stickslip run paper -o paper-run              the main job on any preset or config
  stickslip run paper --realizations 10 -o ens  10 seeds on Dask, pooled, with a verdict
  stickslip report run.h5                       slips, measures before them, HTML report
  stickslip simulate demo -o run.h5             simulate the demo cell
  stickslip simulate paper -o paper.h5 --set samples=50000
  stickslip simulate my.toml -o run.h5 --resume continue a killed run
  mpirun -np 4 stickslip simulate paper -o paper.h5 --engine lammps
  stickslip info run.h5                         what a run file holds
  stickslip salvage cut.h5 -o ok.h5             the intact part of a damaged run file
  stickslip measures run.h5 -o run.parquet      every measure of the paper, per sample
  stickslip import-table p.csv c.csv --box-width 40 -o run.h5   other codes' tables in
  stickslip calibrate --example > spec.toml     search parameters for slip statistics
"""


def _config(args):
    from stickslip.model import config

    cfg = config.load(args.config)
    return config.apply_overrides(cfg, args.set or [])


def cmd_simulate(args) -> int:
    from stickslip.simulate.run import simulate

    cfg = _config(args)
    path = simulate(cfg, args.output, resume=args.resume, force=args.force,
                    progress=not args.quiet, engine=args.engine)  # fmt: skip
    if path is not None:  # None on the MPI ranks of a LAMMPS run that do not write
        print(f"wrote {path}")
    return 0


def cmd_run(args) -> int:
    from stickslip.orchestrate.job import headline, run_job

    result = run_job(_config(args), args.output, force=args.force, progress=not args.quiet,
                     realizations=args.realizations, workers=args.workers,
                     scheduler=args.scheduler, forecast=not args.no_forecast)  # fmt: skip
    print(headline(result))
    return 0


def cmd_report(args) -> int:
    from stickslip.orchestrate.job import report_run

    page = report_run(args.run, args.output, progress=not args.quiet,
                      animate=not args.no_animation)  # fmt: skip
    print(f"report: {page}")
    return 0


def cmd_info(args) -> int:
    from stickslip.info import describe

    print(describe(args.run))
    return 0


def cmd_measures(args) -> int:
    from stickslip.analysis.runs import run_measures
    from stickslip.measures.pipeline import write_table

    out = args.output or args.run.with_suffix(".measures.parquet")
    if args.workers > 1 or args.scheduler:  # Dask tasks, the same table
        from stickslip.orchestrate.dask import measure_table_dask

        table = measure_table_dask(args.run, workers=args.workers, scheduler=args.scheduler,
                                   progress=not args.quiet)  # fmt: skip
    else:
        table = run_measures(args.run, progress=not args.quiet)
    print(f"wrote {write_table(table, out)} ({len(table)} frames)")
    return 0


def cmd_salvage(args) -> int:
    from stickslip.store import salvage

    n_samples, n_frames = salvage(args.run, args.output, overwrite=args.force)
    print(f"wrote {args.output} ({n_samples} samples, {n_frames} frames)")
    return 0


def cmd_sweep(args) -> int:
    from stickslip.orchestrate.sweep import sweep

    summary = sweep(
        args.sweep,
        args.output,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,
    )
    print(summary.to_string(index=False))
    return 0


def cmd_calibrate(args) -> int:
    from stickslip.calibrate import example_text, load_spec, run_study

    if args.example:
        print(example_text(), end="")
        return 0
    if args.spec is None or args.output is None:
        raise StickslipError("calibrate needs SPEC.toml and -o DIR (or --example)")
    if args.confirm is not None:
        if args.trials is not None:
            raise StickslipError("--trials goes with a study, not with --confirm K")
        return _confirm(args)
    if args.seeds:
        raise StickslipError("--seeds goes with --confirm K")
    try:
        table = run_study(load_spec(args.spec), args.output, trials=args.trials,
                          workers=args.workers, scheduler=args.scheduler,
                          progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print("stickslip: interrupted (the same command resumes the study)", file=sys.stderr)
        return 130
    done = table[table["status"] == "complete"] if len(table) else table
    print(f"{len(done)} of {len(table)} trials complete in {args.output}/ "
          "(trials.csv, runs.csv, plots)")  # fmt: skip
    if len(done):
        best = done.loc[done["objective"].idxmin()]
        print(f"best: trial {best['number']}, objective {best['objective']:.4g}; "
              f"config in {args.output / 'best.toml'}")  # fmt: skip
    return 0


def _confirm(args) -> int:
    from stickslip.calibrate import STATISTICS, confirm_trials, load_spec

    if not args.seeds:
        raise StickslipError("--confirm needs --seeds (the seeds to add, e.g. --seeds 2 3 4)")
    try:
        table = confirm_trials(load_spec(args.spec), args.output, args.confirm, args.seeds,
                               workers=args.workers, scheduler=args.scheduler,
                               progress=not args.quiet)  # fmt: skip
    except KeyboardInterrupt:
        print("stickslip: interrupted (the same command resumes the runs)", file=sys.stderr)
        return 130
    shown = [c for c in ("number", "study_objective", "objective", *STATISTICS, "error")
             if c in table]  # fmt: skip
    print(table[shown].to_string(index=False))
    seeds = table["seeds"].iloc[0]
    print(f"pooled over seeds {seeds}: {args.output}/confirm.csv and confirm-runs.csv")
    return 0


def cmd_import_lammps(args) -> int:
    from stickslip.io import import_lammps

    path = import_lammps(
        args.atoms,
        args.contacts,
        args.output,
        box_width=args.box_width,
        wall_types=tuple(args.wall_types),
        wall_table=args.wall_table,
        overwrite=args.force,
    )
    print(f"wrote {path}")
    return 0


def cmd_forecast(args) -> int:
    from stickslip.forecast.driver import forecast_run
    from stickslip.present.plots import forecast_figures

    out = args.output or args.run.with_name(args.run.stem + "-forecast")
    forecast_run(args.run, out, horizons=tuple(args.horizons), stride=args.stride,
                 progress=not args.quiet, draw=forecast_figures)  # fmt: skip
    print(f"wrote {out / 'forecast.json'}")
    return 0


def cmd_export(args) -> int:
    from stickslip.io import export_gsd, export_lammps

    if args.to == "gsd":
        print(f"wrote {export_gsd(args.run, args.output)}")
    else:
        for path in export_lammps(args.run, args.output).values():
            print(f"wrote {path}")
    return 0


def cmd_config(args) -> int:
    print(_config(args).to_toml(), end="")
    return 0


def _add_config_args(p, default=None):
    p.add_argument(
        "config",
        nargs="?" if default else None,
        default=default,
        metavar="PRESET|CONFIG.toml",
        help="a preset name (paper, demo) or a TOML config file"
        + (f" (default {default})" if default else ""),
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config value (repeatable), e.g. --set samples=50000",
    )


def _add_run_file_args(p, output_help: str):
    p.add_argument("run", type=Path, metavar="RUN.h5")
    p.add_argument("-o", "--output", type=Path, default=None, help=output_help)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _add_dask_args(p, workers: int):
    p.add_argument("--workers", type=int, default=workers, help="Dask workers on this machine")
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="an existing Dask scheduler instead of a local cluster",
    )


def cmd_import_table(args) -> int:
    from stickslip.io.tables import import_table

    path = import_table(args.particles, args.contacts, args.output, box_width=args.box_width,
                        wall=args.wall, dt=args.dt, k_n=args.k_n, mu=args.mu,
                        mu_wall=args.mu_wall, overwrite=args.force)  # fmt: skip
    print(f"wrote {path}")
    return 0


def cmd_verdict(args) -> int:
    from stickslip.present import verdict_text

    if not args.verdict.exists():
        raise StickslipError(f"{args.verdict}: no such file")
    if (args.doc is None) != (args.name is None):
        raise StickslipError("--doc and --name go together")
    try:
        text = verdict_text.markdown_section(verdict_text.read_verdict(args.verdict))
    except (KeyError, ValueError) as exc:
        raise StickslipError(f"{args.verdict}: not a verdict table (missing {exc})") from None
    if args.doc is None:
        print(text, end="")
        return 0
    try:
        args.doc.write_text(verdict_text.replace_section(args.doc.read_text(), args.name, text))
    except ValueError as exc:
        raise StickslipError(f"{args.doc}: {exc}") from None
    print(f"{args.doc}: section {args.name} written from {args.verdict}")
    return 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog="stickslip",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Simulate a sheared 2D granular layer in stick-slip and measure what "
        "changes in its force network before each slip.",
    )
    top.add_argument("--version", action="version", version=f"stickslip {__version__}")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "run",
        help="the main job: simulate, detect slips, measure, report",
        description="Simulate a preset or config, detect the slips, measure every quantity "
        "before each slip and write an HTML report. Running it again resumes an "
        "interrupted run and reuses finished stages.",
    )
    _add_config_args(p, default="demo")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path("stickslip-demo"),
        metavar="DIR",
        help="working folder (default ./stickslip-demo)",
    )
    p.add_argument("--force", action="store_true", help="start again from scratch")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--realizations",
        type=int,
        default=1,
        metavar="K",
        help="independent realizations (seeds seed .. seed+K-1) as Dask tasks, pooled into "
        "one report; DIR/realizations/r000/ ... (default 1: one run, DIR/run.h5)",
    )
    p.add_argument("--no-forecast", action="store_true",
                   help="skip the slip forecast (the report and its verdict come sooner)")
    run_dask = p.add_mutually_exclusive_group()
    run_dask.add_argument(
        "--workers", type=int, default=None,
        help="local Dask workers for K > 1 (default: one per core, at most K)",
    )  # fmt: skip
    run_dask.add_argument(
        "--scheduler", default=None, metavar="ADDRESS",
        help="an existing Dask scheduler for K > 1 (workers must see DIR)",
    )  # fmt: skip
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "report",
        help="HTML report of a run file",
        description="Detect the slips of a run, measure every quantity before each (by "
        "exact replay from its snapshots) and write an HTML report.",
    )
    _add_run_file_args(p, "report folder (default RUN-report/ beside the file)")
    p.add_argument("--no-animation", action="store_true",
                   help="leave out the animation of a slip (the slowest figure)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "simulate",
        help="run the protocol (relax, shear, produce) into a file",
        description="Run the protocol of the paper's Sec. 2 into one HDF5 "
        "trajectory file, with kill-safe checkpoints.",
    )
    _add_config_args(p)
    p.add_argument("-o", "--output", required=True, type=Path, metavar="RUN.h5")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    mode.add_argument("--force", action="store_true", help="replace an existing run file")
    p.add_argument(
        "--engine",
        choices=("stickslip", "lammps"),
        default="stickslip",
        help="stickslip (default) or lammps (needs the lammps extra; runs under mpirun; "
        "stores every sample's frame; cannot be resumed)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "info",
        help="describe a run file",
        description="Config summary, phases, samples, frames, size.",
    )
    p.add_argument("run", type=Path, metavar="RUN.h5")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser(
        "salvage",
        help="copy what is intact of a cut-short or damaged run file",
        description="Write a new run file with the intact samples, frames and snapshots "
        "of a damaged one (every chunk is read and its checksum verified).",
    )
    p.add_argument("run", type=Path, metavar="RUN.h5")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.h5")
    p.add_argument("--force", action="store_true", help="replace an existing OUT.h5")
    p.set_defaults(func=cmd_salvage)

    p = sub.add_parser(
        "measures",
        help="compute every measure into one table",
        description="Stream the frames of a run and write one row per frame "
        "with every measure of the paper (Parquet or CSV by suffix).",
    )
    _add_run_file_args(p, "table path (default RUN.measures.parquet)")
    _add_dask_args(p, workers=1)
    p.set_defaults(func=cmd_measures)

    p = sub.add_parser(
        "sweep",
        help="many simulations over a grid of config values (Dask)",
        description="Run every point of a sweep file's grid as a Dask task (each its own "
        "resumable run file), then summarise slips and regime per point.",
    )
    p.add_argument("sweep", type=Path, metavar="SWEEP.toml")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_dask_args(p, workers=2)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "calibrate",
        help="search parameters for target slip statistics (Optuna, Dask)",
        description="Propose parameter sets with Optuna, run each as Dask tasks (one "
        "resumable run file per seed), score its slip statistics against the targets; the "
        "study lives in DIR and resumes when run again (docs/calibration.md).",
    )
    p.add_argument("spec", type=Path, nargs="?", metavar="SPEC.toml")
    p.add_argument("-o", "--output", type=Path, metavar="DIR", help="the study's folder")
    p.add_argument("--trials", type=int, default=None, help="finished trials to stop at "
                   "(default: the spec's [search] trials)")  # fmt: skip
    p.add_argument("--example", action="store_true", help="print a commented example spec")
    p.add_argument("--confirm", type=int, metavar="K", help="re-run the study's K best "
                   "trials with --seeds too, pooling every seed (confirm.csv)")  # fmt: skip
    p.add_argument("--seeds", type=int, nargs="+", metavar="SEED", help="with --confirm")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_dask_args(p, workers=2)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser(
        "forecast",
        help="forecast slips from the precursor measures",
        description="Label every stick-phase sample by whether a slip starts within H "
        "tau_c, fit logistic regression and boosted trees on earlier slips, score them on "
        "later ones against the time-since-slip and spring-force baselines.",
    )
    _add_run_file_args(p, "output folder (default RUN-forecast/ beside the file)")
    p.add_argument(
        "--horizons",
        type=float,
        nargs="+",
        default=[1.0, 2.0, 5.0],
        metavar="H",
        help="warning horizons in tau_c (default 1 2 5)",
    )
    p.add_argument("--stride", type=int, default=5, help="samples between measured rows")
    p.set_defaults(func=cmd_forecast)

    p = sub.add_parser(
        "import-lammps",
        help="convert LAMMPS dump files into a run file",
        description="Read a per-atom dump custom file and a per-contact dump local file "
        "(see docs/interop.md for the columns) into the stickslip trajectory format.",
    )
    p.add_argument("atoms", type=Path, metavar="ATOMS.dump")
    p.add_argument("contacts", type=Path, metavar="CONTACTS.dump")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.h5")
    p.add_argument("--box-width", type=float, default=None, help="Lx (default: from the dump)")
    p.add_argument("--wall-types", type=int, nargs=2, default=[2, 3], metavar=("BOTTOM", "TOP"))
    p.add_argument("--wall-table", type=Path, default=None, help="text table of the wall state")
    p.add_argument("--force", action="store_true", help="replace an existing run file")
    p.set_defaults(func=cmd_import_lammps)

    p = sub.add_parser(
        "import-table",
        help="convert CSV or Parquet tables (other codes, experiments) into a run file",
        description="Read a particles table (frame, id, x, y, radius; optional vx, vy, "
        "omega, kind, mass), a contacts table (frame, i, j, fn; optional ft) and optionally "
        "a wall table (time; optional x, y, vx, vy, ax, ay, spring_force, anchor), each CSV "
        "or Parquet, into a run file (docs/interop.md). Values are taken as given.",
    )
    p.add_argument("particles", type=Path, metavar="PARTICLES")
    p.add_argument("contacts", type=Path, metavar="CONTACTS")
    p.add_argument("--wall", type=Path, default=None, metavar="WALL",
                   help="wall table, one row per frame (without it: no slip detection)")
    p.add_argument("--box-width", type=float, required=True, metavar="LX",
                   help="periodic x length Lx")
    p.add_argument("--dt", type=float, default=None,
                   help="time per frame number without --wall (time = frame x dt)")
    p.add_argument("--k-n", type=float, default=None, help="normal spring constant (Ep)")
    p.add_argument("--mu", type=float, default=None, help="friction coefficient (RMN)")
    p.add_argument("--mu-wall", type=float, default=None, help="particle-wall friction")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="RUN.h5")
    p.add_argument("--force", action="store_true", help="replace an existing run file")
    p.set_defaults(func=cmd_import_table)

    p = sub.add_parser(
        "export",
        help="write a run as GSD (OVITO, freud) or LAMMPS dump files",
        description="GSD: contacts as bonds with per-bond forces. LAMMPS: dump custom + "
        "dump local files (and a wall table) that import-lammps reads back.",
    )
    p.add_argument("run", type=Path, metavar="RUN.h5")
    p.add_argument("--to", choices=("gsd", "lammps"), required=True)
    p.add_argument("-o", "--output", type=Path, required=True, help="file (gsd) or prefix")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "verdict",
        help="the verdict's sentences and tables as Markdown, from a verdict.csv",
        description="Print the summary sentences and per-window tables of a verdict.csv "
        "(report/verdict.csv) as Markdown, or write them into the section NAME of a "
        "Markdown page (between <!-- verdict:NAME --> and <!-- /verdict:NAME -->).",
    )
    p.add_argument("verdict", type=Path, metavar="VERDICT.csv")
    p.add_argument("--doc", type=Path, default=None, metavar="PAGE.md")
    p.add_argument("--name", default=None, help="the section of --doc to rewrite")
    p.set_defaults(func=cmd_verdict)

    p = sub.add_parser(
        "config",
        help="print the resolved config of a preset or file",
        description="Print the full resolved config as TOML.",
    )
    _add_config_args(p)
    p.set_defaults(func=cmd_config)
    return top


# how an interrupted command goes on (`run` and `sweep` resume when run again)
INTERRUPTED = {"simulate": " (resume with --resume)",
               "run": " (rerun the same command to resume)",
               "sweep": " (rerun the same command to resume)"}  # fmt: skip


def error_line(exc: BaseException, args) -> str:
    """What `exc` prints as after "stickslip: error: ", on one line. A full disk says
    what happened and what to do: a run names the samples its file keeps and the command
    that resumes it (`stickslip run` resumes by itself, `simulate` with --resume)."""
    if isinstance(exc, DiskFullError):
        if exc.action == DiskFullError.RESUME:
            again = args.command == "simulate" and not getattr(args, "resume", False)
            exc = exc.advising("rerun the same command with --resume" if again
                               else "rerun the same command to resume")  # fmt: skip
        return str(exc)
    text = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    if isinstance(exc, OSError) and disk_full(exc):  # not a run's file (h5py names it in text)
        named = re.search(r"filename = '([^']*)'", text)
        name = exc.filename or (named.group(1) if named else None)
        where = f"{name}: " if name else ""
        return f"{where}the disk is full; free space and rerun the same command"
    return text


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        with one_line_warnings():
            return args.func(args)
    except (StickslipError, ValueError, OSError) as exc:
        if os.environ.get("STICKSLIP_DEBUG"):
            raise
        print(f"stickslip: error: {error_line(exc, args)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stickslip: interrupted{INTERRUPTED.get(args.command, '')}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
