"""The exact, batched ROC AUC against hand-computed cases and scikit-learn."""

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import roc_auc_score

from stickslip.analysis.auc import roc_auc
from stickslip.forecast.evaluation import _bootstrap


def test_hand_computed_auc_with_a_tie():
    # positives 0.35 and 0.8 against negatives 0.1 and 0.4: 3 of 4 pairs ordered right
    assert roc_auc([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]) == 0.75
    # a positive tied with a negative counts one half: pairs (0.5 vs 0.5) and (0.5 vs 0.1)
    assert roc_auc([0, 1, 0], [0.5, 0.5, 0.1]) == 0.75
    assert np.isnan(roc_auc([1, 1], [0.2, 0.3]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auc_equals_scikit_learn_with_ties(seed):
    rng = np.random.default_rng(seed)
    y = rng.random(3000) < 0.2
    score = np.round(rng.normal(size=3000) + y, 1)  # many ties
    assert roc_auc(y, score) == pytest.approx(roc_auc_score(y, score), abs=1e-13)


def test_weighted_auc_is_the_auc_of_the_repeated_rows():
    rng = np.random.default_rng(3)
    y = rng.random(500) < 0.3
    score = np.round(rng.normal(size=500) + 0.5 * y, 2)
    weights = rng.integers(0, 4, size=(70, 500)).astype(float)  # 70 > one batch
    weights[5] = np.where(y, 0.0, 1.0)  # no positive drawn: NaN
    got = roc_auc(y, score, weights)
    assert got.shape == (70,) and np.isnan(got[5])
    for k in (0, 33, 69):
        rows = np.repeat(np.arange(500), weights[k].astype(int))
        assert got[k] == pytest.approx(roc_auc_score(y[rows], score[rows]), abs=1e-13)


def test_bootstrap_equals_resampling_the_rows_with_scikit_learn():
    """The batched bootstrap draws the same resamples as concatenating the drawn cycles'
    rows and scoring each with scikit-learn (the definition)."""
    rng = np.random.default_rng(4)
    cycle = np.repeat(np.arange(12), 40)
    y = (np.tile(np.arange(40), 12) >= 35).astype(int)  # the last rows of a cycle
    scores = {"all": y + rng.normal(size=y.size), "local": rng.normal(size=y.size),
              "time_since_slip": np.tile(np.arange(40.0), 12),
              "spring_force": rng.normal(size=y.size)}  # fmt: skip
    got = _bootstrap(y, cycle, scores, n=60, seed=7)
    draws = {name: [] for name in scores}
    r = np.random.default_rng(7)
    groups = list(pd.Series(np.arange(y.size)).groupby(cycle).indices.values())
    for _ in range(60):
        idx = np.concatenate([groups[i] for i in r.integers(0, len(groups), len(groups))])
        for name, s in scores.items():
            draws[name].append(roc_auc_score(y[idx], s[idx]))
    best = np.maximum(draws["time_since_slip"], draws["spring_force"])
    for name, v in draws.items():
        assert got[name]["auc_ci"] == pytest.approx(np.quantile(v, [0.025, 0.975]), abs=1e-12)
        assert got[name]["p_beats_baselines"] == np.mean(np.asarray(v) > best)
