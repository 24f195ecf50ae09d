"""The stages a job or an ensemble's realization runs, each reusing its valid cache.

simulate_stage (the run file, resumed when killed), window_measures and control_table
(the measure tables before the slips and before the control times), forecast_measures
(the strided rows) and cached_forecast (the forecast), plus the caches they share:
cached_table (Parquet, newer than its run) and read_json.
"""

from __future__ import annotations

import json
import time
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from stickslip.analysis.runs import (
    control_measures,
    measure_windows,
    run_control_times,
    run_spacing,
)
from stickslip.analysis.slips import SlipEvents
from stickslip.analysis.windows import window_samples
from stickslip.measures.pipeline import COLUMNS
from stickslip.model.config import Config, from_dict, same_physics
from stickslip.model.errors import StickslipError
from stickslip.simulate.run import MEASURE_EVERY, checkpoint_path, is_finished, simulate
from stickslip.store import open_run
from stickslip.store.checkpoint import atomic_replace

if TYPE_CHECKING:
    from stickslip.forecast.results import ForecastResult

FORECAST_STRIDE = MEASURE_EVERY  # samples between the forecast's rows, made in production


@contextmanager
def timed(seconds: dict[str, float], stage: str):
    """Add the wall time (s) of the block to seconds[stage]."""
    start = time.perf_counter()
    try:
        yield
    finally:
        seconds[stage] = seconds.get(stage, 0.0) + time.perf_counter() - start


def duration_text(seconds: float) -> str:
    """'42 s', '3 min 05 s'."""
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s" if minutes else f"{rest} s"


def stages_line(seconds: dict[str, float]) -> str:
    """'time: simulation 26 s, measures 17 s' (empty without stages)."""
    if not seconds:
        return ""
    return "time: " + ", ".join(f"{stage} {duration_text(s)}" for stage, s in seconds.items())


def check_counts(realizations: int, workers: int | None) -> None:
    """StickslipError unless realizations >= 1 and workers (if given) >= 1."""
    if int(realizations) != realizations or realizations < 1:
        raise StickslipError(f"--realizations must be >= 1, got {realizations}")
    if workers is not None and (int(workers) != workers or workers < 1):
        raise StickslipError(f"--workers must be >= 1, got {workers}")


def run_duration(run_path) -> float:
    """Production time of a run (tau_c)."""
    with open_run(run_path) as run:
        t = run.wall["time"]
        return float(t[-1] - t[0]) if len(t) else 0.0


def simulate_stage(cfg: Config, run_path: Path, progress: bool, aside: bool = False) -> str:
    """Simulate into run_path unless it holds the complete run of cfg: 'reused' (complete,
    same config), 'resumed' (from its checkpoint) or 'ran' (from the start; also when a
    run killed before its first checkpoint left an unreadable file). A finished run that is
    damaged but in part readable raises (DamagedRunError), so it is salvaged, not lost.
    aside: measure the forecast's rows in a second process (run.simulate)."""
    ckpt = checkpoint_path(run_path)
    if run_path.exists() and not ckpt.exists():
        if is_finished(run_path):
            _check_same_config(cfg, run_path)
            return "reused"
        simulate(cfg, run_path, force=True, progress=progress, measure_aside=aside)
        return "ran"
    resume = run_path.exists() or ckpt.exists()
    simulate(cfg, run_path, resume=resume, progress=progress, measure_aside=aside)
    return "resumed" if resume else "ran"


def _check_same_config(cfg: Config, run_path: Path) -> None:
    with open_run(run_path) as run:
        saved = from_dict(tomllib.loads(run.config_toml), source=str(run_path))
    if not same_physics(saved, cfg):
        raise StickslipError(f"{run_path}: holds a run of another config; use another -o "
                             "DIR, or --force to start again")  # fmt: skip


def cached_table(path: Path, source: Path, compute, valid=None) -> pd.DataFrame:
    """The Parquet table at path if it is at least as new as source, readable and
    `valid(table)`; otherwise compute() written there atomically (whole or absent)."""
    if path.exists() and path.stat().st_mtime >= source.stat().st_mtime:
        try:
            table = pd.read_parquet(path)
        except Exception:  # noqa: BLE001 (pyarrow raises many kinds on a damaged file)
            table = None
        if table is not None and (valid is None or valid(table)):
            return table
    table = compute()
    tmp = path.with_name(path.name + ".tmp")
    table.to_parquet(tmp, index=False)
    atomic_replace(tmp, path)
    return table


def window_measures(run_path: Path, path: Path, events: SlipEvents, progress: bool,
                    aside: bool = False) -> pd.DataFrame:  # fmt: skip
    """The window measure table (a row per sample), cached beside the run (recomputed if
    the run is newer or the cache is damaged or of another length). aside: measure half
    of it in a second process (analysis.measure_windows)."""
    n, dt = run_spacing(run_path)
    window = window_samples(dt)

    def compute():
        return measure_windows(run_path, events.onsets, window, progress=progress, aside=aside)

    return cached_table(path, run_path, compute, lambda t: _has(t, COLUMNS) and len(t) == n)


def control_table(run_path: Path, path: Path, events: SlipEvents, progress: bool,
                  aside: bool = False) -> tuple[np.ndarray, pd.DataFrame]:  # fmt: skip
    """The control times of a run (windows.control_times) and the measure table of the
    window before each, cached like `window_measures` (and measured again when it lacks
    a control time's row)."""
    n = run_spacing(run_path)[0]
    at = run_control_times(run_path, events)

    def compute():
        return control_measures(run_path, events, at=at, progress=progress, aside=aside)[1]

    def valid(t):
        return (_has(t, COLUMNS) and len(t) == n
                and bool(np.all(np.isfinite(t["Z"].to_numpy()[at]))))  # fmt: skip

    return at, cached_table(path, run_path, compute, valid)


def _has(table: pd.DataFrame, columns) -> bool:
    return set(columns) <= set(table.columns)


def forecast_measures(run_path: Path, path: Path, stride: int = FORECAST_STRIDE,
                      progress: bool = False) -> pd.DataFrame:  # fmt: skip
    """The forecast's strided measure table of a run (stickslip.forecast.driver.strided_measures),
    cached like `window_measures`."""
    from stickslip.forecast.measuring import strided_measures

    def compute():
        return strided_measures(run_path, stride, progress=progress)

    def valid(table):
        samples = table["sample"].to_numpy() if "sample" in table else np.zeros(0)
        return _has(table, COLUMNS) and bool(np.all(samples % stride == 0))

    return cached_table(path, run_path, compute, valid)


def read_json(path: Path, source: Path) -> dict | None:
    """The JSON object at path if at least as new as source and readable, else None."""
    if not path.exists() or path.stat().st_mtime < source.stat().st_mtime:
        return None
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _forecast_inputs(runs: list[Path]) -> dict:
    return {"runs": [str(p) for p in runs], "stride": FORECAST_STRIDE}


def _fresh_forecast(runs: list[Path], out: Path) -> ForecastResult | None:
    """The forecast in `out` if it is newer than every run, made from these runs and
    readable."""
    from stickslip.forecast.results import ForecastResult

    newest = max((Path(p) for p in runs), key=lambda p: p.stat().st_mtime)
    done = read_json(out / "forecast.json", newest)
    if done is None or read_json(out / "inputs.json", newest) != _forecast_inputs(runs):
        return None
    try:
        return ForecastResult.from_json(done)
    except ValueError:  # not a forecast's layout: made again
        return None


def forecast_is_fresh(runs: list[Path], out: Path) -> bool:
    """Whether `cached_forecast(runs, out, ...)` would reuse what is in `out`."""
    return _fresh_forecast(runs, out) is not None


def cached_forecast(runs: list[Path], out: Path, progress: bool,
                    tables=None) -> ForecastResult:  # fmt: skip
    """`stickslip.forecast.driver.forecast_runs` over the run files `runs` into `out`, reused when
    out/forecast.json is newer than every run and was made from the same runs at the same
    stride (recorded in out/inputs.json). `tables`: a callable giving the runs' strided
    measure tables, if they are already measured."""
    from stickslip.forecast.driver import forecast_runs
    from stickslip.present.plots import forecast_figures

    done = _fresh_forecast(runs, out)
    if done is not None:
        return done
    inputs = _forecast_inputs(runs)
    marker = out / "inputs.json"
    result = forecast_runs(runs, out, stride=FORECAST_STRIDE, progress=progress,
                           tables=None if tables is None else tables(),
                           draw=forecast_figures)  # fmt: skip
    tmp = marker.with_name(marker.name + ".tmp")
    tmp.write_text(json.dumps(inputs))
    atomic_replace(tmp, marker)
    return result


def read_forecast(out: Path) -> ForecastResult | None:
    """The forecast in out/forecast.json if there is a readable one, else None."""
    from stickslip.forecast.results import ForecastResult

    try:
        return ForecastResult.from_json(json.loads((out / "forecast.json").read_text()))
    except (OSError, ValueError):
        return None
