"""Ensembles: K independent realizations of a config on Dask, pooled into one analysis.

    stickslip run PRESET|CONFIG --realizations K [--workers N | --scheduler ADDRESS]

Realization i is the config with seed + i (its own random cell, relaxation, preparation
and production). Each is one Dask task (`run_realization`) that simulates (resuming a
checkpoint, reusing a finished run), detects its slips, measures the windows before its
onsets from its own file and, for the forecast, its strided measure table; the caller
only pools the per-event windows and small tables. Layout of DIR:

    ensemble.toml                  the config (another config is refused)
    realizations/r000/run.h5 ...   per realization: run.h5, events.csv, measures.parquet,
                                   forecast_measures.parquet, stage (what it is doing)
    report/                        the pooled analysis (docs/report.md): index.html,
                                   events.csv (with `realization`), realizations.csv,
                                   epoch.csv, rise.csv, verdict.csv, forecast/

Rerunning continues the unfinished realizations and reuses the finished ones.
"""

from __future__ import annotations

import json
import os
import shutil
import tomllib
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from stickslip.analysis.epochs import EpochStats, pool_epochs
from stickslip.analysis.runs import run_events
from stickslip.analysis.slips import SlipEvents
from stickslip.dem.threads import usable_cores
from stickslip.model.config import Config, from_dict, same_physics
from stickslip.model.errors import StickslipError, one_line_warnings
from stickslip.orchestrate.dask import dask_client, gather_tasks
from stickslip.orchestrate.stages import (
    FORECAST_STRIDE,
    cached_forecast,
    check_counts,
    control_table,
    forecast_measures,
    run_duration,
    simulate_stage,
    stages_line,
    timed,
    window_measures,
)
from stickslip.simulate.run import PHASES, checkpoint_path
from stickslip.store.checkpoint import META_KEY, atomic_replace

if TYPE_CHECKING:
    from stickslip.forecast.results import ForecastResult

CONFIG_FILE = "ensemble.toml"
STAGE_FILE = "stage"
REALIZATION_COLUMNS = ("realization", "seed", "status", "slips", "used", "duration", "rate",
                       "v_f", "mean_drop", "error")  # fmt: skip


@dataclass(frozen=True)
class Realization:
    """What the task of one realization returns (small: no per-sample tables).

    status: 'ran', 'resumed' or 'reused' (its run file was complete); duration: its
    production time (tau_c); stats: its superposed-epoch statistics (all measures);
    forecast_table: the path of its strided measure table, or None.
    """

    index: int
    seed: int
    run: str
    status: str
    events: SlipEvents
    stats: EpochStats
    duration: float
    forecast_table: str | None = None
    seconds: dict = field(default_factory=dict, compare=False)  # its stages' wall times

    def row(self) -> dict:
        """Its row of the realizations table (rate: slips per 1000 tau_c)."""
        t = self.events.table
        rate = 1e3 * len(t) / self.duration if self.duration > 0 else np.nan
        return {"realization": self.index, "seed": self.seed, "status": self.status,
                "slips": len(t), "used": self.stats.n_used, "duration": self.duration,
                "rate": rate, "v_f": self.events.v_fine,
                "mean_drop": float(t["force_drop"].mean()) if len(t) else np.nan,
                "error": ""}  # fmt: skip


@dataclass(frozen=True)
class EnsembleResult:
    """Where the pooled report is, and what went into it."""

    report: Path
    realizations: pd.DataFrame  # REALIZATION_COLUMNS, one row per realization
    events: pd.DataFrame  # every onset, with its realization
    stats: EpochStats  # pooled over the realizations that finished
    verdict: pd.DataFrame
    forecast: ForecastResult | None = None
    stage_seconds: dict[str, float] = field(default_factory=dict)  # wall time of each stage
    realization_seconds: dict[int, dict] = field(default_factory=dict)  # and of theirs


# ----------------------------------------------------------------------------- one realization


def realization_config(cfg: Config, index: int) -> Config:
    """Realization `index` of cfg: seed + index, one engine thread unless cfg sets some
    (a worker is one core)."""
    return cfg.replace(seed=cfg.seed + index, threads=cfg.threads or 1)


def realization_dir(out: Path, index: int) -> Path:
    return Path(out) / "realizations" / f"r{index:03d}"


def run_realization(cfg: Config, directory, index: int, forecast: bool = True) -> Realization:
    """Every per-realization stage, in a Dask task (or anywhere): simulate into
    directory/run.h5, detect the slips, measure the windows before the onsets and (with
    `forecast`) the strided forecast table; each stage reuses its valid cache."""
    from stickslip.analysis.runs import run_stats, with_derived
    from stickslip.store import open_run

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    run_path = d / "run.h5"
    seconds: dict[str, float] = {}
    set_stage(d, "simulate")
    with one_line_warnings(), timed(seconds, "simulation"):  # a worker: one line a warning
        status = simulate_stage(cfg, run_path, progress=False)
    set_stage(d, "measures")
    with timed(seconds, "measures"):
        events = run_events(run_path)
        events.table.to_csv(d / "events.csv", index=False)
        table = window_measures(run_path, d / "measures.parquet", events, progress=False)
        control_table(run_path, d / "controls.parquet", events, progress=False)
        with open_run(run_path) as run:
            stats = run_stats(with_derived(table), events, np.asarray(run.wall["time"]))
        del table
    strided = None
    if forecast:
        set_stage(d, "forecast measures")
        strided = d / "forecast_measures.parquet"
        with timed(seconds, "forecast measures"):
            forecast_measures(run_path, strided, FORECAST_STRIDE)
    set_stage(d, "done")
    strided = None if strided is None else str(strided)
    return Realization(index, cfg.seed, str(run_path), status, events, stats,
                       run_duration(run_path), strided, seconds)  # fmt: skip


def set_stage(directory: Path, stage: str) -> None:
    """Record what the realization is doing (read by the progress bar)."""
    tmp = directory / f"{STAGE_FILE}.tmp"
    tmp.write_text(stage)
    atomic_replace(tmp, directory / STAGE_FILE)


def read_stage(directory: Path) -> str | None:
    try:
        return (directory / STAGE_FILE).read_text().strip() or None
    except OSError:
        return None


# ----------------------------------------------------------------------------- progress


def production_steps(cfg: Config) -> tuple[int, ...]:
    """Steps of the protocol's phases after relaxation: prepare, discard, production."""
    return (cfg.prepare_steps, cfg.discard_steps, cfg.samples * cfg.sample_every)


def simulated_steps(cfg: Config, directory: Path) -> tuple[int, str]:
    """(steps done, phase) of a running simulation, from its last checkpoint's counters
    (relaxation steps do not count: their number is not known in advance)."""
    meta = checkpoint_meta(checkpoint_path(directory / "run.h5"))
    if meta is None:
        return 0, PHASES[0]
    phase, steps = int(meta["phase"]), int(meta["phase_steps"])
    if phase >= len(PHASES):
        return sum(production_steps(cfg)), "done"
    done = sum(production_steps(cfg)[: max(phase - 1, 0)]) + (steps if phase > 0 else 0)
    return done, PHASES[phase]


def checkpoint_meta(path: Path) -> dict | None:
    """The protocol counters of a checkpoint (only its small meta entry is read), or None
    when there is none or it is being replaced."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return json.loads(str(npz[META_KEY]))["progress"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


class Tracker:
    """The ensemble's progress: steps of every realization (all of those finished, the
    checkpointed ones of those simulating), and which are running what."""

    def __init__(self, cfgs: list[Config], dirs: list[Path]):
        self.cfgs, self.dirs = cfgs, dirs
        self.steps = [sum(production_steps(c)) for c in cfgs]

    @property
    def total(self) -> int:
        return sum(self.steps)

    def __call__(self, finished: frozenset) -> tuple[int, str]:
        n, running = 0, []
        for k, (cfg, d) in enumerate(zip(self.cfgs, self.dirs, strict=True)):
            stage = None if k in finished else read_stage(d)
            if k in finished:
                n += self.steps[k]
            elif stage == "simulate":
                done, phase = simulated_steps(cfg, d)
                n += done
                running.append(f"r{k:03d} {phase} {100 * done / max(self.steps[k], 1):.0f}%")
            elif stage is not None:
                n += self.steps[k]
                running.append(f"r{k:03d} {stage}")
        text = f"{len(finished)}/{len(self.cfgs)} done"
        return n, text + (f"; {', '.join(running)}" if running else "")


def summary_line(row: dict) -> str:
    """One line about a realization that ended."""
    head = f"r{row['realization']:03d} (seed {row['seed']})"
    if row["status"] == "failed":
        return f"{head}: failed: {row['error']}"
    return (f"{head}: {row['slips']} slips in {row['duration']:.0f} tau_c, {row['used']} "
            f"used, v_f {row['v_f']:.3g}, mean drop {row['mean_drop']:.3g} "
            f"[{row['status']}]")  # fmt: skip


def _failed_row(index: int, cfg: Config, error: BaseException) -> dict:
    message = " ".join(f"{type(error).__name__}: {error}".split())
    return {"realization": index, "seed": cfg.seed, "status": "failed", "slips": np.nan,
            "used": np.nan, "duration": np.nan, "rate": np.nan, "v_f": np.nan,
            "mean_drop": np.nan, "error": message}  # fmt: skip


# ----------------------------------------------------------------------------- the ensemble


def run_ensemble(cfg: Config, out_dir, realizations: int, *, workers: int | None = None,
                 scheduler: str | None = None, force: bool = False, progress: bool = True,
                 forecast: bool = True) -> EnsembleResult:  # fmt: skip
    """Run (or continue) the ensemble of `realizations` realizations of cfg in out_dir and
    write its pooled report; see the module docstring for the layout."""
    check_counts(realizations, workers)
    out = Path(out_dir).resolve()  # workers must see the same absolute paths
    if force and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    check_ensemble_config(cfg, out)
    cfgs = [realization_config(cfg, i) for i in range(realizations)]
    dirs = [realization_dir(out, i) for i in range(realizations)]
    for d in dirs:
        (d / STAGE_FILE).unlink(missing_ok=True)
    seconds: dict[str, float] = {}
    with timed(seconds, "realizations"):
        outcomes = _run_tasks(cfgs, dirs, workers, scheduler, progress, forecast)
    result = pool(out, cfgs, outcomes, progress=progress, forecast=forecast)
    theirs = {r.index: r.seconds for r in outcomes if isinstance(r, Realization)}
    return replace(result, stage_seconds=seconds | result.stage_seconds,
                   realization_seconds=theirs)  # fmt: skip


def check_ensemble_config(cfg: Config, out: Path) -> None:
    """Record cfg in out/ensemble.toml, or refuse when out holds another config's ensemble."""
    path = out / CONFIG_FILE
    if path.exists():
        saved = from_dict(tomllib.loads(path.read_text()), source=str(path))
        if not same_physics(saved, cfg):
            raise StickslipError(f"{out}: holds an ensemble of another config; use another "
                                 "-o DIR, or --force to start again")  # fmt: skip
        return
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(cfg.to_toml())
    atomic_replace(tmp, path)


def _run_tasks(cfgs, dirs, workers, scheduler, progress, forecast) -> list:
    """Each realization's Realization, or the exception that ended its task."""
    from tqdm import tqdm

    tracker = Tracker(cfgs, dirs)

    def report(k, result, error):
        if progress:
            row = _failed_row(k, cfgs[k], error) if error is not None else result.row()
            tqdm.write(summary_line(row))

    n_workers = workers or min(len(cfgs), os.cpu_count() or 1)
    with dask_client(n_workers, scheduler) as client:
        futures = [client.submit(run_realization, c, str(d), k, forecast, pure=False)
                   for k, (c, d) in enumerate(zip(cfgs, dirs, strict=True))]  # fmt: skip
        return gather_tasks(futures, progress=progress, desc="ensemble", total=tracker.total,
                            poll=tracker, on_done=report, errors="return",
                            unit="step")  # fmt: skip


def pool(out: Path, cfgs: list[Config], outcomes: list, *, progress: bool = True,
         forecast: bool = True) -> EnsembleResult:  # fmt: skip
    """The pooled tables and report of the realizations' outcomes (failed ones listed,
    not pooled)."""
    from stickslip.analysis.run_analysis import analyze_ensemble
    from stickslip.present.report import write_report

    ok = [r for r in outcomes if isinstance(r, Realization)]
    rows = [r.row() if isinstance(r, Realization) else _failed_row(k, cfgs[k], r)
            for k, r in enumerate(outcomes)]  # fmt: skip
    table = pd.DataFrame(rows, columns=list(REALIZATION_COLUMNS))
    if not ok:
        raise StickslipError(f"{out}: every realization failed; first: {rows[0]['error']}")
    events = pooled_events(ok)
    stats = pool_epochs((r.index, r.stats) for r in ok)
    first = ok[0]
    featured = (first.index, first.run, pd.read_parquet(Path(first.run).with_name(
        "measures.parquet")), first.events)  # fmt: skip
    seconds: dict[str, float] = {}
    with timed(seconds, "pooled verdict"):
        verdict, phase = pooled_verdict(ok)
    forecast_dir = out / "report" / "forecast"
    runs, tables = [r.run for r in ok], [r.forecast_table for r in ok]

    def report(shown):  # shown: the forecast, or a call that waits for it
        analysis = analyze_ensemble(table, events, stats, verdict, phase=phase,
                                    featured=featured)  # fmt: skip
        return write_report(analysis, out / "report", forecast=shown)

    if forecast and usable_cores() > 1:  # beside the report's figures, as the main job's
        from stickslip.simulate.aside import call_aside

        with timed(seconds, "pooled forecast beside the report"):
            with call_aside(f"{__name__}:pooled_forecast", runs, tables,
                            str(forecast_dir)) as fc:  # fmt: skip
                page = report(fc)
            result = fc()
    else:
        with timed(seconds, "pooled forecast"):
            result = pooled_forecast(runs, tables, forecast_dir, progress) if forecast else None
        with timed(seconds, "report"):
            page = report(result)
    return EnsembleResult(page, table, events, stats, verdict, result, seconds)


def pooled_verdict(realizations: list[Realization]):
    """(verdict, phase): the verdict over every realization's events and the pooled
    cycle-phase curves (stickslip.analysis.windows.pooled_verdict), each realization's tables read
    from its cache in turn (bounded memory), the bootstrap over realizations as clusters."""
    from stickslip.analysis.runs import bed_height
    from stickslip.analysis.windows import pooled_verdict as pooled

    tables = (realization_tables(r) for r in realizations)
    heights = [bed_height(r.run) for r in realizations]
    return pooled(tables, [r.events for r in realizations], heights)


def realization_tables(r: Realization):
    """The RunTables of a finished realization (stickslip.analysis.windows), from its caches."""
    from stickslip.analysis.runs import run_tables, strided_rows

    run, d = Path(r.run), Path(r.run).parent
    controls = control_table(run, d / "controls.parquet", r.events, progress=False)
    strided = strided_rows(run, FORECAST_STRIDE, d / "forecast_measures.parquet")
    return run_tables(run, r.events, pd.read_parquet(d / "measures.parquet"), controls,
                      strided, FORECAST_STRIDE, r.index)  # fmt: skip


def pooled_events(realizations: list[Realization]) -> pd.DataFrame:
    """Every realization's events table, in order, with `realization` and `event` (its
    number within the realization) in front."""
    parts = [r.events.table.assign(realization=r.index, event=np.arange(len(r.events)))
             for r in realizations]  # fmt: skip
    table = pd.concat(parts, ignore_index=True)
    front = ["realization", "event"]
    return table[front + [c for c in table.columns if c not in front]]


def pooled_forecast(runs: list[str], tables: list[str], out, progress: bool = False
                    ) -> ForecastResult:  # fmt: skip
    """The forecast over the finished realizations' run files and strided tables (index
    = position among them), with the main job's cache rule (`stages.cached_forecast`)."""
    return cached_forecast([Path(p) for p in runs], Path(out), progress,
                           lambda: [pd.read_parquet(t) for t in tables])


def headline(result: EnsembleResult) -> str:
    """A few lines with the numbers a physicist looks at first."""
    from stickslip.forecast.driver import headline_lines

    table = result.realizations
    failed = table[table["status"] == "failed"]
    duration = float(table["duration"].sum())
    n = len(result.events)
    lines = [f"report: {result.report}",
             f"realizations: {len(table)} ({len(failed)} failed"
             + (f": {', '.join(f'r{i:03d}' for i in failed['realization'])})" if len(failed)
                else ")"),
             f"slips: {n} pooled in {duration:.0f} tau_c"
             + (f" (one per {duration / n:.0f} tau_c)" if n else "")
             + f", {result.stats.n_used} used for the averages"]  # fmt: skip
    from stickslip.present.verdict_text import counts_line

    fixed = result.verdict[result.verdict["window"] == "fixed"]
    lines.append(f"verdict (fixed window): {counts_line(fixed)}")
    lines += headline_lines(result.forecast)
    if result.stage_seconds:
        lines.append(stages_line(result.stage_seconds))
    if result.realization_seconds:  # the slowest realization's own stages
        k, slowest = max(result.realization_seconds.items(), key=lambda kv: sum(kv[1].values()))
        lines.append(f"slowest realization r{k:03d}: " + stages_line(slowest)[len("time: "):])
    return "\n".join(lines)
