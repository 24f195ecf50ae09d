"""Slip detection (paper Sec. 3.1) and superposed-epoch statistics before slips (Sec. 4.2).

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

EVENT_COLUMNS = (
    "onset",
    "onset_time",
    "rough_onset",
    "end",
    "end_time",
    "ended",
    "onset_clipped",
    "duration",
    "force_drop",
    "x_advance",
    "y_jump",
    "y_excursion",
    "peak_vx",
    "interval",
)
NO_PREVIOUS = -1  # previous_ends entry: no earlier slip known


# ---------------------------------------------------------------------------------------
# Slip detection
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SlipDetection:
    """Parameters of the two-part (rough, fine) slip detection of Sec. 3.1.

    v_rough: rough threshold v*_f on the wall's v_x (d / tau_c).
    min_separation: an upward crossing is a new event only if it comes more than this
        long (tau_c) after the rough onset of the previous accepted event.
    end_window: number of preceding samples whose mean v_x must be below v_rough at the
        slip end.
    v_fine: fine threshold v_f; None computes mean + std (ddof=0) of v_x over all samples
        with v_x < v_rough.
    """

    v_rough: float = 2e-3
    min_separation: float = 30.0
    end_window: int = 50
    v_fine: float | None = None

    def __post_init__(self) -> None:
        if not self.v_rough > 0:
            raise ValueError(f"v_rough must be > 0, got {self.v_rough}")
        if not self.min_separation >= 0:
            raise ValueError(f"min_separation must be >= 0, got {self.min_separation}")
        if int(self.end_window) != self.end_window or self.end_window < 1:
            raise ValueError(f"end_window must be a positive integer, got {self.end_window}")
        if self.v_fine is not None and not self.v_fine <= self.v_rough:
            raise ValueError(f"v_fine ({self.v_fine}) must be <= v_rough ({self.v_rough})")


@dataclass(frozen=True)
class SlipEvents:
    """Detected slips: one table row per event, in time order (columns: EVENT_COLUMNS).

    leading_slip_end: None if the series does not start in a slip (v_x[0] < v_rough);
        otherwise the end index of that unnumbered leading slip, -1 if it never ends.
    n_suppressed: upward crossings of v_rough not counted as events (too close to the
        previous event's rough onset).
    """

    table: pd.DataFrame
    v_fine: float
    params: SlipDetection
    n_samples: int
    leading_slip_end: int | None = None
    n_suppressed: int = 0

    def __len__(self) -> int:
        return len(self.table)

    @property
    def onsets(self) -> np.ndarray:
        return self.table["onset"].to_numpy(np.int64)

    @property
    def ends(self) -> np.ndarray:
        return self.table["end"].to_numpy(np.int64)

    def previous_ends(self) -> np.ndarray:
        """For each event, the end index of the slip before it, as epoch_average expects.

        NO_PREVIOUS (-1) when there is none; n_samples when that slip never ended.
        """
        ends = np.where(self.ends < 0, self.n_samples, self.ends)
        if self.leading_slip_end is None:
            first = NO_PREVIOUS
        else:
            first = self.n_samples if self.leading_slip_end < 0 else self.leading_slip_end
        return np.concatenate([[first], ends[:-1]]).astype(np.int64)[: len(self)]

    def to_csv(self, path: str | Path) -> None:
        self.table.to_csv(path, index_label="event")


def fine_threshold(vx: np.ndarray, v_rough: float) -> float:
    """v_f = mean + std (ddof=0) of v_x over the samples with v_x < v_rough (NaN if none)."""
    quiet = np.asarray(vx, dtype=float)
    quiet = quiet[quiet < v_rough]
    if quiet.size == 0:
        return float("nan")
    return float(quiet.mean() + quiet.std())


def detect_slips(
    time,
    vx,
    *,
    x=None,
    y=None,
    spring_force=None,
    params: SlipDetection = SlipDetection(),  # noqa: B008 (frozen, immutable)
) -> SlipEvents:
    """Detect slip events in the top wall's v_x series (Sec. 3.1).

    time: strictly increasing sample times (tau_c); vx: wall velocity in x; x, y,
    spring_force: optional wall position and spring force for the table's advance, jump
    and drop columns (NaN when not given). All arrays 1-D of equal length without NaN.
    """
    t = _series("time", time)
    n = t.size
    v = _series("vx", vx, n)
    if n > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("time must be strictly increasing")
    extra = {k: _series(k, a, n) for k, a in (("x", x), ("y", y), ("spring_force", spring_force))}

    v_fine = params.v_fine if params.v_fine is not None else fine_threshold(v, params.v_rough)
    if v_fine > params.v_rough:
        raise ValueError(f"computed v_fine ({v_fine}) exceeds v_rough ({params.v_rough})")
    quiet = _end_condition(v, params.v_rough, params.end_window)

    leading = n > 0 and v[0] >= params.v_rough
    crossings = np.flatnonzero((v[1:] >= params.v_rough) & (v[:-1] < params.v_rough)) + 1
    rough = _separate(t, crossings, params.min_separation, t[0] if leading else None)
    ends = _next_true(quiet, rough)
    leading_end = int(_next_true(quiet, np.array([0]))[0]) if leading else None

    lower = _fine_lower_bounds(rough, ends, leading, leading_end)
    onsets, clipped = _fine_onsets(v, v_fine, rough, lower)
    table = _event_table(t, v, extra, onsets, rough, ends, clipped)
    return SlipEvents(
        table=table,
        v_fine=float(v_fine),
        params=params,
        n_samples=n,
        leading_slip_end=leading_end,
        n_suppressed=int(crossings.size - rough.size),
    )


def wall_slips(wall, params: SlipDetection | None = None) -> SlipEvents:
    """`detect_slips` on a run's wall series (a mapping with time, vx, x, y and
    spring_force, such as `RunReader.wall`); x, y or spring_force NaN at every sample
    (not recorded: an imported run) count as not given."""

    def given(name):
        values = np.asarray(wall[name], dtype=float)
        return None if values.size and np.isnan(values).all() else values

    return detect_slips(wall["time"], wall["vx"], x=given("x"), y=given("y"),
                        spring_force=given("spring_force"),
                        params=params or SlipDetection())  # fmt: skip


def _series(name: str, values, n: int | None = None) -> np.ndarray | None:
    """A 1-D float64 copy of `values`; ValueError naming `name` on NaN or wrong length."""
    if values is None:
        if n is None:
            raise ValueError(f"{name} is required")
        return None
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{name} has {arr.size} samples, time has {n}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} contains NaN or inf (first at sample {bad})")
    return arr


def _end_condition(v: np.ndarray, v_rough: float, window: int) -> np.ndarray:
    """True at k where v[k] < v_rough and mean(v[max(0, k-window) : k]) < v_rough.

    The mean runs over the `window` samples before k (fewer near the series start); k=0
    has none and is never True.
    """
    csum = np.concatenate([[0.0], np.cumsum(v)])
    k = np.arange(v.size)
    start = np.maximum(k - window, 0)
    count = k - start
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_before = (csum[k] - csum[start]) / count
    return (v < v_rough) & (count > 0) & (mean_before < v_rough)


def _next_true(mask: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """For each i in idx, the first k > i with mask[k]; -1 where there is none."""
    true_at = np.flatnonzero(mask)
    if true_at.size == 0:
        return np.full(len(idx), -1, np.int64)
    pos = np.searchsorted(true_at, idx, side="right")
    found = pos < true_at.size
    return np.where(found, true_at[np.minimum(pos, true_at.size - 1)], -1).astype(np.int64)


def _separate(
    t: np.ndarray, crossings: np.ndarray, min_sep: float, t_leading: float | None
) -> np.ndarray:
    """Greedy onset-to-onset selection: keep a crossing if it is more than min_sep after
    the last kept one (or after the series start when the series starts in a slip).

    Time differences within 1e-9 of min_sep count as equal, i.e. not "more than".
    """
    tc = t[crossings]
    tol = 1e-9 * max(1.0, min_sep)
    keep = []
    i = 0 if t_leading is None else int(np.searchsorted(tc, t_leading + min_sep + tol, "right"))
    while i < tc.size:
        keep.append(i)
        i = int(np.searchsorted(tc, tc[i] + min_sep + tol, side="right"))
    return crossings[np.array(keep, dtype=np.int64)]


def _fine_lower_bounds(
    rough: np.ndarray, ends: np.ndarray, leading: bool, leading_end: int | None
) -> np.ndarray:
    """Earliest index the fine onset of each event may take.

    The end of the previous slip if it ended before this rough onset, otherwise one past
    the previous rough onset (index 0 stands for the leading slip's unknown onset).
    """
    if rough.size == 0:
        return rough.copy()
    prev_rough = np.concatenate([[0], rough[:-1]])
    prev_end = np.concatenate([[leading_end if leading else -1], ends[:-1]])
    prev_end_ok = (prev_end >= 0) & (prev_end <= rough)
    lower = np.where(prev_end_ok, prev_end, prev_rough + 1)
    if not leading:
        lower[0] = 0
    return lower


def _fine_onsets(
    v: np.ndarray, v_fine: float, rough: np.ndarray, lower: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move each rough onset r back while v_x >= v_fine.

    onset = (last k < r with v[k] < v_fine) + 1, but not below `lower`; clipped is True
    when no such k stops the search first (it reached `lower` or the series start).
    """
    below = np.flatnonzero(v < v_fine)
    pos = np.searchsorted(below, rough, side="left") - 1
    last_below = np.where(pos >= 0, below[np.maximum(pos, 0)] if below.size else -1, -1)
    onsets = np.maximum(last_below + 1, lower)
    clipped = last_below < np.maximum(lower - 1, 0)
    return onsets.astype(np.int64), clipped


def _event_table(
    t: np.ndarray,
    v: np.ndarray,
    extra: dict[str, np.ndarray | None],
    onsets: np.ndarray,
    rough: np.ndarray,
    ends: np.ndarray,
    clipped: np.ndarray,
) -> pd.DataFrame:
    """The events table; quantities over [onset, end] are NaN for events not ended."""
    ended = ends >= 0
    nan = np.full(onsets.size, np.nan)

    def at_end(a: np.ndarray | None) -> np.ndarray:
        return nan if a is None else np.where(ended, a[np.maximum(ends, 0)], np.nan)

    def at_onset(a: np.ndarray | None) -> np.ndarray:
        return nan if a is None else a[onsets]

    peak, fmin, yexc = (nan.copy() for _ in range(3))
    x, y, f = extra["x"], extra["y"], extra["spring_force"]
    for i in np.flatnonzero(ended):
        seg = slice(onsets[i], ends[i] + 1)
        peak[i] = v[seg].max()
        if f is not None:
            fmin[i] = f[seg].min()
        if y is not None:
            dy = y[seg] - y[onsets[i]]
            yexc[i] = dy[np.argmax(np.abs(dy))]
    onset_time = t[onsets]
    return pd.DataFrame(
        {
            "onset": onsets,
            "onset_time": onset_time,
            "rough_onset": rough.astype(np.int64),
            "end": ends,
            "end_time": at_end(t),
            "ended": ended,
            "onset_clipped": clipped,
            "duration": at_end(t) - onset_time,
            "force_drop": at_onset(f) - fmin,
            "x_advance": at_end(x) - at_onset(x),
            "y_jump": at_end(y) - at_onset(y),
            "y_excursion": yexc,
            "peak_vx": peak,
            "interval": np.diff(onset_time, prepend=np.nan),
        },
        columns=list(EVENT_COLUMNS),
    )


# ---------------------------------------------------------------------------------------
# Superposed-epoch statistics
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Rise summary
# ---------------------------------------------------------------------------------------

RISE_COLUMNS = (
    "early_mean",
    "late_mean",
    "ratio",
    "ratio_sem",
    "slope",
    "curvature",
    "curvature_sem",
    "curvature_z",
    "nonlinearity",
    "shape",
)


def rise_summary(
    stats: EpochStats,
    *,
    early: float | None = None,
    late: float | None = None,
    z_min: float = 3.0,
    nonlinearity_min: float = 0.25,
) -> pd.DataFrame:
    """How much each measure changes before slips, and whether the change is linear.

    early, late: Delta t of the two compared samples (default the first sample of the
    window, -window*dt, and the last before onset, -dt); the nearest sample is used.
    ratio = mean(late) / mean(early); ratio_sem by the delta method with the covariance
    of the two means over the same events. Over early <= Delta t <= late the mean curve
    is fitted by least squares, weights 1/sem^2, with a line (slope, measure / tau_c) and
    with a + b*tau + c*tau^2 (curvature = 2c, measure / tau_c^2). The same weighted fit
    applied to each event gives curvature_sem = std / sqrt(n) of the per-event curvatures
    and curvature_z = curvature / curvature_sem. nonlinearity = c*L^2 / (rise of the
    quadratic fit over L = late - early): 0 for a line, 1 for a parabola starting flat,
    positive when the change steepens towards the onset. shape: 'accelerating' if
    nonlinearity >= nonlinearity_min and curvature_z >= z_min in the direction of the
    change, 'decelerating' for the opposite signs, else 'linear'. One row per measure.
    """
    dts = stats.delta_t
    i0 = int(np.argmin(np.abs(dts - (dts[0] if early is None else early))))
    i1 = int(np.argmin(np.abs(dts - (dts[-2] if late is None else late))))
    if i1 <= i0 + 2:
        raise ValueError("need at least four samples from early to late")
    span = slice(i0, i1 + 1)
    rows = {}
    for j, m in enumerate(stats.measures):
        mean, sem = stats.mean(m).to_numpy(), stats.sem(m).to_numpy()
        ratio, ratio_sem = _ratio_of_means(stats.values[:, i0, j], stats.values[:, i1, j])
        fit = _shape_fit(dts[span], mean[span], sem[span], stats.values[:, span, j])
        label = _shape_label(fit, z_min, nonlinearity_min)
        rows[m] = (mean[i0], mean[i1], ratio, ratio_sem, *fit, label)
    out = pd.DataFrame.from_dict(rows, orient="index", columns=list(RISE_COLUMNS))
    out.index.name = "measure"
    return out


def _ratio_of_means(early: np.ndarray, late: np.ndarray) -> tuple[float, float]:
    """mean(late)/mean(early) and its delta-method standard error over paired events."""
    ok = np.isfinite(early) & np.isfinite(late)
    a, b = early[ok], late[ok]
    if a.size == 0:
        return float("nan"), float("nan")
    ma, mb = a.mean(), b.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = mb / ma
        if a.size < 2:
            return float(ratio), float("nan")
        cov = np.cov(a, b, ddof=1) / a.size  # covariance of the two means
        rel = cov[1, 1] / mb**2 + cov[0, 0] / ma**2 - 2 * cov[0, 1] / (ma * mb)
        sem = abs(ratio) * np.sqrt(max(rel, 0.0))
    return float(ratio), float(sem)


def _shape_fit(
    tau: np.ndarray, mean: np.ndarray, sem: np.ndarray, per_event: np.ndarray
) -> tuple[float, ...]:
    """(slope, curvature, curvature_sem, curvature_z, nonlinearity) of the mean curve.

    Weights 1/sem^2 if every sem is finite and > 0, else equal weights. per_event:
    (n_events, len(tau)) values; events with a missing value are left out of the sem.
    """
    if not np.all(np.isfinite(mean)):
        return (np.nan,) * 5
    w = 1.0 / sem**2 if np.all(np.isfinite(sem) & (sem > 0)) else np.ones_like(mean)
    center = tau - tau.mean()
    line = _wls_operator(np.column_stack([center, np.ones_like(tau)]), w)
    quad = _wls_operator(np.column_stack([center**2, center, np.ones_like(tau)]), w)
    coef = quad @ mean
    events = per_event[np.all(np.isfinite(per_event), axis=1)]
    c_events = events @ quad[0]
    c_sem = c_events.std(ddof=1) / np.sqrt(c_events.size) if c_events.size >= 2 else np.nan
    rise = np.polyval(coef, center[-1]) - np.polyval(coef, center[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        z = coef[0] / c_sem
        nonlinearity = coef[0] * (tau[-1] - tau[0]) ** 2 / rise
    return (float(line[0] @ mean), 2 * coef[0], 2 * c_sem, float(z), float(nonlinearity))


def _wls_operator(design: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Matrix mapping data y to weighted least-squares coefficients (design @ coef ~ y)."""
    sw = np.sqrt(w)
    return np.linalg.pinv(design * sw[:, None]) * sw[None, :]


def _shape_label(fit: tuple[float, ...], z_min: float, nonlinearity_min: float) -> str:
    """'accelerating', 'decelerating' or 'linear' from (.., curvature_z, nonlinearity)."""
    z, nonlin = fit[3], fit[4]
    # z and nonlinearity come from the same c, so sign(nonlinearity) is the direction
    if not (np.isfinite(z) and np.isfinite(nonlin)):
        return "linear"
    if abs(nonlin) < nonlinearity_min or abs(z) < z_min:
        return "linear"
    return "accelerating" if nonlin > 0 else "decelerating"
