"""The forecast's strided measure rows of a run: recorded in production, or measured by replay.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

import tomllib

import pandas as pd
from tqdm import tqdm

from stickslip.analysis.runs import windows
from stickslip.measures import strided
from stickslip.measures.pipeline import measured
from stickslip.model.config import from_dict
from stickslip.simulate.replay import frame_source
from stickslip.store import open_run


def strided_measures(run_path, stride: int, *, progress: bool = False) -> pd.DataFrame:
    """Every measure (COLUMNS) at production samples 0, stride, 2 stride, ...

    Row s is measured from frames s and s+1 (pair measures complete); the `sample`
    column holds s. Samples whose s+1 is past the run's end are left out. The rows the
    run measured during production (stickslip.measures.strided) are read when they
    match; otherwise the frames are replayed (the replay checks every frame against the
    stored wall) and measured here, with the same result bit for bit.
    """
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be a positive integer, got {stride}")
    with open_run(run_path) as run:
        cell, n = run.cell, run.n_samples
        config = from_dict(tomllib.loads(run.config_toml), source=str(run_path)).to_dict()
    recorded = strided.recorded_rows(run_path, int(stride), config, n)
    if recorded is not None:
        return recorded
    samples = strided.expected_samples(int(stride), n)
    wanted = set(samples.tolist())
    frames = frame_source(run_path)
    bar = tqdm(total=samples.size, desc="  forecast measures", unit="sample",
               disable=not progress, mininterval=1.0)  # fmt: skip
    found, rows = [], []
    for a, b in windows(samples, 0, n):
        for sample, row in _span_rows(cell, frames(a, b), a, wanted):
            found.append(sample)
            rows.append(row)
            bar.update(1)
    bar.close()
    return strided.as_table(found, rows)


def _span_rows(cell, frames, first: int, wanted: set):
    """(sample, row) for each wanted sample whose next frame is in `frames`."""
    prev = None
    for sample, frame in enumerate(frames, start=first):
        cur = measured(cell, frame)
        if prev is not None and sample - 1 in wanted:
            yield sample - 1, strided.pair_row(cell, prev, cur)
        prev = cur


