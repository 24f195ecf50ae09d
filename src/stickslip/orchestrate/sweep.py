"""Parameter sweeps: one simulation per point of a grid over config keys, each a Dask task
writing its own run file (resumed if a checkpoint exists, skipped if complete), and one
table of every run's slips and regime (usage and file format: docs/interop.md).
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.slips import SlipDetection, wall_slips
from stickslip.model.config import Config, from_dict, read_study_file
from stickslip.model.config import load as load_config
from stickslip.model.errors import StickslipError, one_line_warnings
from stickslip.orchestrate.dask import dask_client, gather_results
from stickslip.simulate.run import checkpoint_path, is_finished, simulate
from stickslip.store import open_run

REGIMES = ("stick-slip", "steady sliding", "creep/stick")
SLIP_PEAK_FACTOR = 10.0  # a stick-slip slip peaks above 10 v*_f
MIN_SLIPS = 3
SLIDING_FRACTION = 0.5  # steady sliding: v_x > v*_f in more than half the samples
SWEEP_KEYS = ("base", "name", "set", "grid", "detection")


def regime(vx: np.ndarray, peaks: np.ndarray, v_rough: float) -> str:
    """'steady sliding' if v_x > v*_f in more than half the samples; else 'stick-slip' if
    at least 3 slips peak above 10 v*_f; else 'creep/stick'. v*_f = v_rough."""
    if vx.size and np.mean(vx > v_rough) > SLIDING_FRACTION:
        return "steady sliding"
    if np.count_nonzero(peaks > SLIP_PEAK_FACTOR * v_rough) >= MIN_SLIPS:
        return "stick-slip"
    return "creep/stick"


def run_summary(run_path, detection: SlipDetection | None = None) -> dict:
    """Slip count, mean interval, mean force drop, moving fraction and regime of a run."""
    params = detection or SlipDetection()
    with open_run(run_path) as run:
        vx = np.asarray(run.wall["vx"])
        events = wall_slips(run.wall, params)
    table = events.table
    return {
        "slips": len(events),
        "mean_interval": float(table["interval"].mean()) if len(table) else np.nan,
        "mean_force_drop": float(table["force_drop"].mean()) if len(table) else np.nan,
        "moving_fraction": float(np.mean(vx > params.v_rough)) if vx.size else np.nan,
        "regime": regime(vx, table["peak_vx"].to_numpy(float), params.v_rough),
    }


def run_point(cfg: Config, path, detection: SlipDetection | None = None) -> dict:
    """Simulate one sweep point into ``path`` (simulate_point) and summarise it."""
    status = simulate_point(cfg, path)
    return {"run": Path(path).name, "status": status} | run_summary(path, detection)


def simulate_point(cfg: Config, path) -> str:
    """Simulate cfg into ``path``: resumed from its checkpoint, skipped if the run is
    complete ('ran', 'resumed' or 'skipped'). A summary needs the wall series only, so
    no forecast rows are measured during production (a fifth of its time at N = 2500)."""
    path = Path(path)
    if path.exists() and is_finished(path):
        return "skipped"
    resume = checkpoint_path(path).exists() or path.exists()
    with one_line_warnings():  # a worker passes its output on: one line a warning
        simulate(cfg, path, resume=resume, progress=False, measure_every=0)
    return "resumed" if resume else "ran"


@contextlib.contextmanager
def exclusive(path: Path):
    """Hold an exclusive lock on ``path``.lock: a run a killed study left running on a
    cluster's worker finishes before its resubmitted task reads or resumes the file."""
    with open(path.with_name(path.name + ".lock"), "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _sweep_error(path, message: str) -> StickslipError:
    return StickslipError(f"{path}: {message}")


def _read_sweep(path: Path) -> dict:
    data = read_study_file(path, "sweep", SWEEP_KEYS, StickslipError)
    for table in ("set", "grid", "detection"):
        if not isinstance(data.get(table, {}), dict):
            raise _sweep_error(path, f"'{table}' must be a table")
    return data


def _grid(path: Path, grid: Mapping, fixed: Mapping) -> dict[str, list]:
    if not grid:
        raise _sweep_error(path, "[grid] is empty: name at least one key and its values")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise _sweep_error(path, f"[grid] '{key}' must be a non-empty list of values")
        if len(set(map(repr, values))) != len(values):
            raise _sweep_error(path, f"[grid] '{key}' repeats a value")
        if key in fixed:
            raise _sweep_error(path, f"'{key}' is both in [set] and in [grid]")
    return dict(grid)


def _detection(path: Path, values: Mapping) -> SlipDetection:
    try:
        return SlipDetection(**values)
    except TypeError as exc:
        raise _sweep_error(path, f"[detection]: {exc}") from None
    except ValueError as exc:
        raise _sweep_error(path, f"[detection] {exc}") from None


def load_sweep(sweep_toml) -> tuple[list[dict], list[Config], SlipDetection, str]:
    """(points, their configs, slip detection, name) of a sweep file, all validated."""
    path = Path(sweep_toml)
    data = _read_sweep(path)
    base_spec = data["base"]
    if base_spec.endswith(".toml") and not Path(base_spec).is_absolute():
        base_spec = str(path.parent / base_spec)
    base = from_dict(data.get("set", {}), load_config(base_spec), source=f"{path} [set]")
    grid = _grid(path, data.get("grid", {}), data.get("set", {}))
    points = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]
    configs = [from_dict(p, base, source=f"{path} [grid]") for p in points]
    name = str(data.get("name", path.stem))
    return points, configs, _detection(path, data.get("detection", {})), name


def point_name(point: Mapping) -> str:
    """File stem of a sweep point, e.g. ``pressure=0.01_v_s=0.002``."""
    return "_".join(f"{key}={value!r}".replace("'", "") for key, value in point.items())


def sweep(
    sweep_toml,
    out_dir,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Run every point of a sweep file as a Dask task, one run file each under
    ``out_dir``; write ``NAME-summary.csv`` (and ``NAME-regimes.png`` when the grid has
    two keys) there and return the summary table (a row per point)."""
    points, configs, detection, name = load_sweep(sweep_toml)
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    paths = [str(out / f"{point_name(p)}.h5") for p in points]
    with dask_client(workers, scheduler) as client:
        futures = [client.submit(run_point, cfg, path, detection, pure=False)
                   for cfg, path in zip(configs, paths, strict=True)]  # fmt: skip
        rows = gather_results(client, futures, progress, "sweep")
    summary = pd.DataFrame([p | r for p, r in zip(points, rows, strict=True)])
    summary.to_csv(out / f"{name}-summary.csv", index=False)
    keys = list(points[0])
    if len(keys) == 2:
        from stickslip.present.plots import plot_regime_map

        plot_regime_map(summary, keys, out / f"{name}-regimes.png")
    return summary


