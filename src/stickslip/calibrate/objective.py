"""Slip statistics of a trial and their distance to the targets (docs/calibration.md).

The events are those of `stickslip.analysis.slips.detect_slips` (the paper's rule of Sec. 3.1);
a trial's runs (one per seed) are pooled: every slip of every run counts once.
Units: time tau_c, velocity d / tau_c, force m d / tau_c^2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from stickslip.analysis.slips import SlipEvents
from stickslip.calibrate.spec import Target

EVENT_FIELDS = ("peak_vx", "force_drop", "duration", "y_jump")
D_MAX = 10.0  # distance of an undefined statistic, and the largest any distance counts
RATE_UNIT = 1e4  # the rate is counted per 1e4 tau_c


def run_record(events: SlipEvents, counted: float, sticking: float = math.nan) -> dict:
    """What one run contributes to its trial's statistics: slips, counted tau_c, v_f, the
    fraction of its stick samples at rest (analysis.slips.sticking_fraction) and the
    per-event columns the statistics need (lists, NaN for slips that never end)."""
    record = {"slips": len(events), "counted": float(counted), "v_fine": float(events.v_fine),
              "sticking": float(sticking)}  # fmt: skip
    return record | {f: events.table[f].astype(float).tolist() for f in EVENT_FIELDS}


def _nan_stat(values: np.ndarray, reduce) -> float:
    finite = values[np.isfinite(values)]
    return float(reduce(finite)) if finite.size else math.nan


def statistics(runs: Sequence[Mapping]) -> dict:
    """The pooled statistics of runs (run_record dicts), NaN where undefined:

    rate: slips per 1e4 tau_c counted; peak_vx: median peak v_x of the slips; v_fine: mean
    over runs of v_f; force_drop, duration: means over the slips that ended;
    y_jump_fraction: fraction of the ended slips whose wall ends higher (y jump > 0);
    sticking: mean over runs of the fraction of stick samples with the wall at rest
    (records made before it: NaN).
    """
    pooled = {f: np.concatenate([np.asarray(r[f], float) for r in runs]) for f in EVENT_FIELDS}
    jumps = pooled["y_jump"][np.isfinite(pooled["y_jump"])]
    counted = sum(r["counted"] for r in runs)
    return {
        "rate": RATE_UNIT * sum(r["slips"] for r in runs) / counted,
        "peak_vx": _nan_stat(pooled["peak_vx"], np.median),
        "v_fine": _nan_stat(np.array([r["v_fine"] for r in runs], float), np.mean),
        "force_drop": _nan_stat(pooled["force_drop"], np.mean),
        "duration": _nan_stat(pooled["duration"], np.mean),
        "y_jump_fraction": float(np.mean(jumps > 0)) if jumps.size else math.nan,
        "sticking": _nan_stat(np.array([r.get("sticking", math.nan) for r in runs], float),
                              np.mean),  # fmt: skip
    }


def distance(target: Target, value: float) -> float:
    """Signed distance of a statistic to its target, in units of the target's scale:
    ln(value / target) / ln(scale) for log statistics, (value - target) / scale for
    linear ones; clipped to +-D_MAX. Undefined (NaN): +D_MAX; zero or negative for a log
    statistic (no slips: rate 0): -D_MAX."""
    if not math.isfinite(value):
        return D_MAX
    if target.log:
        if value <= 0:
            return -D_MAX
        d = math.log(value / target.value) / math.log(target.scale)
    else:
        d = (value - target.value) / target.scale
    return max(-D_MAX, min(D_MAX, d))


def objective(targets: Sequence[Target], stats: Mapping[str, float]) -> tuple[float, dict]:
    """(sqrt(mean of squared distances) over the targets, the signed distances). It lies
    in [0, D_MAX]; a trial without slips scores D_MAX on every slip statistic."""
    d = {t.name: distance(t, stats[t.name]) for t in targets}
    return math.sqrt(sum(v * v for v in d.values()) / len(d)), d

