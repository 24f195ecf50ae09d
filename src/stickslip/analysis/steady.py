"""Whether a run's counted window is in a steady state: the paper's criterion (Sec. 2)
that the long-time mean of the top wall's y stops drifting, applied also to the spring
force, which rises steadily while a fresh spring is still loading.

A series drifts over a window when its least-squares linear trend, the slope times the
window's length, exceeds STEADY_FACTOR times the rms of its fluctuations about that
line. A steady stick-slip series is a saw-tooth whose teeth a window cuts anywhere, so
its trend is not zero: on saw-teeth of irregular length (0.5-1.5 x their mean, a random
phase, 200 draws each) the trend is up to 4.6 times the rms with 2 or 3 teeth in the
window, 3.4 with 6, 2.6 with 10 and 1.4 with 30; a spring still loading at k_s v_s, or a
bed still compacting, drifts by tens to hundreds of times its fluctuations.
"""

from __future__ import annotations

import numpy as np

STEADY_FACTOR = 5.0  # a trend above this many rms fluctuations is a drift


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


def steady_wall(time, y, spring_force, factor: float = STEADY_FACTOR) -> bool:
    """True if neither the wall's y nor the spring force drifts over the window by more
    than `factor` times its fluctuations (`drift`); False too when either is undefined."""
    for series in (y, spring_force):
        trend, noise = drift(time, series)
        if not trend <= factor * noise:  # NaN: not steady
            return False
    return True
