"""How each measure changes before slips: early and late means, their ratio, the shape of the rise.

Time is in units of tau_c, velocities in d / tau_c, forces in m d / tau_c^2. Sample
indices are positions in the series (0-based). The exact definitions and the choices made
where the paper is not explicit are listed in docs/events.md.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stickslip.analysis.epochs import EpochStats

RISE_COLUMNS = (
    "early_mean",
    "late_mean",
    "ratio",
    "ratio_sem",
    "slope",
    "curvature",
    "curvature_sem",
    "curvature_z",
    "nonlinearity",
    "shape",
)


def rise_summary(
    stats: EpochStats,
    *,
    early: float | None = None,
    late: float | None = None,
    z_min: float = 3.0,
    nonlinearity_min: float = 0.25,
) -> pd.DataFrame:
    """How much each measure changes before slips, and whether the change is linear.

    early, late: Delta t of the two compared samples (default the first sample of the
    window, -window*dt, and the last before onset, -dt); the nearest sample is used.
    ratio = mean(late) / mean(early); ratio_sem by the delta method with the covariance
    of the two means over the same events. Over early <= Delta t <= late the mean curve
    is fitted by least squares, weights 1/sem^2, with a line (slope, measure / tau_c) and
    with a + b*tau + c*tau^2 (curvature = 2c, measure / tau_c^2). The same weighted fit
    applied to each event gives curvature_sem = std / sqrt(n) of the per-event curvatures
    and curvature_z = curvature / curvature_sem. nonlinearity = c*L^2 / (rise of the
    quadratic fit over L = late - early): 0 for a line, 1 for a parabola starting flat,
    positive when the change steepens towards the onset. shape: 'accelerating' if
    nonlinearity >= nonlinearity_min and curvature_z >= z_min in the direction of the
    change, 'decelerating' for the opposite signs, else 'linear'. One row per measure.
    """
    dts = stats.delta_t
    i0 = int(np.argmin(np.abs(dts - (dts[0] if early is None else early))))
    i1 = int(np.argmin(np.abs(dts - (dts[-2] if late is None else late))))
    if i1 <= i0 + 2:
        raise ValueError("need at least four samples from early to late")
    span = slice(i0, i1 + 1)
    rows = {}
    for j, m in enumerate(stats.measures):
        mean, sem = stats.mean(m).to_numpy(), stats.sem(m).to_numpy()
        ratio, ratio_sem = _ratio_of_means(stats.values[:, i0, j], stats.values[:, i1, j])
        fit = _shape_fit(dts[span], mean[span], sem[span], stats.values[:, span, j])
        label = _shape_label(fit, z_min, nonlinearity_min)
        rows[m] = (mean[i0], mean[i1], ratio, ratio_sem, *fit, label)
    out = pd.DataFrame.from_dict(rows, orient="index", columns=list(RISE_COLUMNS))
    out.index.name = "measure"
    return out


def _ratio_of_means(early: np.ndarray, late: np.ndarray) -> tuple[float, float]:
    """mean(late)/mean(early) and its delta-method standard error over paired events."""
    ok = np.isfinite(early) & np.isfinite(late)
    a, b = early[ok], late[ok]
    if a.size == 0:
        return float("nan"), float("nan")
    ma, mb = a.mean(), b.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = mb / ma
        if a.size < 2:
            return float(ratio), float("nan")
        cov = np.cov(a, b, ddof=1) / a.size  # covariance of the two means
        rel = cov[1, 1] / mb**2 + cov[0, 0] / ma**2 - 2 * cov[0, 1] / (ma * mb)
        sem = abs(ratio) * np.sqrt(max(rel, 0.0))
    return float(ratio), float(sem)


def _shape_fit(
    tau: np.ndarray, mean: np.ndarray, sem: np.ndarray, per_event: np.ndarray
) -> tuple[float, ...]:
    """(slope, curvature, curvature_sem, curvature_z, nonlinearity) of the mean curve.

    Weights 1/sem^2 if every sem is finite and > 0, else equal weights. per_event:
    (n_events, len(tau)) values; events with a missing value are left out of the sem.
    """
    if not np.all(np.isfinite(mean)):
        return (np.nan,) * 5
    w = 1.0 / sem**2 if np.all(np.isfinite(sem) & (sem > 0)) else np.ones_like(mean)
    center = tau - tau.mean()
    line = _wls_operator(np.column_stack([center, np.ones_like(tau)]), w)
    quad = _wls_operator(np.column_stack([center**2, center, np.ones_like(tau)]), w)
    coef = quad @ mean
    events = per_event[np.all(np.isfinite(per_event), axis=1)]
    c_events = events @ quad[0]
    c_sem = c_events.std(ddof=1) / np.sqrt(c_events.size) if c_events.size >= 2 else np.nan
    rise = np.polyval(coef, center[-1]) - np.polyval(coef, center[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        z = coef[0] / c_sem
        nonlinearity = coef[0] * (tau[-1] - tau[0]) ** 2 / rise
    return (float(line[0] @ mean), 2 * coef[0], 2 * c_sem, float(z), float(nonlinearity))


def _wls_operator(design: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Matrix mapping data y to weighted least-squares coefficients (design @ coef ~ y)."""
    sw = np.sqrt(w)
    return np.linalg.pinv(design * sw[:, None]) * sw[None, :]


def _shape_label(fit: tuple[float, ...], z_min: float, nonlinearity_min: float) -> str:
    """'accelerating', 'decelerating' or 'linear' from (.., curvature_z, nonlinearity)."""
    z, nonlin = fit[3], fit[4]
    # z and nonlinearity come from the same c, so sign(nonlinearity) is the direction
    if not (np.isfinite(z) and np.isfinite(nonlin)):
        return "linear"
    if abs(nonlin) < nonlinearity_min or abs(z) < z_min:
        return "linear"
    return "accelerating" if nonlin > 0 else "decelerating"
