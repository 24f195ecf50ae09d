"""Measures and parameter sweeps on a Dask cluster (usage and file format: docs/interop.md).

`measure_table_dask` splits a run's stored frames into chunks of consecutive frames, one
task per chunk; each task opens the run file itself (workers must see the same path)
and measures its frames plus the first frame of the next chunk, for the pair measures of
its last row. The table equals `measure_table` over the whole run, bit for bit.

`sweep` runs one simulation per point of a grid over config keys, each a task writing
its own run file (resumed if a checkpoint exists, skipped if complete), and summarises
every run's slips and regime in one table. `run_trial_seed` is the calibration study's
task (stickslip.calibrate): one seed of a trial through `run_point`, as a slip record.

Dask (``pip install "stickslip[dask]"``) is imported only when these functions run.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import itertools
import logging
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.config import Config, from_dict, read_study_file
from stickslip.config import load as load_config
from stickslip.errors import StickslipError, one_line_warnings
from stickslip.events import SlipDetection, wall_slips
from stickslip.measures.pipeline import measure_table
from stickslip.run import checkpoint_path, is_finished, simulate
from stickslip.store import open_run

REGIMES = ("stick-slip", "steady sliding", "creep/stick")
SLIP_PEAK_FACTOR = 10.0  # a stick-slip slip peaks above 10 v*_f
MIN_SLIPS = 3
SLIDING_FRACTION = 0.5  # steady sliding: v_x > v*_f in more than half the samples
SWEEP_KEYS = ("base", "name", "set", "grid", "detection")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise StickslipError('Dask is needed for this: pip install "stickslip[dask]"') from None
    return distributed


@contextlib.contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None, *, connect_timeout=None):
    """A dask.distributed Client: on ``scheduler`` (an address) if given, else on a new
    LocalCluster of ``workers`` processes with one thread each (closed on exit).
    connect_timeout: seconds to wait for the scheduler (default: Dask's setting); one
    that cannot be reached is a StickslipError."""
    dd = _distributed()
    if scheduler is not None:
        try:
            wait = {} if connect_timeout is None else {"timeout": connect_timeout}
            client = dd.Client(scheduler, **wait)
        except (OSError, TimeoutError, ValueError) as exc:
            message = " ".join(str(exc).split())
            raise StickslipError(f"cannot reach the Dask scheduler at {scheduler}: "
                                 f"{message}") from None  # fmt: skip
        with client:
            yield client
        return
    if workers < 1:
        raise StickslipError(f"workers must be >= 1, got {workers}")
    cluster = dd.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=":0", silence_logs=logging.ERROR)  # fmt: skip
    with cluster, dd.Client(cluster) as client:  # the client closes first, then the cluster
        client.register_worker_callbacks(setup=bars_without_semaphore)
        yield client


def bars_without_semaphore() -> None:
    """In a local cluster's worker (before its first task): tqdm's bars lock with a lock
    of the process, not a multiprocessing one.

    tqdm makes its first bar in a process, shown or not, take a multiprocessing RLock: a
    named POSIX semaphore, registered with the resource tracker that the worker shares
    with the process that started the cluster. The nanny kills a worker that has not
    stopped a few seconds after it was asked to (a task still running, a loaded machine);
    a killed worker cannot unregister its semaphore, and the tracker then ends the whole
    command with "resource_tracker: There appear to be N leaked semaphore objects to
    clean up at shutdown". A worker's bars are never drawn beside another process's (its
    tasks run with progress off, one thread each), so a lock of its own is enough."""
    import threading

    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())


def gather_tasks(futures: list, *, progress: bool = False, desc: str = "tasks",
                 total: float | None = None, poll=None, on_done=None,
                 errors: str = "raise", interval: float = 1.0,
                 unit: str = "task") -> list:  # fmt: skip
    """Results of ``futures`` in their order, with one progress bar as they run.

    The bar counts finished tasks, or with ``poll`` it shows ``poll(finished)`` (the set
    of finished indices -> (units done, postfix text)) out of ``total`` units (named
    ``unit``), polled every ``interval`` seconds. ``on_done(index, result, error)`` runs
    on the caller as each task ends (error None, or the exception). errors: 'raise' (the
    first error) or 'return' (the exception in place of a failed task's result).
    """
    from tqdm import tqdm

    dd = _distributed()
    results: list = [None] * len(futures)
    index = {f.key: k for k, f in enumerate(futures)}
    remaining, finished = set(futures), set()
    bar = tqdm(total=len(futures) if total is None else total, desc=desc, disable=not progress,
               dynamic_ncols=True, unit=unit, unit_scale=total is not None)  # fmt: skip
    with bar:
        while remaining:
            try:
                done = dd.wait(list(remaining), timeout=interval,
                               return_when="FIRST_COMPLETED").done  # fmt: skip
            except TimeoutError:
                done = set()
            for future in done:
                k = index[future.key]
                remaining.discard(future)
                finished.add(k)
                results[k], error = _outcome(future)
                if error is not None and errors == "raise":
                    raise error
                if on_done is not None:
                    on_done(k, results[k], error)
            n, postfix = (len(finished), "") if poll is None else poll(frozenset(finished))
            bar.n = n
            bar.set_postfix_str(postfix, refresh=False)
            bar.refresh()
    return results


def _outcome(future):
    """(result, None) of a finished future, or (exception, exception) of a failed one."""
    try:
        return future.result(), None
    except (Exception, asyncio.CancelledError) as exc:  # noqa: BLE001 (the caller's to record)
        return exc, exc


def _gather(client, futures: list, progress: bool, desc: str) -> list:
    """Results of ``futures`` in order, with a progress bar as they complete."""
    return gather_tasks(futures, progress=progress, desc=desc)


# ----------------------------------------------------------------------------- measures


def frame_chunks(n_frames: int, chunk: int) -> list[tuple[int, int]]:
    """[a, b) ranges of ``chunk`` consecutive frames covering 0 .. n_frames."""
    if chunk < 1:
        raise StickslipError(f"chunk must be >= 1 frame, got {chunk}")
    return [(a, min(a + chunk, n_frames)) for a in range(0, n_frames, chunk)]


def measure_chunk(run_path, a: int, b: int, triangles: bool = True) -> pd.DataFrame:
    """Rows a .. b-1 of the run's measure table (reads frames a .. b, one past the chunk
    for the pair measures of row b-1 unless b is the last frame)."""
    with open_run(run_path) as run:
        stop = min(b + 1, run.n_frames)
        table = measure_table(run.cell, run.frames(a, stop), triangles=triangles,
                              source=run_path, first=a)  # fmt: skip
    return table.iloc[: b - a]


def measure_table_dask(
    run_path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    chunk: int = 256,
    progress: bool = False,
    triangles: bool = True,
) -> pd.DataFrame:
    """The measure table of a run (see stickslip.measures.pipeline), computed by Dask in
    chunks of ``chunk`` frames; identical to ``measure_table(run.cell, run.frames())``."""
    run_path = str(Path(run_path).resolve())
    with open_run(run_path) as run:
        chunks = frame_chunks(run.n_frames, chunk)
    if not chunks:
        return measure_chunk(run_path, 0, 0, triangles)
    with dask_client(workers, scheduler) as client:
        futures = [client.submit(measure_chunk, run_path, a, b, triangles, pure=False)
                   for a, b in chunks]  # fmt: skip
        parts = _gather(client, futures, progress, "measures")
    return pd.concat(parts, ignore_index=True)


# ----------------------------------------------------------------------------- sweeps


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
    """Simulate one sweep point into ``path`` (resume from its checkpoint, skip if the
    run is complete) and summarise it. Its summary needs the wall series only, so no
    forecast rows are measured during production (a fifth of its time at N = 2500)."""
    path = Path(path)
    if path.exists() and is_finished(path):
        status = "skipped"
    else:
        resume = checkpoint_path(path).exists() or path.exists()
        with one_line_warnings():  # a worker passes its output on: one line a warning
            simulate(cfg, path, resume=resume, progress=False, measure_every=0)
        status = "resumed" if resume else "ran"
    return {"run": path.name, "status": status} | run_summary(path, detection)


def run_trial_seed(cfg: Config, path: str, detection: SlipDetection) -> dict:
    """One run of a calibration trial (a Dask task of stickslip.calibrate.study):
    simulate via run_point (resumed from its checkpoint, skipped if complete) and return
    its slip record (calibrate.objective.run_record) with seed, regime, run status,
    relax_steps (those of its relaxation: relax_max_steps if it was cut there;
    analysis.relaxation_steps) and wall_s (s). A StickslipError or ValueError, e.g. an
    unstable run, is returned as ``error`` (one line) instead of raised."""
    # here, not above: stickslip.calibrate imports this module
    from stickslip.analysis import relaxation_steps, run_events
    from stickslip.calibrate.objective import run_record
    from stickslip.calibrate.spec import counted_time

    start = time.perf_counter()
    try:
        with _exclusive(Path(path)):
            summary = run_point(cfg, path, detection)
        record = run_record(run_events(path, detection), counted_time(cfg))
        record |= {"regime": summary["regime"], "run_status": summary["status"], "error": "",
                   "relax_steps": relaxation_steps(path)}  # fmt: skip
    except (StickslipError, ValueError) as exc:
        record = {"error": f"{type(exc).__name__}: {exc}".replace("\n", " ")}
    return record | {"seed": cfg.seed, "run": Path(path).name,
                     "wall_s": time.perf_counter() - start}  # fmt: skip


@contextlib.contextmanager
def _exclusive(path: Path):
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
        rows = _gather(client, futures, progress, "sweep")
    summary = pd.DataFrame([p | r for p, r in zip(points, rows, strict=True)])
    summary.to_csv(out / f"{name}-summary.csv", index=False)
    keys = list(points[0])
    if len(keys) == 2:
        plot_regime_map(summary, keys, out / f"{name}-regimes.png")
    return summary


def plot_regime_map(summary: pd.DataFrame, keys: list[str], path) -> Path:
    """A grid of the sweep's points (``keys[0]`` across, ``keys[1]`` up), each cell
    coloured by regime and labelled with its slip count; saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys = (list(dict.fromkeys(summary[k])) for k in keys)
    colours = {"stick-slip": "tab:red", "steady sliding": "tab:blue", "creep/stick": "0.75"}
    fig, ax = plt.subplots(figsize=(1.2 * len(xs) + 2.5, 1.0 * len(ys) + 1.8))
    for row in summary.itertuples(index=False):
        values = row._asdict()
        x, y = xs.index(values[keys[0]]), ys.index(values[keys[1]])
        ax.add_patch(plt.Rectangle((x - 0.45, y - 0.45), 0.9, 0.9,
                                   color=colours[values["regime"]]))  # fmt: skip
        ax.text(x, y, f"{values['slips']}", ha="center", va="center")
    ax.set(xlim=(-0.5, len(xs) - 0.5), ylim=(-0.5, len(ys) - 0.5), xlabel=keys[0],
           ylabel=keys[1], xticks=range(len(xs)), yticks=range(len(ys)))  # fmt: skip
    ax.set_xticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in xs])
    ax.set_yticklabels([f"{v:g}" if isinstance(v, float) else str(v) for v in ys])
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    ax.legend(handles, list(colours), loc="upper left", bbox_to_anchor=(1.02, 1), frameon=False)
    ax.set_title("regime (number: slips)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
