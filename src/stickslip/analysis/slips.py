"""Slip detection on the top wall's velocity (paper Sec. 3.1): rough and fine thresholds,
onsets, ends and the events table.

Time is in units of tau_c, velocities in d / tau_c, forces in m d / tau_c^2. Sample
indices are positions in the series (0-based). The exact definitions and the choices made
where the paper is not explicit are listed in docs/events.md.
"""

from __future__ import annotations

from dataclasses import dataclass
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


STICKING_SPEED = 0.5  # of v_s: a stick sample below it counts as the wall at rest


def sticking_fraction(vx, events: SlipEvents, v_s: float) -> float:
    """Fraction of the stick samples (outside every slip, onset to end) at which the top
    wall's v_x is below STICKING_SPEED v_s: near 1 for a wall that "remains almost at
    rest" between slips (the paper), near 0 for one that creeps at about v_s. NaN
    without stick samples."""
    vx = np.asarray(vx, dtype=float)
    stick = np.ones(vx.size, dtype=bool)
    for onset, end in zip(events.onsets, events.ends, strict=True):
        stick[onset : vx.size if end < 0 else end] = False
    return float(np.mean(vx[stick] < STICKING_SPEED * v_s)) if stick.any() else float("nan")
