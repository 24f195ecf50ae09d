"""The forecast evaluated on later, unseen slips: scores, intervals, lead times, time to failure.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from tqdm import tqdm

from stickslip.analysis.auc import BATCH as AUC_BATCH
from stickslip.analysis.auc import roc_auc
from stickslip.forecast.features import feature_matrices, lag_rows, measure_of, row_spacing
from stickslip.forecast.labels import (
    BASELINES,
    FEATURE_SETS,
    MODELS,
    SETS,
    TRAILING,
    horizon_labels,
    stick_labels,
)
from stickslip.forecast.models import auc_ap, choose_model, fit_score, one_thread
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
from stickslip.forecast.splits import realization_split, split_leaks, time_split, time_split_rows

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
    chosen, validation = choose_model(X, y, setup.labels, tr, setup.min_gap)
    fits = {k: fit_score(k, X, y, tr, te) for k in MODELS}
    model, score = fits[chosen]
    with one_thread():
        negatives = model.predict_proba(X.iloc[tr[y[tr] == 0]])[:, 1]
    threshold = float(np.quantile(negatives, 1.0 - setup.false_alarm))
    return {
        "chosen": chosen,
        "validation_auc": validation,
        "models": {k: auc_ap(y[te], s) for k, (_, s) in fits.items()},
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
    groups = pd.Series(range(X.shape[1])).groupby([measure_of(c) for c in X.columns]).indices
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
    with one_thread():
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
    with one_thread():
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
        return too_few(opts["horizons"], n_cycles, min_events)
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
        return too_few(opts["horizons"], int(n_train + n_test), 2,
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


def too_few(horizons, n_cycles: int, min_events: int, message: str = "") -> SplitResult:
    """A split with too few slips (n_cycles with stick rows): no scores."""
    message = message or (
        f"the forecast needs more slips: {n_cycles} slip cycles with stick samples, at least "
        f"{min_events} (and two on each side of the split)"
    )
    horizons = {_key(h): HorizonResult("too_few_slips", message, _empty_sets()) for h in horizons}
    return SplitResult("too_few_slips", message, horizons, n_events=n_cycles)


