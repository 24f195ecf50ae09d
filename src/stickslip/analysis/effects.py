"""Effect sizes of a measure's behaviour before slips, with bootstrap intervals.

Pure numpy, no I/O. A *window* is an (n_events, n_tau) array: one measure at the times
tau (tau_c, tau < 0 before the onset) of each event's window, every value finite.

The shape test is a continuous two-segment ("hinge") line

    y(tau) = a + b_early min(tau - h, 0) + b_late max(tau - h, 0),

fitted by least squares to the event-averaged curve, the hinge h on the samples of the
window (at least HINGE_MARGIN samples on each side). For a given hinge the slopes are
linear in the data, so the slopes of the mean curve are the means of the per-event
slopes at that hinge; the hinge itself is common to the events (on one noisy event it is
not identifiable). Intervals come from a bootstrap over events, or over realizations as
clusters when the events are pooled from at least MIN_CLUSTERS of them (events of one
realization share its cell). docs/events.md, section 3, defines every number here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

HINGE_MARGIN = 5  # samples each side of the hinge
MIN_CLUSTERS = 5  # realizations needed to resample them as clusters
N_BOOT = 1000  # bootstrap resamples
CONFIDENCE = 0.95  # of every interval
LATE_SPAN = (-1.0, -0.2)  # tau_c: the late value is the mean over this span
FLAT_SCALE = 0.01  # a change below this part of the level counts as no change (bend scale)


# ----------------------------------------------------------------------------- hinge fits


@dataclass(frozen=True)
class HingeGrid:
    """The least-squares operators of the hinge line for every candidate hinge.

    tau: (T,) sample times; hinges: (H,) candidate hinge times; basis: (H, T, 3)
    orthonormal bases of the three columns; solve: (H, 3, T) pseudo-inverses giving
    (a, b_early, b_late)."""

    tau: np.ndarray
    hinges: np.ndarray
    basis: np.ndarray
    solve: np.ndarray


def hinge_grid(tau, margin: int = HINGE_MARGIN, hinges=None) -> HingeGrid:
    """Operators for hinges on the samples tau[margin : T - margin] (or at `hinges`)."""
    key = (np.asarray(tau, dtype=float).tobytes(), margin,
           None if hinges is None else np.asarray(hinges, dtype=float).tobytes())  # fmt: skip
    return _grid(*key)


@functools.lru_cache(maxsize=64)
def _grid(tau_bytes: bytes, margin: int, hinge_bytes: bytes | None) -> HingeGrid:
    tau = np.frombuffer(tau_bytes, dtype=float)
    hinges = None if hinge_bytes is None else np.frombuffer(hinge_bytes, dtype=float)
    if tau.size < 2 * margin + 1:
        raise ValueError(f"a hinge fit needs at least {2 * margin + 1} samples, got {tau.size}")
    if hinges is None:
        hinges = tau[margin : tau.size - margin]
    hinges = np.atleast_1d(np.asarray(hinges, dtype=float))
    design = np.stack([np.column_stack([np.ones_like(tau), np.minimum(tau - h, 0.0),
                                        np.maximum(tau - h, 0.0)]) for h in hinges])  # fmt: skip
    basis = np.linalg.qr(design)[0]
    return HingeGrid(tau, hinges, basis, np.linalg.pinv(design))


def fit_hinges(curves: np.ndarray, grid: HingeGrid) -> dict[str, np.ndarray]:
    """Best hinge line of each row of curves (B, T): arrays (B,) of hinge, level (a),
    early and late slope (measure / tau_c) and the fitted values at the window's ends."""
    curves = np.atleast_2d(np.asarray(curves, dtype=float))
    n_h, n_t = grid.basis.shape[:2]
    proj = curves @ grid.basis.transpose(1, 0, 2).reshape(n_t, 3 * n_h)
    best = np.argmax((proj.reshape(len(curves), n_h, 3) ** 2).sum(axis=2), axis=1)
    coef = (grid.solve[best] * curves[:, None, :]).sum(axis=2)
    h = grid.hinges[best]
    a, early, late = coef[:, 0], coef[:, 1], coef[:, 2]
    start = a + early * (grid.tau[0] - h)
    end = a + late * (grid.tau[-1] - h)
    return {"hinge": h, "level": a, "early_slope": early, "late_slope": late,
            "start": start, "end": end}  # fmt: skip


def doubling(early: np.ndarray, late: np.ndarray, scale: float) -> np.ndarray:
    """(b_late - 2 b_early) / scale: positive when the late slope is more than twice the
    early one (always after a fall), -1/2 for a straight line when scale is |b_early| +
    |b_late|. Linear in the slopes for a fixed scale, so its bootstrap interval is that
    of a contrast, not of a ratio of noisy slopes."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return (late - 2 * early) / scale


# ----------------------------------------------------------------------------- bootstrap


def bootstrap_weights(groups: list, n_boot: int = N_BOOT, seed: int = 0,
                      min_clusters: int = MIN_CLUSTERS) -> tuple[list, str]:
    """Resampling weights (n_boot, n_i) for each of several sets of events, rows summing
    to 1, so that W @ values is a resample's mean curve; and what was resampled.

    groups: per set, the realization of each event (an array), or the number of its
    events when they are not labelled. With every set labelled and at least
    min_clusters realizations among them, the realizations are drawn with replacement,
    the same draw for every set (a set's events come with their realization);
    otherwise each set's events are drawn on their own."""
    rng = np.random.default_rng(seed)
    labelled = all(not np.isscalar(g) for g in groups)
    if labelled:
        clusters = np.unique(np.concatenate([np.asarray(g) for g in groups]))
        if clusters.size >= min_clusters:
            draws = _counts(rng, clusters.size, n_boot)
            out = [_normalised(draws[:, np.searchsorted(clusters, np.asarray(g))].astype(float))
                   for g in groups]  # fmt: skip
            return out, "realizations"
    out = []
    for g in groups:
        n = int(g) if np.isscalar(g) else len(g)
        out.append(_normalised(_counts(rng, n, n_boot).astype(float)))
    return out, "events"


def _counts(rng: np.random.Generator, n: int, n_boot: int) -> np.ndarray:
    """(n_boot, n): how often each of n items is drawn in n draws with replacement."""
    if n == 0:
        return np.zeros((n_boot, 0), dtype=np.int64)
    picks = rng.integers(0, n, size=(n_boot, n)) + n * np.arange(n_boot)[:, None]
    return np.bincount(picks.ravel(), minlength=n_boot * n).reshape(n_boot, n)


def _normalised(w: np.ndarray) -> np.ndarray:
    total = w.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, w / total, np.nan)


def interval(samples: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The central percentile interval of bootstrap samples (NaN ones left out)."""
    samples = np.asarray(samples, dtype=float)
    samples = samples[np.isfinite(samples)]
    if samples.size < 2:
        return float("nan"), float("nan")
    tail = 50 * (1 - confidence)
    lo, hi = np.percentile(samples, [tail, 100 - tail])
    return float(lo), float(hi)


# ----------------------------------------------------------------------------- effects


def window_effects(values: np.ndarray, tau: np.ndarray, weights: np.ndarray, *,
                   at: float, scale: dict | None = None) -> dict:  # fmt: skip
    """Every effect of one window, as arrays (1 + B,): the estimate first, then the B
    bootstrap resamples (weights: (B, n_events)). docs/events.md, section 3.

    The curves are the means over the events with a value at each tau (NaN values, such
    as an undefined f_bc, are left out of their tau only). From the hinge fitted
    freely (where the curve bends; the best of many hinges, so on noise it finds the
    largest wiggle: descriptive only): hinge, early_slope, late_slope, change (the
    line's end minus its start). From the hinge fixed `at` (tau_c; slopes linear in the
    data, so their intervals are honest): early_at, late_at, doubling (over the scale
    |early_at| + |late_at|), departure (the end's distance from the early segment
    extended) and bend (departure over the scale of a change: |change| or FLAT_SCALE of
    the level, whichever is larger). late: the mean over LATE_SPAN; ratio_m5: the mean
    at the last sample over the mean at -5 (the paper's figure for v_x). `scale`:
    another window's scales ({"change", "slopes"}), to compare with it."""
    curves = mean_curves(values, weights)
    bad = ~np.all(np.isfinite(curves), axis=1)
    clean = np.where(bad[:, None], 0.0, curves)
    free = _masked(fit_hinges(clean, hinge_grid(tau)), bad)
    fixed = _masked(fit_hinges(clean, hinge_grid(tau, hinges=[at])), bad)
    change = free["end"] - free["start"]
    if scale is None:
        slopes = abs(fixed["early_slope"][0]) + abs(fixed["late_slope"][0])
        flat = FLAT_SCALE * abs(np.nanmean(curves[0]))
        scale = {"change": max(abs(change[0]), flat), "slopes": max(slopes, flat / abs(tau[0]))}
    nan = np.full(len(curves), np.nan)
    late_cols = (tau >= LATE_SPAN[0] - 1e-9) & (tau <= LATE_SPAN[1] + 1e-9)
    m5 = int(np.argmin(np.abs(tau + 5.0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        departure = (fixed["late_slope"] - fixed["early_slope"]) * (tau[-1] - at)
        ratio_m5 = curves[:, -1] / curves[:, m5] if abs(tau[m5] + 5.0) < 0.5 else nan
        return {**free, "change": change, "departure": departure,
                "bend": departure / scale["change"],
                "early_at": fixed["early_slope"], "late_at": fixed["late_slope"],
                "doubling": doubling(fixed["early_slope"], fixed["late_slope"], scale["slopes"]),
                "late": curves[:, late_cols].mean(axis=1) if late_cols.any() else nan,
                "ratio_m5": ratio_m5, "scale": scale}  # fmt: skip


def _masked(fit: dict, bad: np.ndarray) -> dict:
    return {k: np.where(bad, np.nan, v) for k, v in fit.items()}


def mean_curves(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(1 + B, T): the mean curve over events (NaN values left out of their tau), then
    the weighted mean curve of each resample."""
    n = values.shape[0]
    w = np.vstack([np.full((1, n), 1.0 / n), weights])
    ok = np.isfinite(values)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (w @ np.where(ok, values, 0.0)) / (w @ ok)


# ----------------------------------------------------------------------------- epochs


@dataclass(frozen=True)
class Epochs:
    """Per-event values of the measures on one window: values (n_events, T, m) at times
    tau (T,) (tau_c from the anchor: the onset, or the slip's end for windows after
    it), measures (m names), groups (n_events,) the realization of each event or None."""

    values: np.ndarray
    tau: np.ndarray
    measures: tuple[str, ...]
    groups: np.ndarray | None = None

    @property
    def n_events(self) -> int:
        return int(self.values.shape[0])

    def column(self, measure: str) -> np.ndarray:
        """(n_events, T) values of one measure, events with no finite value left out."""
        x = self.values[:, :, self.measures.index(measure)]
        return x[np.any(np.isfinite(x), axis=1)]

    def groups_of(self, measure: str):
        """The realizations of column(measure)'s events, or their number if unlabelled."""
        x = self.values[:, :, self.measures.index(measure)]
        kept = np.any(np.isfinite(x), axis=1)
        return int(kept.sum()) if self.groups is None else np.asarray(self.groups)[kept]

    @classmethod
    def pooled(cls, parts: list[Epochs]) -> Epochs:
        """The events of several Epochs of the same window, one after the other."""
        parts = [p for p in parts if p is not None]
        groups = None if any(p.groups is None for p in parts) else np.concatenate(
            [p.groups for p in parts])  # fmt: skip
        return cls(np.concatenate([p.values for p in parts]), parts[0].tau, parts[0].measures,
                   groups)  # fmt: skip
