"""What the forecast predicts: the feature sets, stick phases and horizon labels.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stickslip.analysis.slips import SlipEvents
from stickslip.measures import registry

BASELINES = ("time_since_slip", "spring_force")
LOCAL = registry.table_columns("local")
GLOBAL = registry.table_columns("global", exclude=BASELINES)  # the spring: a baseline
WALL_VELOCITY = registry.table_columns("wall")
FEATURE_SETS = {
    "local": LOCAL,
    "global": GLOBAL,
    "wall_velocity": WALL_VELOCITY,
    "all": LOCAL + GLOBAL + WALL_VELOCITY,
}
SETS = (*FEATURE_SETS, *BASELINES)
MODELS = ("logistic", "boosted")
TRAILING = (1.0, 5.0)  # tau_c: differences over these lags; mean over the longest


def slip_cycles(events: SlipEvents, time) -> pd.DataFrame:
    """One row per slip: onset_time and prev_end_time (tau_c), the end of the slip
    before it (NaN when unknown, inf when that slip never ended). `time`: wall times."""
    time = np.asarray(time, dtype=float)
    prev = events.previous_ends()
    end = np.where(prev < 0, np.nan, time[np.clip(prev, 0, time.size - 1)])
    end = np.where(prev >= events.n_samples, np.inf, end)
    return pd.DataFrame({"onset_time": events.table["onset_time"].to_numpy(float),
                         "prev_end_time": end})  # fmt: skip


def stick_labels(table: pd.DataFrame, cycles: pd.DataFrame, delay: float = 0.0) -> pd.DataFrame:
    """The measured rows in stick phases, with what the labels need.

    A row at time t (known at t + delay, tau_c) is in the stick phase of slip k when
    prev_end_time[k] <= t and onset k is the first onset after t + delay. Columns: row
    (position in `table`), time (t + delay), cycle (k), since_slip (t + delay -
    prev_end_time), to_onset (onset_time - t - delay), all in tau_c.
    """
    t = table["time"].to_numpy(float)
    known = t + delay
    onset = cycles["onset_time"].to_numpy(float)
    k = np.searchsorted(onset, known, side="right")
    kk = np.minimum(k, max(onset.size - 1, 0))
    prev_end = np.append(cycles["prev_end_time"].to_numpy(float), np.nan)[kk]
    stick = (k < onset.size) & np.isfinite(prev_end) & (prev_end <= t)
    rows = np.flatnonzero(stick)
    return pd.DataFrame({
        "row": rows, "time": known[rows], "cycle": k[rows],
        "since_slip": known[rows] - prev_end[rows],
        "to_onset": onset[kk[rows]] - known[rows],
    })  # fmt: skip


def horizon_labels(labels: pd.DataFrame, horizon: float) -> np.ndarray:
    """1 where a slip starts within the next `horizon` tau_c, else 0."""
    return (labels["to_onset"].to_numpy() <= horizon).astype(int)


