"""Superposed-epoch statistics before slips (Sec. 4.2): every measure averaged over the
events at each Delta t, with standard errors.

Time is in units of tau_c, velocities in d / tau_c, forces in m d / tau_c^2. Sample
indices are positions in the series (0-based). The exact definitions and the choices made
where the paper is not explicit are listed in docs/events.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.slips import NO_PREVIOUS, SlipEvents


@dataclass(frozen=True)
class EpochStats:
    """Measures averaged over slip events at fixed Delta t = t - t_onset (tau_c).

    frame: index delta_t (from -window*dt to 0), columns <measure>_mean, <measure>_sem
        (sem = std(ddof=1) / sqrt(n) over events with a finite value; NaN if n < 2).
    counts: same index, one column per measure: the n behind each mean.
    values: per-event windows, shape (n_used, window + 1, n_measures).
    onsets: onsets of the events used; excluded: onset and reason of the others.
    realization: for statistics pooled over realizations (`pool_epochs`), the
        realization of each event used (excluded then has a `realization` column too);
        None for one run.
    """

    frame: pd.DataFrame
    counts: pd.DataFrame
    values: np.ndarray
    measures: tuple[str, ...]
    dt: float
    onsets: np.ndarray
    excluded: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame({"onset": [], "reason": []})
    )
    realization: np.ndarray | None = None

    @property
    def delta_t(self) -> np.ndarray:
        return self.frame.index.to_numpy()

    @property
    def n_used(self) -> int:
        return int(self.onsets.size)

    @property
    def n_excluded(self) -> int:
        return len(self.excluded)

    @property
    def reasons(self) -> dict[str, int]:
        """Number of excluded events per reason ('series_start', 'previous_slip')."""
        return {str(k): int(c) for k, c in self.excluded["reason"].value_counts().items()}

    def mean(self, measure: str) -> pd.Series:
        return self.frame[f"{measure}_mean"]

    def sem(self, measure: str) -> pd.Series:
        return self.frame[f"{measure}_sem"]

    def to_csv(self, path: str | Path) -> None:
        """Write the tidy frame (delta_t, <measure>_mean, <measure>_sem) as CSV."""
        self.frame.to_csv(path, index_label="delta_t")


def epoch_average(
    table: pd.DataFrame,
    onsets,
    *,
    window: int = 100,
    columns=None,
    exclude_overlap: bool = True,
    previous_ends=None,
    dt: float | None = None,
) -> EpochStats:
    """Superposed-epoch mean and standard error of per-sample measures before slips.

    table: one row per sample (row position = sample index), measures as columns.
    onsets: onset row positions, in time order, or a SlipEvents (which also supplies
        previous_ends). window: samples before the onset; the onset sample is included.
    columns: measures to average; default all numeric columns except 'time'.
    previous_ends: per event, the end index of the previous slip (-1: none). Without
        them, a window is taken to overlap the previous slip if it reaches back to the
        previous onset or earlier.
    exclude_overlap: drop events whose window starts before row 0 or before the previous
        slip's end; if False, all events are used and rows before 0 count as missing.
    dt: sample spacing (tau_c); default from the uniformly spaced 'time' column.
    """
    if isinstance(onsets, SlipEvents):
        if previous_ends is None:
            previous_ends = onsets.previous_ends()
        onsets = onsets.onsets
    onsets = np.asarray(onsets, dtype=np.int64).reshape(-1)
    if int(window) != window or window < 0:
        raise ValueError(f"window must be a non-negative integer, got {window}")
    if onsets.size and (onsets.min() < 0 or onsets.max() >= len(table)):
        raise ValueError("onsets must be row positions inside the table")
    step = _sample_spacing(table, dt)
    measures = _measure_columns(table, columns)
    reason = _exclusion_reasons(onsets, window, previous_ends)
    use = reason == "" if exclude_overlap else np.ones(onsets.size, dtype=bool)
    data = table[list(measures)].to_numpy(dtype=float)
    values = _windows(data, onsets[use], window)
    delta_t = np.round(np.arange(-window, 1) * step, 12)
    excluded = pd.DataFrame({"onset": onsets[~use], "reason": reason[~use]})
    return _stats(values, measures, delta_t, step, onsets[use], excluded)


def epoch_derivative(stats: EpochStats) -> EpochStats:
    """Time derivative of the event-averaged curves (Fig. 8).

    Each event's window is differentiated with np.gradient (spacing dt: central
    differences inside, one-sided at both ends), then averaged as in epoch_average. The
    mean therefore equals np.gradient of the mean curve, and the sem is the standard
    error of the per-event derivatives.
    """
    if stats.values.shape[1] < 2:
        raise ValueError("the derivative needs a window of at least one sample")
    grads = np.gradient(stats.values, stats.dt, axis=1) if stats.n_used else stats.values
    return _stats(grads, stats.measures, stats.delta_t, stats.dt, stats.onsets, stats.excluded)


def pool_epochs(parts) -> EpochStats:
    """Statistics over the events of several realizations, as if they were one set.

    parts: (realization, EpochStats) pairs, each computed from one realization's own
    table with the same window, dt and measures. The per-event windows are concatenated
    in the given order and the mean, sem and counts recomputed over all of them; the
    onsets stay each realization's own sample indices, labelled by `realization`.
    """
    parts = list(parts)
    if not parts:
        raise ValueError("pool_epochs needs at least one realization")
    first = parts[0][1]
    for label, st in parts:
        if st.measures != first.measures or not np.array_equal(st.delta_t, first.delta_t):
            raise ValueError(f"realization {label}: other measures or Delta t than the first")
    values = np.concatenate([st.values for _, st in parts], axis=0)
    labels = np.concatenate([np.full(st.n_used, label, dtype=np.int64) for label, st in parts])
    excluded = pd.concat([st.excluded.assign(realization=label) for label, st in parts],
                         ignore_index=True)  # fmt: skip
    onsets = np.concatenate([st.onsets for _, st in parts]).astype(np.int64)
    pooled = _stats(values, first.measures, first.delta_t, first.dt, onsets, excluded)
    return dataclasses.replace(pooled, realization=labels)


def _sample_spacing(table: pd.DataFrame, dt: float | None) -> float:
    if dt is not None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        return float(dt)
    if "time" not in table.columns:
        raise ValueError("table has no 'time' column: give dt")
    steps = np.diff(table["time"].to_numpy(dtype=float))
    if steps.size == 0 or not np.allclose(steps, steps[0], rtol=1e-6, atol=0):
        raise ValueError("table 'time' is not uniformly spaced: give dt")
    return float(steps[0])


def _measure_columns(table: pd.DataFrame, columns) -> tuple[str, ...]:
    if columns is None:
        numeric = table.select_dtypes(include=["number", "bool"]).columns
        return tuple(str(c) for c in numeric if c != "time")
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"columns not in table: {missing}")
    return tuple(columns)


def _exclusion_reasons(onsets: np.ndarray, window: int, previous_ends) -> np.ndarray:
    """'' for usable events, else 'series_start' or 'previous_slip' (checked in that order)."""
    start = onsets - window
    if previous_ends is None:
        bound = np.concatenate([[NO_PREVIOUS], onsets[:-1] + 1])[: onsets.size]
    else:
        bound = np.asarray(previous_ends, dtype=np.int64).reshape(-1)
        if bound.size != onsets.size:
            raise ValueError("previous_ends must have one entry per onset")
    reason = np.full(onsets.size, "", dtype=object)
    reason[(bound >= 0) & (start < bound)] = "previous_slip"
    reason[start < 0] = "series_start"
    return reason.astype(str)


def _windows(data: np.ndarray, onsets: np.ndarray, window: int) -> np.ndarray:
    """data rows onset-window .. onset per event, NaN before row 0: (n, window+1, m)."""
    idx = onsets[:, None] + np.arange(-window, 1)[None, :]
    out = data[np.maximum(idx, 0)]
    out[idx < 0] = np.nan
    return out


def nan_mean_sem(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NaN-aware mean, sem (ddof=1: std / sqrt(n); NaN for n < 2) and count over axis 0."""
    ok = np.isfinite(values)
    n = ok.sum(axis=0)
    filled = np.where(ok, values, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = filled.sum(axis=0) / n
        dev = np.where(ok, values - mean, 0.0)
        var = (dev**2).sum(axis=0) / (n - 1)
        sem = np.sqrt(var / n)
    sem = np.where(n >= 2, sem, np.nan)
    mean = np.where(n >= 1, mean, np.nan)
    return mean, sem, n


def _stats(
    values: np.ndarray,
    measures: tuple[str, ...],
    delta_t: np.ndarray,
    dt: float,
    onsets: np.ndarray,
    excluded: pd.DataFrame,
) -> EpochStats:
    mean, sem, n = nan_mean_sem(values)
    index = pd.Index(delta_t, name="delta_t")
    cols = {}
    for j, m in enumerate(measures):
        cols[f"{m}_mean"] = mean[:, j]
        cols[f"{m}_sem"] = sem[:, j]
    return EpochStats(
        frame=pd.DataFrame(cols, index=index),
        counts=pd.DataFrame(n, index=index, columns=list(measures)),
        values=values,
        measures=measures,
        dt=dt,
        onsets=onsets,
        excluded=excluded.reset_index(drop=True),
    )


