"""Dask execution: a local cluster or an existing scheduler, tasks gathered with progress,
and a run's measure table as tasks (usage: docs/interop.md).

`measure_table_dask` splits a run's stored frames into chunks of consecutive frames, one
task per chunk; each task opens the run file itself (workers must see the same path)
and measures its frames plus the first frame of the next chunk, for the pair measures of
its last row. The table equals `measure_table` over the whole run, bit for bit. Sweeps
are stickslip.orchestrate.sweep, a calibration trial's task stickslip.calibrate.trial.

Dask (``pip install "stickslip[dask]"``) is imported only when these functions run.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path

import pandas as pd

from stickslip.measures.pipeline import measure_table
from stickslip.model.errors import StickslipError
from stickslip.store import open_run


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


def gather_results(client, futures: list, progress: bool, desc: str) -> list:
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
        parts = gather_results(client, futures, progress, "measures")
    return pd.concat(parts, ignore_index=True)


# ----------------------------------------------------------------------------- sweeps


