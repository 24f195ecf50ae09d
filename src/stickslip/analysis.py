"""Measures before every slip of a run, by exact replay of the windows that matter, and
their superposed-epoch statistics (means over events, the ranking of the measures).

A run stores its wall series at every sample but (for long runs) few frames. The
superposed-epoch analysis of the paper needs every measure at every sample of the
`window` samples before each slip onset; `measure_windows` recomputes exactly those
frames from the run's snapshots (see stickslip.replay) and measures them, so the cost
grows with the number of slips, not with the length of the run. A run that stored every
sample's frame and cannot be replayed (made by another engine, such as a LAMMPS run, or
imported) is measured from its stored frames.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from tqdm import tqdm

from stickslip.events import (
    SlipDetection,
    SlipEvents,
    epoch_average,
    rise_summary,
    wall_slips,
)
from stickslip.measures import registry
from stickslip.measures.pipeline import COLUMNS, MeasureAccumulator, measure_table, warm_up
from stickslip.replay import frame_source
from stickslip.store import open_run

WINDOW = 20.0  # tau_c before each onset (Sec. 4.2: Delta t = -20 .. 0)
MIN_EVENTS = 2  # events needed for means with standard errors
WALL_COLUMNS = {"time": "time", "wall_x": "x", "wall_y": "y", "wall_vx": "vx",
                "wall_ax": "ax", "spring_force": "spring_force"}  # fmt: skip


def run_events(path, params: SlipDetection | None = None) -> SlipEvents:
    """Slip events of a run, detected from its wall series (Sec. 3.1)."""
    with open_run(path) as run:
        return wall_slips(run.wall, params)


def relaxation_steps(path) -> int | None:
    """Steps the run's relaxation took (relax_max_steps when it was cut there), from its
    phases table; None before the relaxation has ended."""
    with open_run(path) as run:
        relax = [p for p in run.phases if p["name"] == "relax"]
    return int(relax[0]["last_step"] - relax[0]["first_step"]) if relax else None


def wall_table(path) -> pd.DataFrame:
    """A table with every measure column, the wall ones filled at every sample."""
    with open_run(path) as run:
        n = run.n_samples
        table = pd.DataFrame(np.full((n, len(COLUMNS)), np.nan), columns=list(COLUMNS))
        for column, name in WALL_COLUMNS.items():
            table[column] = run.wall[name]
    return table


def windows(onsets, window: int, n_samples: int) -> list[tuple[int, int]]:
    """Merged sample ranges [a, b) covering onset - window .. onset + 1 of each onset
    (the extra sample completes the pair measures at the onset)."""
    spans = sorted((max(0, int(o) - window), min(n_samples, int(o) + 2)) for o in onsets)
    merged: list[list[int]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def run_measures(path, *, workers: int = 1, scheduler: str | None = None,
                 progress: bool = False) -> pd.DataFrame:  # fmt: skip
    """The measure table of a run's stored frames (a row per frame): serially, or as Dask
    tasks on `workers` local processes or an existing `scheduler`, with the same result.
    (For the windows before slips of a long run, see `measure_windows`.)"""
    if workers > 1 or scheduler:
        from stickslip.distributed import measure_table_dask

        return measure_table_dask(path, workers=workers, scheduler=scheduler, progress=progress)
    with open_run(path) as run:
        return measure_table(run.cell, run.frames(), progress=progress, source=path)


def measure_windows(path, onsets, window: int = 100, *, progress: bool = False,
                    triangles: bool = True, aside: bool = False) -> pd.DataFrame:  # fmt: skip
    """Measure table of a run (a row per sample): wall columns everywhere, every network
    measure in the `window` samples before each onset and at the onset (NaN elsewhere).
    aside: measure the later half of the windows in a second process (a spare core)."""
    table = wall_table(path)
    spans = windows(onsets, window, len(table))
    mine, theirs = _halves(spans) if aside else (spans, [])
    bar = tqdm(total=sum(b - a for a, b in spans), desc="  measures", unit="frame",
               disable=not progress, mininterval=1.0)  # fmt: skip
    helper = None
    if theirs:
        from stickslip.aside import Aside

        helper = Aside(on_progress=bar.update)
        helper.submit("stickslip.analysis:measure_spans", str(path), theirs, triangles,
                      progress=True)  # fmt: skip
    try:
        if progress and spans:
            warm_up()  # compile the measures first: the bar's rate is then the real one
            bar.reset()

        def done(n=1):
            bar.update(n)
            if helper is not None:
                helper.poll()

        parts = measure_spans(path, mine, triangles, done)
        if helper is not None:
            parts += helper.result()
        bar.close()
    finally:
        if helper is not None:
            helper.stop()
    for a, values in parts:
        last = a + len(values) - 1 if a + len(values) < len(table) else a + len(values)
        table.iloc[a:last] = values[: last - a]  # the extra sample's pair measures: unknown
    return table


def measure_spans(path, spans, triangles: bool = True, done=None) -> list:
    """[(a, values)] for each span (a, b) of samples: the measure rows of samples a..b-1
    (`MeasureAccumulator`, table columns), frames replayed or stored. done(1): per frame."""
    frames = frame_source(path)
    with open_run(path) as run:
        cell = run.cell
    parts = []
    for a, b in spans:
        acc = MeasureAccumulator(cell, triangles=triangles, source=path, first=a)
        for frame in frames(a, b):
            acc.add(frame)
            if done is not None:
                done(1)
        parts.append((a, acc.table().to_numpy()))
    return parts


def _halves(spans):
    """The spans split in two runs of consecutive spans with about as many samples each."""
    if len(spans) < 2:
        return spans, []
    sizes = np.cumsum([b - a for a, b in spans])
    cut = min(int(np.searchsorted(sizes, sizes[-1] / 2)) + 1, len(spans) - 1)
    return spans[:cut], spans[cut:]


# ----------------------------------------------------------------------------- statistics


def run_stats(table: pd.DataFrame, events: SlipEvents, wall_time):
    """Superposed-epoch statistics of a run's measure table (`with_derived` applied)."""
    onsets, previous = table_rows(events, wall_time, table["time"].to_numpy())
    return event_stats(table, onsets, previous)


def with_derived(table: pd.DataFrame) -> pd.DataFrame:
    """The table plus the moduli of the shear stresses plotted in the appendix."""
    table = table.reset_index(drop=True)
    extra = {name: table[c].abs() for name, c in registry.MODULI.items() if c in table.columns}
    return table.assign(**extra)


def table_rows(events: SlipEvents, wall_time, table_time) -> tuple[np.ndarray, np.ndarray]:
    """Onsets and previous-slip ends of the events as table rows: the first row at or after
    the sample's time (the same index when every sample is a frame); -1 stays -1, an end
    past the wall series maps past the table."""

    def rows(idx):
        idx = np.asarray(idx, dtype=np.int64)
        inside = (idx >= 0) & (idx < len(wall_time))
        t = np.asarray(wall_time)[np.clip(idx, 0, len(wall_time) - 1)]
        r = np.clip(np.searchsorted(table_time, t - 1e-9), 0, max(len(table_time) - 1, 0))
        return np.where(inside, r, np.where(idx < 0, idx, len(table_time)))

    return rows(events.onsets), rows(events.previous_ends())


def event_stats(table: pd.DataFrame, onsets, previous):
    """Superposed-epoch statistics over the WINDOW before each onset, all measures."""
    times = table["time"].to_numpy()
    dt = float(np.median(np.diff(times))) if len(times) > 1 else 0.2
    window = max(4, int(round(WINDOW / dt)))
    return epoch_average(table, onsets, window=window, previous_ends=previous, dt=dt)


def ranking(stats) -> pd.DataFrame:
    """rise_summary of the paper's measures, group added, ranked by |log ratio|."""
    measures = [m.name for m in registry.precursors() if m.name in stats.measures]
    columns = [
        "rank",
        "group",
        "early_mean",
        "late_mean",
        "ratio",
        "ratio_sem",
        "shape",
        "nonlinearity",
        "curvature_z",
        "slope",
        "curvature",
        "curvature_sem",
    ]
    if stats.n_used < MIN_EVENTS or not measures:
        return pd.DataFrame(columns=columns, index=pd.Index([], name="measure"))
    rise = rise_summary(stats).loc[measures]
    ratio = rise["ratio"].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.abs(np.log(np.abs(ratio)))
    rise = rise.assign(group=[registry.group_of(m) for m in measures], _score=score)
    rise = rise.sort_values("_score", ascending=False, na_position="last")
    rise["rank"] = np.arange(1, len(rise) + 1)
    return rise[columns]
