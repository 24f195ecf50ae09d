"""Forecasting slips from the precursor measures, evaluated on later, unseen slips.

Every `stride`-th production sample s of a run is measured (the frame pair s, s+1, so the
pair measures of row s are complete; `strided_measures`). Each measured sample in a stick
phase (at or after the previous slip's end, before the next onset) gets, per horizon H
(tau_c), the label "a slip starts within the next H tau_c", counted from the time the
row is fully known (t_s plus one sample spacing). Features are the measures over a short
trailing window; models are a logistic regression and gradient-boosted trees. Training
uses the earlier slip cycles, testing the later ones, with at least one whole cycle left
out between them. Details and how to read the results: docs/forecast.md.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from stickslip.analysis.auc import BATCH as AUC_BATCH
from stickslip.analysis.auc import roc_auc
from stickslip.analysis.events import SlipEvents
from stickslip.analysis.runs import run_events, windows
from stickslip.forecast.results import (
    NO_POSITIVES,
    Counts,
    ForecastResult,
    HorizonResult,
    LeadTimes,
    Roc,
    SetScore,
    SplitResult,
    TtfResult,
    TtfScore,
)
from stickslip.measures import registry, strided
from stickslip.measures.pipeline import measured
from stickslip.model.config import from_dict
from stickslip.simulate.replay import frame_source
from stickslip.store import open_run
from stickslip.store.checkpoint import atomic_replace

# ----------------------------------------------------------------------------- measuring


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


# ----------------------------------------------------------------------------- labels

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


# ----------------------------------------------------------------------------- features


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
    return [f for f in feats.columns if _measure_of(f) in measures]


def _measure_of(feature: str) -> str:
    head, _, tail = feature.rpartition("_")
    return head if head and tail[:1] in "dm" and tail[1:].isdigit() else feature


# ----------------------------------------------------------------------------- splits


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


# ----------------------------------------------------------------------------- models


def make_model(kind: str):
    """A scikit-learn pipeline: median imputation, StandardScaler, then the classifier."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.impute import SimpleImputer
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if kind == "logistic":
        clf = LogisticRegression(C=1.0, class_weight="balanced", max_iter=2000)
    elif kind == "boosted":
        clf = HistGradientBoostingClassifier(
            learning_rate=0.1, max_iter=100, max_leaf_nodes=15, min_samples_leaf=40,
            l2_regularization=1.0, early_stopping=False, random_state=0,
        )  # fmt: skip
    else:
        raise ValueError(f"unknown model {kind!r}: use one of {MODELS}")
    imputer = SimpleImputer(strategy="median", keep_empty_features=True)
    return make_pipeline(imputer, StandardScaler(), clf)


def _fit_score(kind: str, X: pd.DataFrame, y: np.ndarray, train: np.ndarray,
               test: np.ndarray):  # fmt: skip
    """Fit on the `train` rows; (model, scores on the `test` rows)."""
    with _one_thread():
        model = make_model(kind).fit(X.iloc[train], y[train])
        return model, model.predict_proba(X.iloc[test])[:, 1]


def _one_thread():
    """Run the models single-threaded: they are small, and OpenMP threads on a busy
    machine cost far more than they save."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def _auc_ap(y: np.ndarray, score: np.ndarray) -> SetScore:
    from sklearn.metrics import average_precision_score

    if y.min() == y.max():
        return SetScore(None, None)
    return SetScore(roc_auc(y, score), float(average_precision_score(y, score)))


def _choose_model(X, y, labels, train_rows, min_gap) -> tuple[str, dict]:
    """The model with the better AUC on the last training cycles (an inner time split of
    each realization's training rows, itself with a gap); 'logistic' when that split has
    no positives."""
    inner = time_split_rows(labels, train_rows, 0.7, min_gap)
    if inner is None:
        return "logistic", {}
    fit_rows, val_rows = inner
    if y[fit_rows].min() == y[fit_rows].max() or y[val_rows].min() == y[val_rows].max():
        return "logistic", {}
    scores = {k: _auc_ap(y[val_rows], _fit_score(k, X, y, fit_rows, val_rows)[1]).auc
              for k in MODELS}  # fmt: skip
    return max(MODELS, key=lambda k: scores[k]), scores


# ----------------------------------------------------------------------------- evaluation


MIN_TEST_SLIPS = 10  # below this many test slips a score is not reported (docs/forecast.md)


@dataclass(frozen=True)
class Pooled:
    """The stick rows of every realization and their features, one table.

    labels: `stick_labels` columns, plus realization and run_cycle (the slip's number in
    its run); cycle numbers every slip of every realization uniquely, in time order
    within each realization. features: per set, one row per labels row.
    """

    labels: pd.DataFrame
    features: dict[str, pd.DataFrame]
    cycles: list[pd.DataFrame]  # per realization (`slip_cycles`)
    realization_labels: list[pd.DataFrame]  # per realization (`stick_labels`)


@dataclass(frozen=True)
class Setup:
    """What every horizon's evaluation shares: the stick rows, their features, the split."""

    labels: pd.DataFrame
    features: dict[str, pd.DataFrame]
    split: dict  # the split's description (forecast.json "split")
    train_rows: np.ndarray
    test_rows: np.ndarray
    min_gap: float
    false_alarm: float


def _evaluate_set(setup: Setup, X: pd.DataFrame, y: np.ndarray) -> dict:
    """Both models of one feature set at one horizon; the chosen one's test scores."""
    tr, te = setup.train_rows, setup.test_rows
    chosen, validation = _choose_model(X, y, setup.labels, tr, setup.min_gap)
    fits = {k: _fit_score(k, X, y, tr, te) for k in MODELS}
    model, score = fits[chosen]
    with _one_thread():
        negatives = model.predict_proba(X.iloc[tr[y[tr] == 0]])[:, 1]
    threshold = float(np.quantile(negatives, 1.0 - setup.false_alarm))
    return {
        "chosen": chosen,
        "validation_auc": validation,
        "models": {k: _auc_ap(y[te], s) for k, (_, s) in fits.items()},
        "model": model,
        "score": score,
        "threshold": threshold,
    }


def lead_times(labels: pd.DataFrame, alarm: np.ndarray) -> dict:
    """Warning lead times (tau_c) per cycle of `labels` (its rows in time order).

    first: onset time minus the first alarm of the stick phase; sustained: onset time
    minus the start of the alarm that is still on at the last stick row (none if off).
    """
    first, sustained = [], []
    for _, rows in labels.groupby("cycle").indices.items():
        on, to_onset = alarm[rows], labels["to_onset"].to_numpy()[rows]
        first.append(float(to_onset[np.argmax(on)]) if on.any() else None)
        if on[-1]:
            off = np.flatnonzero(~on)
            sustained.append(float(to_onset[off[-1] + 1 if off.size else 0]))
        else:
            sustained.append(None)
    return {"first": first, "sustained": sustained}


def _lead_summary(setup: Setup, y_test: np.ndarray, fit: dict) -> LeadTimes:
    alarm = fit["score"] >= fit["threshold"]
    leads = lead_times(setup.labels.iloc[setup.test_rows], alarm)
    found = [v for v in leads["sustained"] if v is not None]
    return LeadTimes(threshold=fit["threshold"],
                     test_false_alarm_rate=float(alarm[y_test == 0].mean()),
                     n_events=len(leads["first"]), n_warned=len(found),
                     median_sustained=float(np.median(found)) if found else None,
                     first=leads["first"], sustained=leads["sustained"])  # fmt: skip


def _roc_points(y: np.ndarray, score: np.ndarray, n: int = 101) -> Roc:
    """The ROC curve on a grid of n false-positive rates (for plotting)."""
    from sklearn.metrics import roc_curve

    fpr, tpr, _ = roc_curve(y, score)
    grid = np.linspace(0.0, 1.0, n)
    return Roc(grid.round(4).tolist(), np.interp(grid, fpr, tpr).round(4).tolist())


def _bootstrap(y: np.ndarray, cycle: np.ndarray, scores: dict, n: int = 200,
               seed: int = 0) -> dict:  # fmt: skip
    """95 % intervals of the test AUC by resampling test cycles, and per set the fraction
    of resamples in which it beats both baselines' AUC (same resample)."""
    draws = {name: [] for name in scores}
    for weights in _resample_weights(cycle, n, seed):
        for name, s in scores.items():
            draws[name].append(roc_auc(y, s, weights))
    draws = {k: np.concatenate(v) for k, v in draws.items()}
    both = np.all([np.isfinite(v) for v in draws.values()], axis=0)  # both classes drawn
    arr = {k: v[both] for k, v in draws.items()}
    if not all(v.size for v in arr.values()):
        return {}
    best_base = np.max([arr[b] for b in BASELINES if b in arr], axis=0)
    return {name: {"auc_ci": np.quantile(v, [0.025, 0.975]).tolist(),
                   "p_beats_baselines": float(np.mean(v > best_base))}
            for name, v in arr.items()}  # fmt: skip


def _resample_weights(cycle: np.ndarray, n: int, seed: int, batch: int = AUC_BATCH):
    """n resamples of the cycles with replacement, as (batch, rows) arrays of row weights:
    how often each row's cycle was drawn (a resample's rows, as a multiset)."""
    rng = np.random.default_rng(seed)
    labels, row_cycle = np.unique(cycle, return_inverse=True)
    m = labels.size
    counts = np.array([np.bincount(rng.integers(0, m, m), minlength=m) for _ in range(n)],
                      dtype=float)  # fmt: skip
    for k in range(0, n, batch):
        yield counts[k : k + batch][:, row_cycle]


def grouped_importance(model, X: pd.DataFrame, y: np.ndarray, repeats: int = 3,
                       seed: int = 0) -> dict[str, float]:  # fmt: skip
    """Permutation importance per measure: the mean drop of the AUC on (X, y) when all of
    a measure's features are shuffled together, rows permuted jointly."""
    rng = np.random.default_rng(seed)
    base = roc_auc(y, model.predict_proba(X)[:, 1])
    groups = pd.Series(range(X.shape[1])).groupby([_measure_of(c) for c in X.columns]).indices
    out = {}
    for measure, cols in groups.items():
        drops = []
        for _ in range(repeats):
            Xp = X.copy()
            perm = rng.permutation(len(X))
            Xp.iloc[:, cols] = X.iloc[perm, cols].to_numpy()
            drops.append(base - roc_auc(y, model.predict_proba(Xp)[:, 1]))
        out[str(measure)] = float(np.mean(drops))
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def evaluate_horizon(setup: Setup, horizon: float, *, importance: bool = True) -> HorizonResult:
    """Every set and model at one horizon (tau_c), scored on the test rows."""
    y = horizon_labels(setup.labels, horizon)
    tr, te = setup.train_rows, setup.test_rows
    counts = Counts(train=int(tr.size), train_positive=int(y[tr].sum()),
                    test=int(te.size), test_positive=int(y[te].sum()),
                    train_slips=_slips(setup.labels, tr, y),
                    test_slips=_slips(setup.labels, te, y))  # fmt: skip
    if min(counts.train_positive, counts.test_positive) == 0 or y[te].all():
        return HorizonResult("no_positives", NO_POSITIVES, _empty_sets(), counts)
    if counts.test_slips < MIN_TEST_SLIPS:
        reason = f"too few test slips ({counts.test_slips} < {MIN_TEST_SLIPS})"
        return HorizonResult("too_few_test_slips", reason, _empty_sets(), counts)
    fits = {name: _evaluate_set(setup, X, y) for name, X in setup.features.items()}
    scores = {name: f["score"] for name, f in fits.items()}
    cycle = setup.labels["cycle"].to_numpy()[te]
    boot = _bootstrap(y[te], cycle, scores)
    sets = {name: replace(f["models"][f["chosen"]], model=f["chosen"], **boot.get(name, {}))
            for name, f in fits.items()}  # fmt: skip
    return HorizonResult(
        "ok", "", _mark_winners(sets), counts,
        models={n: f["models"] for n, f in fits.items()},
        validation_auc={n: f["validation_auc"] for n, f in fits.items()},
        lead_times={n: _lead_summary(setup, y[te], f) for n, f in fits.items()},
        roc={n: _roc_points(y[te], s) for n, s in scores.items()},
        importance=_importance(setup, fits, y) if importance else None,
    )  # fmt: skip


def _importance(setup: Setup, fits: dict, y: np.ndarray) -> dict[str, dict[str, float]]:
    """`grouped_importance` of each set in FEATURE_SETS on (at most IMPORTANCE_ROWS of)
    the test rows."""
    rows = importance_rows(setup.test_rows, y[setup.test_rows])
    with _one_thread():
        return {n: grouped_importance(fits[n]["model"], setup.features[n].iloc[rows], y[rows])
                for n in FEATURE_SETS}  # fmt: skip


IMPORTANCE_ROWS = 20_000  # test rows the permutation importance uses at most


def importance_rows(test: np.ndarray, y_test: np.ndarray, seed: int = 0) -> np.ndarray:
    """The test rows of the permutation importance: all of them, or a fixed random subset
    of IMPORTANCE_ROWS (in order) when there are more (pooled ensembles) and the subset
    keeps both classes."""
    if test.size <= IMPORTANCE_ROWS:
        return test
    pick = np.sort(np.random.default_rng(seed).choice(test.size, IMPORTANCE_ROWS,
                                                       replace=False))  # fmt: skip
    return test[pick] if 0 < y_test[pick].sum() < pick.size else test


def _mark_winners(sets: dict[str, SetScore]) -> dict[str, SetScore]:
    """The sets with their AUC and AP over the better baseline's, and beats_baselines:
    both above both baselines'."""
    best_auc = max(sets[b].auc for b in BASELINES)
    best_ap = max(sets[b].ap for b in BASELINES)
    out = {}
    for name, s in sets.items():
        auc_over, ap_over = s.auc - best_auc, s.ap - best_ap
        beats = name not in BASELINES and (auc_over > 0 and ap_over > 0)
        out[name] = replace(s, auc_over_baselines=auc_over, ap_over_baselines=ap_over,
                            beats_baselines=beats)  # fmt: skip
    return out


def _slips(labels: pd.DataFrame, rows: np.ndarray, y: np.ndarray) -> int:
    """How many slips have a positive row among `rows` (the slips a horizon can score)."""
    return int(np.unique(labels["cycle"].to_numpy()[rows][y[rows] == 1]).size)


TTF_MODELS = ("mean", "ridge", "boosted")


def make_regressor(kind: str):
    """Median imputation, then the training mean (no skill), a ridge regression
    (standardised features) or boosted trees (the classifier's settings)."""
    from sklearn.dummy import DummyRegressor
    from sklearn.ensemble import HistGradientBoostingRegressor
    from sklearn.impute import SimpleImputer
    from sklearn.linear_model import Ridge
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    imputer = SimpleImputer(strategy="median", keep_empty_features=True)
    if kind == "mean":
        return make_pipeline(imputer, DummyRegressor())
    if kind == "ridge":
        return make_pipeline(imputer, StandardScaler(), Ridge(alpha=1.0))
    if kind == "boosted":
        return make_pipeline(imputer, HistGradientBoostingRegressor(
            learning_rate=0.1, max_iter=100, max_leaf_nodes=15, min_samples_leaf=40,
            l2_regularization=1.0, early_stopping=False, random_state=0))  # fmt: skip
    raise ValueError(f"unknown regressor {kind!r}: use one of {TTF_MODELS}")


def _fit_predict(kind, X, y, train, test) -> np.ndarray:
    with _one_thread():
        return make_regressor(kind).fit(X.iloc[train], y[train]).predict(X.iloc[test])


def evaluate_ttf(setup: Setup) -> TtfResult:
    """Time-to-failure regression: per set, the time to the next onset (tau_c) of each
    stick row, fitted on the training rows by the regressor (TTF_MODELS) with the better
    R^2 on an inner time split of them; R^2 on the test rows with its 95 % interval over
    resampled test slips."""
    target = setup.labels["to_onset"].to_numpy(float)
    tr, te = setup.train_rows, setup.test_rows
    cycle = setup.labels["cycle"].to_numpy()[te]
    n_slips = int(np.unique(cycle).size)
    out = {"target": "time to the next onset (tau_c)", "test": int(te.size),
           "test_slips": n_slips}  # fmt: skip
    if n_slips < MIN_TEST_SLIPS:
        reason = f"too few test slips ({n_slips} < {MIN_TEST_SLIPS})"
        return TtfResult(**out, status="too_few_test_slips", message=reason, sets={})
    inner = time_split_rows(setup.labels, tr, 0.7, setup.min_gap)
    sets = {}
    for name, X in setup.features.items():
        validation = {}
        if inner is not None and len(inner[1]):
            validation = {k: _r2(target[inner[1]], _fit_predict(k, X, target, *inner))
                          for k in TTF_MODELS}  # fmt: skip
        chosen = (
            max(validation, key=lambda k: validation[k] or -np.inf) if validation else "boosted"
        )
        pred = _fit_predict(chosen, X, target, tr, te)
        sets[name] = TtfScore(_r2(target[te], pred), _r2_interval(target[te], pred, cycle),
                              chosen, validation)  # fmt: skip
    return TtfResult(**out, status="ok", message="", sets=sets)


def _r2(y: np.ndarray, pred: np.ndarray) -> float | None:
    ss = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - float(np.sum((y - pred) ** 2)) / ss if ss > 0 else None


def _r2_interval(y, pred, cycle, n: int = 200, seed: int = 0) -> list[float] | None:
    """95 % interval of R^2 over test slips resampled with replacement."""
    rng = np.random.default_rng(seed)
    groups = list(pd.Series(np.arange(y.size)).groupby(cycle).indices.values())
    draws = []
    for _ in range(n):
        idx = np.concatenate([groups[i] for i in rng.integers(0, len(groups), len(groups))])
        r2 = _r2(y[idx], pred[idx])
        if r2 is not None:
            draws.append(r2)
    return np.quantile(draws, [0.025, 0.975]).tolist() if draws else None


def pool(tables, cycles, delays) -> Pooled:
    """The stick rows and features of every realization (tables: strided measure tables
    with `time`; cycles: `slip_cycles` tables; delays: tau_c), in one `Pooled`."""
    labels, feats, per = [], [], []
    offset = 0
    for r, (table, cyc, delay) in enumerate(zip(tables, cycles, delays, strict=True)):
        lab = stick_labels(table, cyc, delay)
        per.append(lab)
        if len(lab) == 0:
            continue
        feats.append(feature_matrices(table, lab))
        labels.append(lab.assign(realization=r, run_cycle=lab["cycle"],
                                 cycle=lab["cycle"] + offset))  # fmt: skip
        offset += len(cyc)
    if not labels:
        return Pooled(pd.DataFrame(columns=["cycle", "time", "realization"]), {}, list(cycles),
                      per)  # fmt: skip
    pooled = pd.concat(labels, ignore_index=True)
    features = {k: pd.concat([f[k] for f in feats], ignore_index=True) for k in feats[0]}
    return Pooled(pooled, features, list(cycles), per)


def forecast_table(table: pd.DataFrame, cycles: pd.DataFrame, *, horizons=(1, 2, 5),
                   delay: float = 0.0, **options) -> ForecastResult:  # fmt: skip
    """`forecast_tables` of one realization (so the time split only)."""
    return forecast_tables([table], [cycles], [delay], horizons=horizons, **options)


def forecast_tables(tables, cycles, delays, *, horizons=(1, 2, 5), train_fraction: float = 0.6,
                    false_alarm: float = 0.05, min_events: int = 6, importance: bool = True,
                    progress: bool = False) -> ForecastResult:  # fmt: skip
    """Forecast the slips of one or more realizations from their strided measure tables.

    tables: per realization, a row per measured sample with `time` (tau_c) and the measure
    columns, evenly spaced in time; cycles: per realization, `slip_cycles`; delays: per
    realization, how long after its time a row is known (tau_c). Two splits: by time
    within each realization, and (two or more realizations) by realization; the primary
    one is by realization when there is one, else by time (`ForecastResult`; its
    forecast.json: docs/forecast.md). progress: a bar over the fits (each horizon and the
    time to failure, per split).
    """
    data = pool(tables, cycles, delays)
    gap = max(TRAILING) + max(horizons)
    n_splits = 1 + (len(tables) > 1)
    bar = tqdm(total=n_splits * (len(horizons) + 1), desc="  forecast", unit="fit",
               disable=not progress, mininterval=1.0)  # fmt: skip
    opts = dict(horizons=horizons, false_alarm=false_alarm, importance=importance, bar=bar)
    with bar:
        splits = {"time": _time_result(data, train_fraction, gap, min_events, opts)}
        if len(tables) > 1:
            splits["realization"] = _realization_result(data, train_fraction, gap, opts)
    kind = "realization" if "realization" in splits else "time"
    primary = splits.pop(kind)
    n_cycles = int(data.labels["cycle"].nunique()) if len(data.labels) else 0
    return ForecastResult(primary, split_kind=kind, other_splits=splits,
                          n_realizations=len(tables), false_alarm=false_alarm,
                          train_fraction=train_fraction, n_events=n_cycles,
                          features=_features(data, tables, delays))  # fmt: skip


def _features(data: Pooled, tables, delays) -> dict | None:
    """forecast.json "features": the trailing lags (rows), the row spacing and delay of
    the first realization (tau_c), each set's feature names; None without stick rows."""
    if not len(data.labels):
        return None
    spacing = [row_spacing(t) for t in tables if len(t) >= 2]
    return {"lag_rows": list(lag_rows(spacing[0])), "row_spacing": spacing[0],
            "delay": float(delays[0]),
            "sets": {n: list(X.columns) for n, X in data.features.items()}}  # fmt: skip


def _time_result(data: Pooled, train_fraction, gap, min_events, opts) -> SplitResult:
    """The forecast with a time split in each realization (cycles: train | gap | test)."""
    labels = data.labels
    n_cycles = int(labels["cycle"].nunique()) if len(labels) else 0
    rows = np.arange(len(labels))
    sides = time_split_rows(labels, rows, train_fraction, gap) if len(labels) else None
    if n_cycles < min_events or sides is None or len(sides[1]) == 0:
        opts["bar"].update(len(opts["horizons"]) + 1)  # nothing to fit
        return _too_few(opts["horizons"], n_cycles, min_events)
    splits = []
    for lab, cyc in zip(data.realization_labels, data.cycles, strict=True):
        split = time_split(lab, train_fraction, gap) if len(lab) else None
        if split is not None:
            leaks = split_leaks(lab, split, cyc, gap)
            if leaks:
                raise RuntimeError(f"time split leaks: {leaks}")
        splits.append(split)
    return _evaluate(data, sides, _time_description(labels, sides, splits), gap, opts)


def _time_description(labels: pd.DataFrame, sides, splits) -> dict:
    """forecast.json "split" of a time split: its slips (pooled numbers) and gaps."""
    cyc = labels["cycle"].to_numpy()
    done = [s for s in splits if s is not None]
    desc = {"kind": "time",
            "train_events": np.unique(cyc[sides[0]]).tolist(),
            "test_events": np.unique(cyc[sides[1]]).tolist(),
            "gap_events": int(sum(len(s.gap) for s in done)),
            "gap_time": float(min(s.test_start - s.train_end for s in done))}  # fmt: skip
    if len(splits) == 1:  # one realization: its own slip numbers, as before
        desc.update(splits[0].as_dict())
    else:
        desc["per_realization"] = [None if s is None else s.as_dict() for s in splits]
    return desc


def _realization_result(data: Pooled, train_fraction, gap, opts) -> SplitResult:
    """The forecast trained on the first realizations, tested on the others."""
    labels = data.labels
    n = len(data.cycles)
    train_r, test_r = realization_split(n, train_fraction)
    real = labels["realization"].to_numpy() if len(labels) else np.empty(0, int)
    sides = np.flatnonzero(np.isin(real, train_r)), np.flatnonzero(np.isin(real, test_r))
    cyc = labels["cycle"].to_numpy() if len(labels) else np.empty(0, int)
    n_train, n_test = np.unique(cyc[sides[0]]).size, np.unique(cyc[sides[1]]).size
    if min(n_train, n_test) < 2:
        opts["bar"].update(len(opts["horizons"]) + 1)  # nothing to fit
        return _too_few(opts["horizons"], int(n_train + n_test), 2,
                        message=f"the split by realization needs at least two slip cycles on "
                                f"each side: {n_train} in training, {n_test} in test")  # fmt: skip
    if set(real[sides[0]]) & set(real[sides[1]]):
        raise RuntimeError("realization split leaks: a realization is on both sides")
    desc = {"kind": "realization", "train_realizations": list(train_r),
            "test_realizations": list(test_r),
            "train_events": np.unique(cyc[sides[0]]).tolist(),
            "test_events": np.unique(cyc[sides[1]]).tolist()}  # fmt: skip
    return _evaluate(data, sides, desc, gap, opts)


def _evaluate(data: Pooled, sides, desc: dict, gap: float, opts: dict) -> SplitResult:
    """Every horizon and the time-to-failure regression on one split."""
    setup = Setup(data.labels, data.features, desc, np.sort(sides[0]), np.sort(sides[1]), gap,
                  opts["false_alarm"])  # fmt: skip
    bar, per = opts["bar"], {}
    for h in opts["horizons"]:
        bar.set_postfix_str(f"split by {desc['kind']}, H = {_key(h)} tau_c")
        per[_key(h)] = evaluate_horizon(setup, h, importance=opts["importance"])
        bar.update()
    bar.set_postfix_str(f"split by {desc['kind']}, time to failure")
    ttf = evaluate_ttf(setup)
    bar.update()
    return SplitResult(*_overall(per), per, desc, ttf, opts["false_alarm"])


def _overall(per: dict[str, HorizonResult]) -> tuple[str, str]:
    """A split's status and message from its horizons'."""
    if any(r.status == "ok" for r in per.values()):
        return "ok", ""
    if any(r.status == "too_few_test_slips" for r in per.values()):
        return "too_few_test_slips", "too few test slips at every horizon"
    return "no_positives", "no horizon has positive and negative samples on both sides"


def _key(horizon) -> str:
    """The forecast.json key of a horizon: 2 and 2.0 both give "2", 0.5 gives "0.5"."""
    return f"{float(horizon):g}"


def _empty_sets() -> dict[str, SetScore]:
    return {name: SetScore(None, None) for name in SETS}


def _too_few(horizons, n_cycles: int, min_events: int, message: str = "") -> SplitResult:
    """A split with too few slips (n_cycles with stick rows): no scores."""
    message = message or (
        f"the forecast needs more slips: {n_cycles} slip cycles with stick samples, at least "
        f"{min_events} (and two on each side of the split)"
    )
    horizons = {_key(h): HorizonResult("too_few_slips", message, _empty_sets()) for h in horizons}
    return SplitResult("too_few_slips", message, horizons, n_events=n_cycles)


# ----------------------------------------------------------------------------- the run

MEASURES_TABLE = "forecast_measures.parquet"


def forecast_run(run_path, out_dir, *, horizons=(1, 2, 5), stride: int = 5, progress: bool = False,
                 table: pd.DataFrame | None = None, draw=None) -> ForecastResult:  # fmt: skip
    """Forecast the slips of one run: `forecast_runs` of one realization.

    stride: samples between measured rows (5 = 1 tau_c at the paper's spacing);
    table: an already measured `strided_measures` table to reuse instead.
    """
    return forecast_runs([run_path], out_dir, stride=stride, horizons=horizons,
                         progress=progress, tables=None if table is None else [table],
                         draw=draw)  # fmt: skip


def forecast_runs(run_paths, out_dir, *, stride: int = 10, horizons=(1, 2, 5),
                  progress: bool = True, tables=None, draw=None) -> ForecastResult:  # fmt: skip
    """Forecast the slips of one or more realizations (run files, index = realization);
    write forecast.json and the strided measures as Parquet (with a `realization` column)
    into `out_dir`; return the result (see `forecast_tables`).

    tables: the realizations' `strided_measures(run_path, stride)` tables, if already
    measured (else measured here, or read from what the run measured in production);
    draw: draw(result, out_dir) -> {figure: file name} draws its figures before
    forecast.json is written (stickslip.present.plots.forecast_figures), None: no figures.
    """
    paths = [Path(p) for p in run_paths]
    if not paths:
        raise ValueError("forecast_runs needs at least one run file")
    if tables is not None and len(tables) != len(paths):
        raise ValueError(f"{len(tables)} measure tables for {len(paths)} run files")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if tables is None:
        tables = [strided_measures(p, stride, progress=progress) for p in paths]
    cycles, delays, n_slips = [], [], []
    for path in paths:
        events = run_events(path)
        with open_run(path) as run:
            time = run.wall["time"]
        delays.append(float(np.median(np.diff(time))) if time.size > 1 else 0.0)
        cycles.append(slip_cycles(events, time))
        n_slips.append(len(events))
    pd.concat([t.assign(realization=r) for r, t in enumerate(tables)]).to_parquet(
        out / MEASURES_TABLE, index=False)  # fmt: skip
    usable = [len(t) >= 2 for t in tables]
    if any(usable):
        keep = [r for r, ok in enumerate(usable) if ok]
        result = forecast_tables([tables[r] for r in keep], [cycles[r] for r in keep],
                                 [delays[r] for r in keep], horizons=horizons,
                                 progress=progress)  # fmt: skip
    else:
        result = ForecastResult(_too_few(horizons, 0, 6), n_events=0)
    result = replace(result, run=paths[0].name if len(paths) == 1 else [p.name for p in paths],
                     stride=int(stride), sample_spacing=delays[0], n_slips=int(sum(n_slips)),
                     measures_table=MEASURES_TABLE)  # fmt: skip
    if draw is not None:
        result = replace(result, figures=draw(result, out))
    tmp = out / "forecast.json.tmp"  # whole or absent, even if killed while writing
    tmp.write_text(json.dumps(result.to_json(), indent=1) + "\n")
    atomic_replace(tmp, out / "forecast.json")
    return result


HEADLINE_SETS = ("all", "local", "spring_force")


def headline_lines(result: ForecastResult | None) -> list[str]:
    """The forecast's lines of the job's headline: per split and horizon, the test AUC
    [95 % interval] of all measures, the local ones and the spring-force baseline, with
    the number of test slips ("too few test slips" below MIN_TEST_SLIPS); then the
    time-to-failure R^2 of the same sets."""
    if result is None:
        return []
    if result.status == "too_few_slips":
        return [f"forecast: {result.message}"]
    lines = []
    for kind, res in result.splits.items():
        lines += _split_lines(kind, res)
    return lines


def _split_lines(kind: str, res: SplitResult) -> list[str]:
    name = f"split by {kind}"
    if res.status == "too_few_slips":
        return [f"forecast ({name}): {res.message}"]
    lines = []
    for h, hr in res.horizons.items():
        head = f"forecast ({name}) H = {h} tau_c"
        if hr.status != "ok":
            lines.append(f"{head}: {hr.note}")
            continue
        lines.append(f"{head}, {hr.counts.test_slips} test slips: test AUC "
                     + _headline_cells(hr.sets, "auc"))  # fmt: skip
    if res.ttf is not None and res.ttf.status == "ok":
        lines.append(f"time to failure ({name}), {res.ttf.test_slips} test slips: R^2 "
                     + _headline_cells(res.ttf.sets, "r2"))  # fmt: skip
    elif res.ttf is not None:
        lines.append(f"time to failure ({name}): {res.ttf.message}")
    return lines


def _headline_cells(sets: dict, key: str) -> str:
    """'all 0.85 [0.71, 0.95], local ..., spring force ...' (HEADLINE_SETS)."""
    return ", ".join(f"{k.replace('_', ' ')} {with_interval(sets.get(k), key)}"
                     for k in HEADLINE_SETS)  # fmt: skip


def with_interval(entry: SetScore | TtfScore | None, key: str) -> str:
    """'0.85 [0.71, 0.95]' for entry's `key` ("auc" or "r2") and its interval, or 'n/a'
    without a value."""
    value, ci = getattr(entry, key, None), getattr(entry, f"{key}_ci", None)
    if value is None:
        return "n/a"
    return f"{value:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
