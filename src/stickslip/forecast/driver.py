"""Forecasting slips from the precursor measures, evaluated on later, unseen slips.

Every `stride`-th production sample s of a run is measured (the frame pair s, s+1, so the
pair measures of row s are complete; `strided_measures`). Each measured sample in a stick
phase (at or after the previous slip's end, before the next onset) gets, per horizon H
(tau_c), the label "a slip starts within the next H tau_c", counted from the time the
row is fully known (t_s plus one sample spacing). Features are the measures over a short
trailing window; models are a logistic regression and gradient-boosted trees. Training
uses the earlier slip cycles, testing the later ones, with at least one whole cycle left
out between them. Details and how to read the results: docs/forecast.md.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.runs import run_events
from stickslip.forecast.evaluation import forecast_tables, too_few
from stickslip.forecast.labels import slip_cycles
from stickslip.forecast.measuring import strided_measures
from stickslip.forecast.results import (
    ForecastResult,
    SetScore,
    SplitResult,
    TtfScore,
)
from stickslip.store import open_run
from stickslip.store.checkpoint import atomic_replace

MEASURES_TABLE = "forecast_measures.parquet"


def forecast_run(run_path, out_dir, *, horizons=(1, 2, 5), stride: int = 5, progress: bool = False,
                 table: pd.DataFrame | None = None, draw=None) -> ForecastResult:  # fmt: skip
    """Forecast the slips of one run: `forecast_runs` of one realization.

    stride: samples between measured rows (5 = 1 tau_c at the paper's spacing);
    table: an already measured `strided_measures` table to reuse instead.
    """
    return forecast_runs([run_path], out_dir, stride=stride, horizons=horizons,
                         progress=progress, tables=None if table is None else [table],
                         draw=draw)  # fmt: skip


def forecast_runs(run_paths, out_dir, *, stride: int = 10, horizons=(1, 2, 5),
                  progress: bool = True, tables=None, draw=None) -> ForecastResult:  # fmt: skip
    """Forecast the slips of one or more realizations (run files, index = realization);
    write forecast.json and the strided measures as Parquet (with a `realization` column)
    into `out_dir`; return the result (see `forecast_tables`).

    tables: the realizations' `strided_measures(run_path, stride)` tables, if already
    measured (else measured here, or read from what the run measured in production);
    draw: draw(result, out_dir) -> {figure: file name} draws its figures before
    forecast.json is written (stickslip.present.plots.forecast_figures), None: no figures.
    """
    paths = [Path(p) for p in run_paths]
    if not paths:
        raise ValueError("forecast_runs needs at least one run file")
    if tables is not None and len(tables) != len(paths):
        raise ValueError(f"{len(tables)} measure tables for {len(paths)} run files")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tables is None:
        tables = [strided_measures(p, stride, progress=progress) for p in paths]
    cycles, delays, n_slips = [], [], []
    for path in paths:
        events = run_events(path)
        with open_run(path) as run:
            time = run.wall["time"]
        delays.append(float(np.median(np.diff(time))) if time.size > 1 else 0.0)
        cycles.append(slip_cycles(events, time))
        n_slips.append(len(events))
    pd.concat([t.assign(realization=r) for r, t in enumerate(tables)]).to_parquet(
        out / MEASURES_TABLE, index=False)  # fmt: skip
    usable = [len(t) >= 2 for t in tables]
    if any(usable):
        keep = [r for r, ok in enumerate(usable) if ok]
        result = forecast_tables([tables[r] for r in keep], [cycles[r] for r in keep],
                                 [delays[r] for r in keep], horizons=horizons,
                                 progress=progress)  # fmt: skip
    else:
        result = ForecastResult(too_few(horizons, 0, 6), n_events=0)
    result = replace(result, run=paths[0].name if len(paths) == 1 else [p.name for p in paths],
                     stride=int(stride), sample_spacing=delays[0], n_slips=int(sum(n_slips)),
                     measures_table=MEASURES_TABLE)  # fmt: skip
    if draw is not None:
        result = replace(result, figures=draw(result, out))
    tmp = out / "forecast.json.tmp"  # whole or absent, even if killed while writing
    tmp.write_text(json.dumps(result.to_json(), indent=1) + "\n")
    atomic_replace(tmp, out / "forecast.json")
    return result


HEADLINE_SETS = ("all", "local", "spring_force")


def headline_lines(result: ForecastResult | None) -> list[str]:
    """The forecast's lines of the job's headline: per split and horizon, the test AUC
    [95 % interval] of all measures, the local ones and the spring-force baseline, with
    the number of test slips ("too few test slips" below MIN_TEST_SLIPS); then the
    time-to-failure R^2 of the same sets."""
    if result is None:
        return []
    if result.status == "too_few_slips":
        return [f"forecast: {result.message}"]
    lines = []
    for kind, res in result.splits.items():
        lines += _split_lines(kind, res)
    return lines


def _split_lines(kind: str, res: SplitResult) -> list[str]:
    name = f"split by {kind}"
    if res.status == "too_few_slips":
        return [f"forecast ({name}): {res.message}"]
    lines = []
    for h, hr in res.horizons.items():
        head = f"forecast ({name}) H = {h} tau_c"
        if hr.status != "ok":
            lines.append(f"{head}: {hr.note}")
            continue
        lines.append(f"{head}, {hr.counts.test_slips} test slips: test AUC "
                     + _headline_cells(hr.sets, "auc"))  # fmt: skip
    if res.ttf is not None and res.ttf.status == "ok":
        lines.append(f"time to failure ({name}), {res.ttf.test_slips} test slips: R^2 "
                     + _headline_cells(res.ttf.sets, "r2"))  # fmt: skip
    elif res.ttf is not None:
        lines.append(f"time to failure ({name}): {res.ttf.message}")
    return lines


def _headline_cells(sets: dict, key: str) -> str:
    """'all 0.85 [0.71, 0.95], local ..., spring force ...' (HEADLINE_SETS)."""
    return ", ".join(f"{k.replace('_', ' ')} {with_interval(sets.get(k), key)}"
                     for k in HEADLINE_SETS)  # fmt: skip


def with_interval(entry: SetScore | TtfScore | None, key: str) -> str:
    """'0.85 [0.71, 0.95]' for entry's `key` ("auc" or "r2") and its interval, or 'n/a'
    without a value."""
    value, ci = getattr(entry, key, None), getattr(entry, f"{key}_ci", None)
    if value is None:
        return "n/a"
    return f"{value:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
