"""The main job: simulate, detect slips, measure before every slip, report.

    stickslip run [PRESET|CONFIG.toml] [-o DIR]

Works in DIR (default ./stickslip-demo): DIR/run.h5 (the trajectory), DIR/events.csv,
DIR/measures.parquet (every measure in the window before each slip, by exact replay),
DIR/report/forecast/ (slip forecasts from the precursors, stickslip.forecast) and
DIR/report/index.html. Running it again resumes a killed simulation and reuses every
finished stage.
"""

from __future__ import annotations

import json
import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis import measure_windows, run_events
from stickslip.checkpoint import atomic_replace
from stickslip.config import Config, from_dict
from stickslip.errors import StickslipError
from stickslip.events import SlipEvents
from stickslip.run import checkpoint_path, is_complete, simulate
from stickslip.store import open_run

WINDOW = 100  # samples before each onset (20 tau_c at the paper's sampling)
FORECAST_STRIDE = 10  # samples between the forecast's measured rows (2 tau_c)


@dataclass(frozen=True)
class JobResult:
    report: Path
    events: SlipEvents
    duration: float  # production time, tau_c
    forecast: dict | None = None  # stickslip.forecast result, if it ran


def run_job(cfg: Config, out_dir, *, force: bool = False, progress: bool = True,
            forecast: bool = True) -> JobResult:  # fmt: skip
    """Run every stage that is not done yet; returns where the report is."""
    out = Path(out_dir)
    if force and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    run_path = out / "run.h5"
    _simulate(cfg, run_path, progress)
    events = run_events(run_path)
    events.table.to_csv(out / "events.csv", index=False)
    table = _measures(run_path, out / "measures.parquet", events, progress)
    result = _forecast(run_path, out / "report" / "forecast", progress) if forecast else None
    from stickslip.report import write_report

    report = write_report(run_path, out / "report", table=table, events=events)
    with open_run(run_path) as run:
        t = run.wall["time"]
        duration = float(t[-1] - t[0]) if len(t) else 0.0
    return JobResult(report, events, duration, result)


def _simulate(cfg: Config, run_path: Path, progress: bool) -> None:
    if run_path.exists() and not checkpoint_path(run_path).exists() and is_complete(run_path):
        _check_same_config(cfg, run_path)
        return
    resume = run_path.exists() or checkpoint_path(run_path).exists()
    simulate(cfg, run_path, resume=resume, progress=progress)


def _check_same_config(cfg: Config, run_path: Path) -> None:
    with open_run(run_path) as run:
        saved = from_dict(tomllib.loads(run.config_toml), source=str(run_path))
    if saved.replace(threads=cfg.threads) != cfg:
        raise StickslipError(f"{run_path}: holds a run of another config; use another -o "
                             "DIR, or --force to start again")  # fmt: skip


def _measures(run_path: Path, path: Path, events: SlipEvents, progress: bool) -> pd.DataFrame:
    """The window measure table, cached beside the run (recomputed if the run is newer)."""
    if path.exists() and path.stat().st_mtime >= run_path.stat().st_mtime:
        return pd.read_parquet(path)
    table = measure_windows(run_path, events.onsets, WINDOW, progress=progress)
    tmp = path.with_suffix(".tmp")
    table.to_parquet(tmp, index=False)
    atomic_replace(tmp, path)
    return table


def _forecast(run_path: Path, out: Path, progress: bool) -> dict:
    """The forecast of the run's slips, cached beside the report (redone if the run is newer)."""
    from stickslip.forecast import forecast_run

    done = out / "forecast.json"
    if done.exists() and done.stat().st_mtime >= run_path.stat().st_mtime:
        result = json.loads(done.read_text())
        if result.get("stride") == FORECAST_STRIDE:
            return result
    return forecast_run(run_path, out, stride=FORECAST_STRIDE, progress=progress)


def headline(result: JobResult) -> str:
    """A few lines with the numbers a physicist looks at first."""
    t = result.events.table
    lines = [f"report: {result.report}"]
    n = len(t)
    lines.append(f"slips: {n} in {result.duration:.0f} tau_c"
                 + (f" (one per {result.duration / n:.0f} tau_c)" if n else ""))  # fmt: skip
    if n:
        drop, peak = np.nanmean(t["force_drop"]), np.nanmedian(t["peak_vx"])
        lines.append(f"mean force drop {drop:.3g}, median peak v_x {peak:.3g}, "
                     f"v_f {result.events.v_fine:.3g}")  # fmt: skip
    lines += _forecast_lines(result.forecast)
    return "\n".join(lines)


def _forecast_lines(forecast: dict | None) -> list[str]:
    """One line per horizon: test AUC of all measures against the spring-force baseline."""
    out = []
    for h, sets in (forecast or {}).get("horizons", {}).items():
        auc = {k: (sets.get(k) or {}).get("auc") for k in ("all", "local", "spring_force")}
        if all(isinstance(v, float) for v in auc.values()):
            out.append(f"forecast H = {h} tau_c: test AUC all {auc['all']:.2f}, local "
                       f"{auc['local']:.2f}, spring force {auc['spring_force']:.2f}")  # fmt: skip
    return out


def report_run(run_path, out_dir=None, *, progress: bool = True) -> Path:
    """Detect slips, measure before each by replay, and write the report of a run file."""
    run_path = Path(run_path)
    out = Path(out_dir) if out_dir else run_path.with_name(run_path.stem + "-report")
    events = run_events(run_path)
    table = measure_windows(run_path, events.onsets, WINDOW, progress=progress)
    from stickslip.report import write_report

    return write_report(run_path, out, table=table, events=events)
