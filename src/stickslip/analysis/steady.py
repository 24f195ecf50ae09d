"""Whether a run's counted window is in a steady state: the paper's criterion (Sec. 2)
that the long-time mean of the top wall's y stops drifting, applied also to the spring
force, which rises steadily while a fresh spring is still loading.

A series is steady over a window when its least-squares linear trend, the slope times
the window's length, is no larger than the rms of its fluctuations about that line: a
loading spring's force or a compacting bed's y drift by more than they fluctuate; a
stick-slip saw-tooth or a sliding wall's noise do not.
"""

from __future__ import annotations

import numpy as np


def drift(time, series) -> tuple[float, float]:
    """(trend, noise) of a series over its samples: |slope| x (last - first time) of
    its least-squares line, and the rms of the residuals about it (units of the series).
    NaN samples are left out; (nan, nan) with fewer than three finite ones."""
    t, v = np.asarray(time, float), np.asarray(series, float)
    keep = np.isfinite(t) & np.isfinite(v)
    t, v = t[keep], v[keep]
    if t.size < 3 or np.ptp(t) == 0:
        return float("nan"), float("nan")
    slope, intercept = np.polyfit(t - t[0], v, 1)
    residual = v - (intercept + slope * (t - t[0]))
    return float(abs(slope) * (t[-1] - t[0])), float(np.sqrt(np.mean(residual**2)))


def steady_wall(time, y, spring_force) -> bool:
    """True if neither the wall's y nor the spring force drifts over the window by more
    than it fluctuates (`drift`); False too when either is undefined."""
    for series in (y, spring_force):
        trend, noise = drift(time, series)
        if not trend <= noise:  # NaN: not steady
            return False
    return True
