"""Does the run reproduce the paper? One verdict per measure the paper discusses.

Pure functions over the superposed-epoch statistics (stickslip.events.EpochStats); no
I/O. The paper (Sec. 4.2) makes two kinds of claims about the mean before a slip:

- ``linear``: global measures (spring force, wall y, F_t/F_n, RMN, TP0, TP1, Z, the
  stresses) change at most linearly; "no clear change in their behaviour almost until
  the slip starts" (only a couple of samples right before the onset).
- ``rises``: local, time-differential measures (W2B0, W2B1, f_plr, f_ptb, r_bc, f_bc,
  mean and spread of the particle speed, E_k/E_p) and the wall's v_x and a_x "start
  growing rapidly" before the onset, after a slow decrease (relaxation from the
  previous slip).

Every statistic is computed per event and then averaged, so its standard error is that
of independent events (the samples of one event's window are correlated). The exact
criterion is written in docs/events.md, section 3. Time in tau_c.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stickslip.events import EpochStats, rise_summary
from stickslip.measures.registry import Claim, claims

MIN_EVENTS = 20  # fewer usable events: inconclusive
Z_MIN = 3.0  # significance, in standard errors
EARLY, LATE = -20.0, -0.2  # Delta t of the ratio's two means
FIT = (-20.0, -10.0)  # Delta t range of the straight line fitted to each event
LAST = 1.0  # tau_c before the onset in which a global measure may leave its line
BIN = 1.0  # tau_c: the minimum before the rise is that of 1 tau_c running means
LINEAR_TOL = 0.25  # a line agrees when its departure is below this part of the change
FLAT_TOL = 0.10  # no rise: the rise is below this part of the level
COLUMNS = ("paper", "ratio", "ratio_sem", "change_z", "departs_at", "rise", "rise_sem",
           "rise_from", "shape", "n_events", "verdict", "reason")  # fmt: skip


CLAIMS = claims()  # measure -> what the paper states (stickslip.measures.registry)


# ----------------------------------------------------------------------------- statistics


def _index(delta_t: np.ndarray, t: float) -> int:
    return int(np.argmin(np.abs(delta_t - t)))


def _mean_sem(x: np.ndarray) -> tuple[float, float]:
    """Mean and standard error (ddof=1) over events (NaN sem for fewer than two)."""
    if x.size == 0:
        return float("nan"), float("nan")
    sem = x.std(ddof=1) / np.sqrt(x.size) if x.size >= 2 else float("nan")
    return float(x.mean()), float(sem)


def ratio_or_change(early: np.ndarray, late: np.ndarray) -> dict:
    """late/early of the means with its delta-method SE, and the change late - early in
    units of its SE (paired events). The ratio is NaN, and `ratio_note` says why, when
    the early mean is within Z_MIN SE of zero or the late mean has the other sign."""
    ma, sa = _mean_sem(early)
    mb, _ = _mean_sem(late)
    change, change_sem = _mean_sem(late - early)
    out = {"change_z": change / change_sem if change_sem > 0 else float("nan")}
    if not (ma != 0 and abs(ma) >= Z_MIN * sa):
        return out | {"ratio": np.nan, "ratio_sem": np.nan,
                      "ratio_note": f"early mean within {Z_MIN:g} SE of 0"}  # fmt: skip
    if np.sign(mb) != np.sign(ma):
        return out | {"ratio": np.nan, "ratio_sem": np.nan, "ratio_note": "changes sign"}
    cov = np.cov(early, late, ddof=1) / early.size
    rel = cov[1, 1] / mb**2 + cov[0, 0] / ma**2 - 2 * cov[0, 1] / (ma * mb)
    return out | {"ratio": mb / ma, "ratio_sem": abs(mb / ma) * np.sqrt(max(rel, 0.0)),
                  "ratio_note": ""}  # fmt: skip


def line_departure(values: np.ndarray, delta_t: np.ndarray, fit=FIT) -> tuple[np.ndarray, ...]:
    """Mean and SE over events of each event's departure from the straight line fitted
    (least squares) to that event on `fit`; values: (n_events, len(delta_t))."""
    inside = (delta_t >= fit[0] - 1e-9) & (delta_t <= fit[1] + 1e-9)
    design = np.column_stack([delta_t[inside], np.ones(int(inside.sum()))])
    coef = np.linalg.lstsq(design, values[:, inside].T, rcond=None)[0]  # (2, n)
    dep = values - (np.outer(coef[0], delta_t) + coef[1][:, None])
    n = dep.shape[0]
    mean = dep.mean(axis=0) if n else np.full(delta_t.size, np.nan)
    sem = dep.std(axis=0, ddof=1) / np.sqrt(n) if n >= 2 else np.full(delta_t.size, np.nan)
    return mean, sem


def departs_at(delta_t: np.ndarray, z: np.ndarray, start: float = FIT[1]) -> float:
    """First Delta t of the unbroken run of samples after `start` that ends at the last
    one with |z| > Z_MIN, all on the side of the last; NaN when the last is within."""
    after = np.flatnonzero(delta_t > start + 1e-9)
    if after.size == 0 or not abs(z[after[-1]]) > Z_MIN:
        return float("nan")
    off = np.sign(z[after[-1]]) * z[after] > Z_MIN
    inside = np.flatnonzero(~off)
    first = after[inside[-1] + 1] if inside.size else after[0]
    return float(delta_t[first])


def rise_above_minimum(values: np.ndarray, delta_t: np.ndarray, late: int) -> dict:
    """The rise of the mean from its minimum before `late` (a sample index) to `late`.

    The minimum is that of the BIN-long running mean of the mean curve, its centre at
    least BIN before `late`; per event the rise is the value at `late` minus that
    event's mean over the bin. Returns rise, rise_sem, rise_from (Delta t of the bin's
    centre) and level (the mean over the bin)."""
    dt = float(np.median(np.diff(delta_t)))
    width = max(1, int(round(BIN / dt)))
    kernel = np.ones(width) / width
    running = np.convolve(values.mean(axis=0)[: late + 1], kernel, mode="valid")
    last = late - width - width // 2  # the bin's centre at least BIN before `late`
    if last < 0:
        return {"rise": np.nan, "rise_sem": np.nan, "rise_from": np.nan, "level": np.nan}
    k = int(np.argmin(running[: last + 1]))
    base = values[:, k : k + width].mean(axis=1)
    rise, rise_sem = _mean_sem(values[:, late] - base)
    centre = float(delta_t[k : k + width].mean())
    return {"rise": rise, "rise_sem": rise_sem, "rise_from": centre, "level": float(base.mean())}


def measure_statistics(stats: EpochStats, measure: str) -> dict:
    """Everything the verdict of one measure needs, over its events with a complete
    window from EARLY to LATE."""
    dts = stats.delta_t
    i0, i1 = _index(dts, EARLY), _index(dts, LATE)
    span = slice(i0, i1 + 1)
    values = stats.values[:, span, stats.measures.index(measure)]
    values = values[np.all(np.isfinite(values), axis=1)]
    tau = dts[span]
    out = {"n_events": int(values.shape[0])}
    if values.shape[0] < 2:
        return out
    out |= ratio_or_change(values[:, 0], values[:, -1])
    dep, sem = line_departure(values, tau)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = dep / sem
    j = _index(tau, -LAST)  # where the last tau_c before the onset begins
    out |= {"departs_at": departs_at(tau, z), "z_end": float(z[-1]),
            "dep_end": float(dep[-1]), "dep_end_sem": float(sem[-1]),
            "dep_before_last": float(dep[j]), "dep_before_last_sem": float(sem[j]),
            "change": float(values[:, -1].mean() - values[:, 0].mean())}  # fmt: skip
    return out | rise_above_minimum(values, tau, values.shape[1] - 1)


# ----------------------------------------------------------------------------- verdicts


def judge(claim: Claim, s: dict, min_events: int = MIN_EVENTS) -> tuple[str, str]:
    """(verdict, reason) of one measure from its `measure_statistics`."""
    if s["n_events"] < min_events:
        return "inconclusive", f"too few events ({s['n_events']} < {min_events})"
    return (_judge_linear if claim.kind == "linear" else _judge_rise)(claim, s)


def _judge_linear(claim: Claim, s: dict) -> tuple[str, str]:
    start = s["departs_at"]
    if np.isfinite(start) and start < -LAST - 1e-9:
        side = "above" if s["z_end"] > 0 else "below"
        return "disagrees", (f"leaves the straight line of [{FIT[0]:g}, {FIT[1]:g}] ({side}) "
                             f"from {start:+.1f}, before the last {LAST:g} tau_c")  # fmt: skip
    z = s["change_z"]
    if claim.direction and np.sign(z) == -claim.direction and abs(z) >= Z_MIN:
        return "disagrees", f"changes the other way ({z:+.1f} SE over the window)"
    if not abs(z) >= Z_MIN:
        flat = f"flat within errors ({z:+.1f} SE over the window), no departure"
        if claim.direction:
            return "inconclusive", f"{flat}, but the paper's trend is not resolved"
        return "agrees", flat
    bound = abs(s["dep_before_last"]) + 2 * s["dep_before_last_sem"]
    part = bound / abs(s["change"])
    if part <= LINEAR_TOL:
        return "agrees", (f"linear: departure before the last {LAST:g} tau_c below "
                          f"{part:.0%} of the change ({z:+.1f} SE)")  # fmt: skip
    return "inconclusive", (f"departure before the last {LAST:g} tau_c not resolved "
                            f"(up to {part:.0%} of the change)")  # fmt: skip


def _judge_rise(claim: Claim, s: dict) -> tuple[str, str]:
    rise, rise_sem, z_end = s["rise"], s["rise_sem"], s["z_end"]
    rise_z = rise / rise_sem if rise_sem > 0 else float("nan")
    above = f"rises {rise:.3g} +- {rise_sem:.2g} ({rise_z:.1f} SE) above its minimum at " \
            f"{s['rise_from']:+.1f}"  # fmt: skip
    if rise_z >= Z_MIN and z_end >= Z_MIN:
        return "agrees", f"{above}, above the early line from {s['departs_at']:+.1f}"
    if z_end <= -Z_MIN:
        return "disagrees", f"ends {-z_end:.1f} SE below the straight line of the early window"
    straight = abs(s["dep_end"]) + 2 * s["dep_end_sem"]
    if rise_z >= Z_MIN and straight <= LINEAR_TOL * rise:
        return "disagrees", f"{above}, but along the early straight line (no sharp rise)"
    if rise + 2 * rise_sem <= FLAT_TOL * abs(s["level"]):
        return "disagrees", f"no rise: under {FLAT_TOL:.0%} of its level ({rise_z:.1f} SE)"
    return "inconclusive", f"{above}; {z_end:+.1f} SE off the early line: not resolved"


def verdict_table(stats: EpochStats, *, min_events: int = MIN_EVENTS) -> pd.DataFrame:
    """One row per measure of CLAIMS present in `stats` (columns: COLUMNS, index
    measure): what the paper states, the statistics, and agrees / disagrees /
    inconclusive with the reason."""
    measures = [m for m in CLAIMS if m in stats.measures]
    shapes = _shapes(stats)
    rows = {}
    for m in measures:
        s = measure_statistics(stats, m)
        if s["n_events"] < 2:
            verdict, reason = "inconclusive", f"too few events ({s['n_events']} < {min_events})"
        else:
            verdict, reason = judge(CLAIMS[m], s, min_events)
            if s["ratio_note"]:
                reason += f"; ratio undefined ({s['ratio_note']}): change {s['change_z']:+.1f} SE"
        rows[m] = {"paper": CLAIMS[m].paper, **s, "shape": shapes.get(m, "n/a"),
                   "verdict": verdict, "reason": reason}  # fmt: skip
    table = pd.DataFrame.from_dict(rows, orient="index").reindex(columns=list(COLUMNS))
    table.index.name = "measure"
    return table


def _shapes(stats: EpochStats) -> dict[str, str]:
    if stats.n_used < 2 or stats.values.shape[1] < 6:
        return {}
    return rise_summary(stats)["shape"].to_dict()
