"""The forecast's features: each measure over a short trailing window.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stickslip.forecast.labels import FEATURE_SETS, TRAILING


def row_spacing(table: pd.DataFrame) -> float:
    """Median time between measured rows (tau_c)."""
    steps = np.diff(table["time"].to_numpy(float))
    if steps.size == 0 or not np.median(steps) > 0:
        raise ValueError("the measure table needs at least two rows in time order")
    return float(np.median(steps))


def lag_rows(spacing: float, lags=TRAILING) -> tuple[int, ...]:
    """Each lag (tau_c) in rows of the table: the nearest whole number, at least 1."""
    return tuple(max(1, round(lag / spacing)) for lag in lags)


def trailing_features(table: pd.DataFrame, columns, lags: tuple[int, ...]) -> pd.DataFrame:
    """Per measure: the value, its differences over each lag (rows) and its mean over the
    longest lag plus the current row. Uses only the row and earlier ones."""
    out = {}
    for c in columns:
        x = table[c].replace([np.inf, -np.inf], np.nan)
        out[c] = x
        for lag in lags:
            out[f"{c}_d{lag}"] = x - x.shift(lag)
        out[f"{c}_m{max(lags)}"] = x.rolling(max(lags) + 1, min_periods=1).mean()
    return pd.DataFrame(out, index=table.index)


def feature_matrices(table: pd.DataFrame, labels: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The feature matrix (one row per stick row of `labels`) of every set in SETS."""
    lags = lag_rows(row_spacing(table))
    measures = sorted({c for cols in FEATURE_SETS.values() for c in cols} | {"spring_force"})
    feats = trailing_features(table, measures, lags).iloc[labels["row"].to_numpy()]
    feats = feats.reset_index(drop=True)
    out = {name: feats[_derived(feats, cols)] for name, cols in FEATURE_SETS.items()}
    out["spring_force"] = feats[_derived(feats, ("spring_force",))]
    out["time_since_slip"] = labels[["since_slip"]].reset_index(drop=True)
    return out


def _derived(feats: pd.DataFrame, measures) -> list[str]:
    return [f for f in feats.columns if measure_of(f) in measures]


def measure_of(feature: str) -> str:
    head, _, tail = feature.rpartition("_")
    return head if head and tail[:1] in "dm" and tail[1:].isdigit() else feature


