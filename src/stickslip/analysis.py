"""Measures before every slip of a run, by exact replay of the windows that matter.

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

from stickslip.events import SlipDetection, SlipEvents, wall_slips
from stickslip.measures.pipeline import COLUMNS, MeasureAccumulator, warm_up
from stickslip.replay import frame_source
from stickslip.store import open_run

WALL_COLUMNS = {"time": "time", "wall_x": "x", "wall_y": "y", "wall_vx": "vx",
                "wall_ax": "ax", "spring_force": "spring_force"}  # fmt: skip


def run_events(path, params: SlipDetection | None = None) -> SlipEvents:
    """Slip events of a run, detected from its wall series (Sec. 3.1)."""
    with open_run(path) as run:
        return wall_slips(run.wall, params)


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


def measure_windows(path, onsets, window: int = 100, *, progress: bool = False,
                    triangles: bool = True) -> pd.DataFrame:  # fmt: skip
    """Measure table of a run (a row per sample): wall columns everywhere, every network
    measure in the `window` samples before each onset and at the onset (NaN elsewhere)."""
    table = wall_table(path)
    frames = frame_source(path)
    with open_run(path) as run:
        cell = run.cell
    spans = windows(onsets, window, len(table))
    if progress and spans:
        warm_up()  # compile the measures first: the bar's rate is then the real one
    bar = tqdm(total=sum(b - a for a, b in spans), desc="  measures", unit="frame",
               disable=not progress, mininterval=1.0)  # fmt: skip
    for a, b in spans:
        acc = MeasureAccumulator(cell, triangles=triangles, source=path, first=a)
        for frame in frames(a, b):
            acc.add(frame)
            bar.update(1)
        rows = acc.table()
        last = b - 1 if b < len(table) else b  # the extra sample's pair measures are unknown
        table.iloc[a:last] = rows.iloc[: last - a].to_numpy()
    bar.close()
    return table
