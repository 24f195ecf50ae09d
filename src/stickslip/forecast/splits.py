"""Training and test rows: by time within a run, or by realization.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Split:
    """Slip cycles (indices into the cycles table) for training and testing, in time order;
    `gap` cycles are left out between them. Times in tau_c."""

    train: tuple[int, ...]
    gap: tuple[int, ...]
    test: tuple[int, ...]
    train_end: float  # last training row's time
    test_start: float  # first test row's time

    def as_dict(self) -> dict:
        return {"train_events": list(self.train), "gap_events": list(self.gap),
                "test_events": list(self.test), "train_end_time": self.train_end,
                "test_start_time": self.test_start,
                "gap_time": self.test_start - self.train_end}  # fmt: skip


def time_split(labels: pd.DataFrame, train_fraction: float = 0.6, min_gap: float = 0.0,
               gap_cycles: int = 1) -> Split | None:  # fmt: skip
    """Train on the first `train_fraction` of the cycles that have stick rows, leave out at
    least `gap_cycles` whole cycles and at least `min_gap` tau_c, test on the rest. None
    when fewer than two cycles would remain on either side."""
    cycles = np.unique(labels["cycle"].to_numpy())
    first = labels.groupby("cycle")["time"].min()
    last = labels.groupby("cycle")["time"].max()
    n_train = int(np.floor(train_fraction * cycles.size))
    if n_train < 2:
        return None
    train_end = float(last[cycles[:n_train]].max())
    start = n_train + gap_cycles
    while start < cycles.size and first[cycles[start]] - train_end < min_gap:
        start += 1
    if cycles.size - start < 2:
        return None
    return Split(tuple(cycles[:n_train].tolist()), tuple(cycles[n_train:start].tolist()),
                 tuple(cycles[start:].tolist()), train_end,
                 float(first[cycles[start]]))  # fmt: skip


def split_leaks(labels: pd.DataFrame, split: Split, cycles: pd.DataFrame,
                min_gap: float = 0.0) -> list[str]:  # fmt: skip
    """What, if anything, lets the test data reach the training data (empty: nothing).

    Checked: no cycle on two sides; every test row comes at least `min_gap` tau_c after
    the last training row, and after every training onset and the whole gap."""
    problems = []
    sides = [set(split.train), set(split.gap), set(split.test)]
    if sides[0] & sides[1] or sides[0] & sides[2] or sides[1] & sides[2]:
        problems.append("a slip cycle is on two sides of the split")
    cyc = labels["cycle"].to_numpy()
    t_train = labels["time"].to_numpy()[np.isin(cyc, split.train)]
    t_test = labels["time"].to_numpy()[np.isin(cyc, split.test)]
    t_gap = labels["time"].to_numpy()[np.isin(cyc, split.gap)]
    if t_train.size and t_test.size and t_test.min() - t_train.max() < min_gap:
        problems.append(f"a test row is within {min_gap} tau_c of the training rows")
    onsets = cycles["onset_time"].to_numpy()[list(split.train + split.gap)]
    if t_test.size and onsets.size and t_test.min() <= onsets.max():
        problems.append("a test row comes before a training or gap onset")
    if t_test.size and t_gap.size and t_test.min() <= t_gap.max():
        problems.append("a test row comes before the end of the gap")
    return problems


def time_split_rows(labels: pd.DataFrame, rows: np.ndarray, train_fraction: float,
                    min_gap: float) -> tuple[np.ndarray, np.ndarray] | None:  # fmt: skip
    """(train, test) positions among `rows` of pooled labels (see `pool`): a `time_split`
    within each realization, the pooled train and test sides; None if no realization can
    be split."""
    sub = labels.iloc[rows]
    train, test = [], []
    for _, idx in sub.groupby("realization").indices.items():
        part = sub.iloc[idx]
        split = time_split(part, train_fraction, min_gap)
        if split is not None:
            cyc = part["cycle"].to_numpy()
            train.append(rows[idx[np.isin(cyc, split.train)]])
            test.append(rows[idx[np.isin(cyc, split.test)]])
    if not train:
        return None
    return np.concatenate(train), np.concatenate(test)


def realization_split(n_realizations: int, train_fraction: float = 0.6):
    """(train, test) realization numbers: the first `train_fraction` (at least one) train,
    the others (at least one) test; None with fewer than two realizations."""
    if n_realizations < 2:
        return None
    n_train = min(max(1, int(np.floor(train_fraction * n_realizations))), n_realizations - 1)
    return tuple(range(n_train)), tuple(range(n_train, n_realizations))


