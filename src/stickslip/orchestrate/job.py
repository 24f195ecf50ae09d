"""The main job: simulate, detect slips, measure before every slip, report.

    stickslip run [PRESET|CONFIG.toml] [-o DIR] [--realizations K]

Works in DIR (default ./stickslip-demo): DIR/run.h5 (the trajectory), DIR/events.csv,
DIR/measures.parquet (every measure in the window before each slip, by exact replay),
DIR/report/forecast/ (slip forecasts from the precursors, stickslip.forecast.driver) and
DIR/report/index.html. Running it again resumes a killed simulation and reuses every
finished stage. With K > 1 realizations it runs an ensemble (stickslip.orchestrate.ensemble).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from stickslip.analysis.runs import (
    control_measures,
    measure_windows,
    run_events,
    run_spacing,
    run_verdict,
    strided_rows,
    window_samples,
)
from stickslip.analysis.slips import SlipEvents
from stickslip.dem.threads import usable_cores
from stickslip.model.config import Config
from stickslip.orchestrate.stages import (
    FORECAST_STRIDE,
    cached_forecast,
    check_counts,
    control_table,
    read_forecast,
    run_duration,
    simulate_stage,
    stages_line,
    timed,
    window_measures,
)
from stickslip.simulate.run import spare_core

if TYPE_CHECKING:
    from stickslip.forecast.results import ForecastResult

@dataclass(frozen=True)
class JobResult:
    report: Path
    events: SlipEvents
    duration: float  # production time, tau_c
    forecast: ForecastResult | None = None  # if it ran
    stage_seconds: dict[str, float] = field(default_factory=dict)  # wall time of each stage


def run_job(cfg: Config, out_dir, *, force: bool = False, progress: bool = True,
            forecast: bool = True, realizations: int = 1, workers: int | None = None,
            scheduler: str | None = None):  # fmt: skip
    """Run every stage that is not done yet; returns where the report is.

    realizations > 1: an ensemble of independent realizations on Dask (workers: local
    processes, default one per core; or an existing scheduler's address), see
    stickslip.orchestrate.ensemble.run_ensemble, which returns an EnsembleResult instead.
    """
    check_counts(realizations, workers)
    if realizations > 1:
        from stickslip.orchestrate.ensemble import run_ensemble

        return run_ensemble(cfg, out_dir, realizations, workers=workers, scheduler=scheduler,
                            force=force, progress=progress, forecast=forecast)  # fmt: skip
    out = Path(out_dir)
    if force and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    run_path = out / "run.h5"
    spare = usable_cores() > 1  # after the simulation: whatever its engine's threads
    seconds: dict[str, float] = {}
    with timed(seconds, "simulation"):
        simulate_stage(cfg, run_path, progress, aside=forecast and spare_core(cfg))
    with timed(seconds, "measures before the slips"):
        events = run_events(run_path)
        events.table.to_csv(out / "events.csv", index=False)
        table = window_measures(run_path, out / "measures.parquet", events, progress,
                                aside=spare)  # fmt: skip
        controls = control_table(run_path, out / "controls.parquet", events, progress,
                                 aside=spare)  # fmt: skip
        verdict, phase = run_verdict(run_path, events, table, controls,
                                     strided_rows(run_path, FORECAST_STRIDE), FORECAST_STRIDE)
    forecast_dir = out / "report" / "forecast"
    from stickslip.analysis.run_analysis import analyze_run
    from stickslip.present.report import write_report

    def report(shown):  # shown: the forecast, or a call that waits for it
        analysis = analyze_run(run_path, table, events, verdict=verdict, phase=phase)
        return write_report(analysis, out / "report", forecast=shown)

    if forecast and spare:  # the forecast in a second process while the figures are drawn
        from stickslip.simulate.aside import call_aside

        with timed(seconds, "forecast beside the report"):
            with call_aside("stickslip.orchestrate.stages:cached_forecast", [run_path],
                            forecast_dir, False) as fc:  # fmt: skip
                page = report(fc)
            result = fc()
    else:
        with timed(seconds, "forecast"):
            result = cached_forecast([run_path], forecast_dir, progress) if forecast else None
        with timed(seconds, "report"):
            page = report(result)
    return JobResult(page, events, run_duration(run_path), result, seconds)


def headline(result) -> str:
    """A few lines with the numbers a physicist looks at first."""
    if not isinstance(result, JobResult):
        from stickslip.orchestrate.ensemble import headline as ensemble_headline

        return ensemble_headline(result)
    from stickslip.forecast.driver import headline_lines

    t = result.events.table
    lines = [f"report: {result.report}"]
    n = len(t)
    lines.append(f"slips: {n} in {result.duration:.0f} tau_c"
                 + (f" (one per {result.duration / n:.0f} tau_c)" if n else ""))  # fmt: skip
    if n:
        drop, peak = np.nanmean(t["force_drop"]), np.nanmedian(t["peak_vx"])
        lines.append(f"mean force drop {drop:.3g}, median peak v_x {peak:.3g}, "
                     f"v_f {result.events.v_fine:.3g}")  # fmt: skip
    lines += headline_lines(result.forecast)
    if result.stage_seconds:
        lines.append(stages_line(result.stage_seconds))
    return "\n".join(lines)


def report_run(run_path, out_dir=None, *, table=None, progress: bool = True,
               animate: bool = True) -> Path:  # fmt: skip
    """Write the report of a run file (default folder: RUN-report/ beside it), with the
    animation of a slip unless not `animate`: the slips from its wall series, every
    measure in the window before each (and before the control times) by replay; or, given
    `table` (a measure table, or its Parquet or CSV file), that table and no controls.
    The forecast is shown if `stickslip forecast RUN -o <report>/forecast` made one."""
    from stickslip.analysis.run_analysis import analyze_run
    from stickslip.present.report import write_report

    run_path = Path(run_path)
    out = Path(out_dir) if out_dir else run_path.with_name(run_path.stem + "-report")
    events = run_events(run_path)
    verdict = phase = None
    if table is None:
        window = window_samples(run_spacing(run_path)[1])
        aside = usable_cores() > 1
        table = measure_windows(run_path, events.onsets, window, progress=progress,
                                aside=aside)  # fmt: skip
        controls = control_measures(run_path, events, progress=progress, aside=aside)
        verdict, phase = run_verdict(run_path, events, table, controls,
                                     strided_rows(run_path, FORECAST_STRIDE), FORECAST_STRIDE)
    elif not isinstance(table, pd.DataFrame):
        table = read_table(table)
    analysis = analyze_run(run_path, table, events, verdict=verdict, phase=phase,
                           forecast=read_forecast(out / "forecast"), animate=animate)
    return write_report(analysis, out)


def read_table(path) -> pd.DataFrame:
    """A measure table written as Parquet (.parquet) or CSV (anything else)."""
    path = Path(path)
    return pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
