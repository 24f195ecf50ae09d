"""The forecast's models (logistic regression, gradient-boosted trees): fit and score.

(The forecast: stickslip.forecast.driver; docs/forecast.md.)
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stickslip.analysis.auc import roc_auc
from stickslip.forecast.labels import MODELS
from stickslip.forecast.results import (
    SetScore,
)
from stickslip.forecast.splits import time_split_rows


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


def fit_score(kind: str, X: pd.DataFrame, y: np.ndarray, train: np.ndarray,
               test: np.ndarray):  # fmt: skip
    """Fit on the `train` rows; (model, scores on the `test` rows)."""
    with one_thread():
        model = make_model(kind).fit(X.iloc[train], y[train])
        return model, model.predict_proba(X.iloc[test])[:, 1]


def one_thread():
    """Run the models single-threaded: they are small, and OpenMP threads on a busy
    machine cost far more than they save."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def auc_ap(y: np.ndarray, score: np.ndarray) -> SetScore:
    from sklearn.metrics import average_precision_score

    if y.min() == y.max():
        return SetScore(None, None)
    return SetScore(roc_auc(y, score), float(average_precision_score(y, score)))


def choose_model(X, y, labels, train_rows, min_gap) -> tuple[str, dict]:
    """The model with the better AUC on the last training cycles (an inner time split of
    each realization's training rows, itself with a gap); 'logistic' when that split has
    no positives."""
    inner = time_split_rows(labels, train_rows, 0.7, min_gap)
    if inner is None:
        return "logistic", {}
    fit_rows, val_rows = inner
    if y[fit_rows].min() == y[fit_rows].max() or y[val_rows].min() == y[val_rows].max():
        return "logistic", {}
    scores = {k: auc_ap(y[val_rows], fit_score(k, X, y, fit_rows, val_rows)[1]).auc
              for k in MODELS}  # fmt: skip
    return max(MODELS, key=lambda k: scores[k]), scores


