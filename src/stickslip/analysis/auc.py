"""The area under the ROC curve, exactly and fast, for many weightings of one sample.

The forecast's bootstrap resamples test slips with replacement thousands of times: a
resample is the same rows with integer weights (how often its slip was drawn), so one sort
of the scores serves every resample. The AUC is the Mann-Whitney statistic, ties counted
one half: the probability that a positive scores above a negative, which is what
`sklearn.metrics.roc_auc_score` computes (as the trapezoid area of its ROC curve).
"""

from __future__ import annotations

import numpy as np

BATCH = 32  # weightings evaluated together (memory: BATCH x rows floats, a few times)


def roc_auc(y, score, weights=None) -> np.ndarray | float:
    """ROC AUC of scores `score` for labels `y` (0/1), ties counted one half.

    weights: None (every row once: a float), or an array (k, rows) of row weights, one
    weighting per line (an array of k AUCs). NaN where a weighting has no positive or no
    negative weight.
    """
    y = np.asarray(y).astype(bool)
    score = np.asarray(score, dtype=float)
    if y.shape != score.shape or y.ndim != 1:
        raise ValueError(f"y {y.shape} and score {score.shape} must be equal 1-d shapes")
    order = np.argsort(score, kind="stable")
    sorted_score, positive = score[order], y[order]
    starts = np.flatnonzero(np.r_[True, sorted_score[1:] != sorted_score[:-1]])
    if weights is None:
        return float(_auc(np.ones((1, y.size)), positive, starts)[0])
    weights = np.asarray(weights, dtype=float)
    if weights.ndim != 2 or weights.shape[1] != y.size:
        raise ValueError(f"weights {weights.shape} must be (k, {y.size})")
    return np.concatenate([_auc(weights[k : k + BATCH, order], positive, starts)
                           for k in range(0, len(weights), BATCH)])  # fmt: skip


def _auc(w: np.ndarray, positive: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """AUCs of weightings w (k, rows), rows sorted by score, tie groups beginning at starts."""
    pos = np.add.reduceat(np.where(positive, w, 0.0), starts, axis=1)
    neg = np.add.reduceat(np.where(positive, 0.0, w), starts, axis=1)
    below = np.cumsum(neg, axis=1) - neg  # negative weight scoring below each tie group
    pairs = pos.sum(axis=1) * neg.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        auc = np.sum(pos * (below + 0.5 * neg), axis=1) / pairs
    return np.where(pairs > 0, auc, np.nan)
