"""Does the run reproduce the paper? One verdict per measure the paper discusses and per
kind of window, from effect sizes with bootstrap intervals, tested in both directions.

Pure functions over per-event windows (stickslip.analysis.effects.Epochs); no I/O. The paper
(Sec. 4.2, the Appendix, the abstract) makes three kinds of claims about the mean before
a slip:

- ``linear``: global measures change (at most) linearly, "no clear change in their
  behaviour almost until the slip starts"; where the paper gives a direction (the
  spring force, y, F_t/F_n, RMN, TP0 and the shear stress grow, Z falls) it is tested.
- ``rises``: the local, time-differential measures and the wall's v_x "start growing
  rapidly" before the onset, from about Delta t = -5, after a slow decrease.
- ``oscillates``: TP1 oscillates after a slip (damped aftershocks: compression waves,
  their period scaling with the bed height).

Each claim has an effect size (docs/events.md, section 3) and is decided by where its
CONFIDENCE interval lies against the paper's effect: *agrees* when the interval lies on
the paper's side of it, *disagrees* when it lies on the other side (the data rule the
paper's effect out), *inconclusive* otherwise, *untestable* when the window cannot hold
the claim. A precursor also has to beat the same statistic at control times (random
stick times not followed by a slip within the window), by the same confidence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from stickslip.analysis.cycles import spectra, spectral_peak
from stickslip.analysis.effects import (
    HINGE_MARGIN,
    N_BOOT,
    Epochs,
    bootstrap_weights,
    interval,
    mean_curves,
    window_effects,
)
from stickslip.measures.registry import Claim, claims

MIN_EVENTS = 20  # fewer events (or control times): inconclusive
HINGE_AT = 0.25  # the paper's rise starts this part of the window before the onset (-5 of 20)
HINGE_BAND = (0.5, 0.125)  # "about -5": the rise may start between these parts (-10 .. -2.5)
LINEAR_TOL = 0.25  # a linear claim tolerates a bend of this part of its change
LINEAR_END = -0.6  # tau_c: a linear claim leaves out the samples after (the "couple of points")
DECREASE_COVER = 0.1  # a window shorter than this part of a cycle cannot show the slow decrease
PERIOD_SPREAD = 2.0  # a wave's period is resolved when its interval spans less than this ratio
WINDOWS = ("fixed", "cycle", "all")  # the kinds of window before onsets; "after" follows slips
VERDICTS = ("agrees", "disagrees", "inconclusive", "untestable")
COLUMNS = ("measure", "window", "paper", "kind", "n_events", "n_controls", "resampled",
           "window_length", "cycle_part", "effect_name", "effect", "effect_lo", "effect_hi",
           "control_effect", "control_lo", "control_hi", "excess_lo", "excess_hi", "hinge",
           "hinge_lo", "hinge_hi", "early_slope", "early_lo", "early_hi", "late_slope", "late_lo",
           "late_hi", "change", "change_lo",
           "change_hi", "late_mean", "ratio_m5", "ratio_m5_lo", "ratio_m5_hi", "n_undefined",
           "period", "period_lo", "period_hi", "decrease", "verdict", "reason")  # fmt: skip
EFFECT_NAMES = {"rises": "doubling", "linear": "bend", "oscillates": "spectral_peak",
                "shown": ""}  # fmt: skip

CLAIMS = claims()  # measure -> what the paper states before a slip (measures.registry)
AFTER_CLAIMS = claims(after=True)  # ... and after one


@dataclass(frozen=True)
class WindowSet:
    """One kind of window: the events' and the control times' values.

    name: 'fixed' (20 tau_c, the clean events), 'cycle' (CYCLE_PART of the mean interval),
    'all' (20 tau_c, every event, as the paper averaged) or 'after' (from each slip's
    end on); length: the window (tau_c); cycle_part: length over the mean interval
    between slips; note: why the window is missing (events None); height: the bed's
    height (d), for the period of the 'after' window."""

    name: str
    events: Epochs | None
    controls: Epochs | None
    length: float
    cycle_part: float = float("nan")
    note: str = ""
    height: float = float("nan")


# ----------------------------------------------------------------------------- statistics


def claim_effects(window: WindowSet, measure: str, claim: Claim,
                  seed: int = 0) -> dict:  # fmt: skip
    """The effect sizes of one claim on one window, with intervals: the columns of its
    verdict row other than the verdict."""
    ev = _span(window.events, claim)
    ctrl = _span(window.controls, claim)
    values = ev.column(measure)
    controls = ctrl.column(measure) if ctrl is not None else np.zeros((0, ev.tau.size))
    out = {"n_events": int(values.shape[0]), "n_controls": int(controls.shape[0]),
           "n_undefined": int(np.sum(~np.isfinite(values)))}  # fmt: skip
    if values.shape[0] < 2:
        return out
    groups = [ev.groups_of(measure)] + ([ctrl.groups_of(measure)] if len(controls) else [])
    weights, resampled = bootstrap_weights(groups, N_BOOT, seed)
    out["resampled"] = resampled
    if claim.kind == "oscillates":
        return out | _oscillation(values, controls, weights, ev.tau)
    at = -HINGE_AT * window.length
    e = window_effects(values, ev.tau, weights[0], at=at)
    c = None
    if len(controls) >= 2:  # departures in the events' scale: the two bends compare
        c = window_effects(controls, ev.tau, weights[1], at=at, scale=e["scale"])
    name = EFFECT_NAMES[claim.kind]
    out |= _estimate("effect", e[name]) | _estimate("hinge", e["hinge"])
    out |= _estimate("change", e["change"]) | _estimate("ratio_m5", e["ratio_m5"])
    out |= _estimate("early", e["early_at"], "early_slope")
    out |= _estimate("late", e["late_at"], "late_slope") | {"late_mean": float(e["late"][0])}
    if c is not None:
        out |= _estimate("control", c[name], "control_effect")
        out["excess_lo"], out["excess_hi"] = interval(e["bend"][1:] - c["bend"][1:])
    return out


def _span(epochs: Epochs | None, claim: Claim) -> Epochs | None:
    """The samples a claim is judged on: before the onset sample (tau < 0), and for a
    linear claim before LINEAR_END; the 'after' window whole."""
    if epochs is None or epochs.tau[-1] > 0:
        return epochs
    last = LINEAR_END if claim.kind == "linear" else -1e-6
    keep = epochs.tau <= last + 1e-9
    if keep.sum() < 2 * HINGE_MARGIN + 1:  # too short to leave them out: all before the onset
        keep = epochs.tau < -1e-6
    return Epochs(epochs.values[:, keep], epochs.tau[keep], epochs.measures, epochs.groups)


def _estimate(prefix: str, samples: np.ndarray, key: str | None = None) -> dict:
    """{key: the estimate (samples[0]), prefix_lo, prefix_hi: its interval}."""
    lo, hi = interval(samples[1:])
    return {key or prefix: float(samples[0]), f"{prefix}_lo": lo, f"{prefix}_hi": hi}


def _oscillation(values, controls, weights, tau) -> dict:
    """TP1's wave after the slips: each resample's periodogram over the background (the
    control times' mean periodogram: no phase locking to a slip), its peak and period."""
    dt = float(np.median(np.diff(tau)))
    if len(controls) < 2:
        return {}
    c_curves = mean_curves(controls, weights[1])
    background = spectra(c_curves[1:], dt)[1].mean(axis=0)
    e = spectral_peak(mean_curves(values, weights[0]), dt, background)
    c = spectral_peak(c_curves, dt, background)
    out = _estimate("effect", e["peak"]) | _estimate("period", e["period"])
    out |= _estimate("control", c["peak"], "control_effect")
    out["excess_lo"], out["excess_hi"] = interval(e["peak"][1:] - c["peak"][1:])
    return out


# ----------------------------------------------------------------------------- verdicts


def judge(claim: Claim, s: dict, window: WindowSet) -> tuple[str, str]:
    """(verdict, reason) of one claim on one window from its `claim_effects`."""
    n, nc = s["n_events"], s.get("n_controls", 0)
    if n < MIN_EVENTS:
        return "inconclusive", f"too few events ({n} < {MIN_EVENTS})"
    if claim.kind == "oscillates":
        return _judge_oscillation(s, window)
    if claim.kind == "linear":
        return _judge_linear(claim, s)
    verdict, reason = _judge_rise(s, window)
    if verdict == "agrees" and nc < MIN_EVENTS:
        return "inconclusive", f"{reason}; too few control times ({nc} < {MIN_EVENTS})"
    return verdict, reason


def _ci(s: dict, key: str) -> str:
    lo = s.get(f"{key}_lo", np.nan)
    hi = s.get(f"{key}_hi", np.nan)
    return f"[{lo:.3g}, {hi:.3g}]"


def _judge_rise(s: dict, window: WindowSet) -> tuple[str, str]:
    band = (-HINGE_BAND[0] * window.length, -HINGE_BAND[1] * window.length)
    at = -HINGE_AT * window.length
    double = (f"late slope {s['effect']:+.2f} {_ci(s, 'effect')} past twice the early one "
              f"at {at:+.3g}")  # fmt: skip
    hinge = f"bends from {s['hinge']:+.3g} {_ci(s, 'hinge')}"
    if s["effect_hi"] < 0:
        return "disagrees", f"{double}: the data rule out a doubling of the slope"
    if s["late_hi"] < 0:
        return "disagrees", f"falls towards the onset (late slope {_ci(s, 'late')})"
    if not s["effect_lo"] > 0:
        return "inconclusive", f"{double}: a doubling of the slope is not resolved"
    if not s["late_lo"] > 0:
        return "inconclusive", (f"{double}, but the late slope's rise is not resolved "
                                f"({_ci(s, 'late')})")  # fmt: skip
    if s["hinge_hi"] < band[0] or s["hinge_lo"] > band[1]:
        return "disagrees", (f"{double}, but it {hinge}, outside [{band[0]:+.3g}, "
                             f"{band[1]:+.3g}]")  # fmt: skip
    control = f"control {s.get('control_effect', np.nan):+.2f} {_ci(s, 'control')}"
    if not s.get("excess_lo", np.nan) > 0:
        return "inconclusive", f"{double}; {hinge}; but not more than at stick times ({control})"
    return "agrees", f"{double}; {hinge}; {control}"


def _judge_linear(claim: Claim, s: dict) -> tuple[str, str]:
    b_lo, b_hi = s["effect_lo"], s["effect_hi"]
    d = claim.direction
    bend = f"bend {s['effect']:+.2f} {_ci(s, 'effect')} of the change"
    if b_lo > LINEAR_TOL or b_hi < -LINEAR_TOL:
        return "disagrees", f"{bend}: more than {LINEAR_TOL:.0%} of it"
    change = f"change {s['change']:+.3g} {_ci(s, 'change')}"
    way = {1: "grows", -1: "falls"}
    along = sorted((d * s["change_lo"], d * s["change_hi"]))  # the change along the paper's
    if d and along[1] < 0:
        return "disagrees", f"{change}: it {way[-d]}, the paper says it {way[d]}"
    linear = -LINEAR_TOL <= b_lo and b_hi <= LINEAR_TOL
    if linear and (not d or along[0] > 0):
        return "agrees", f"{bend}, within {LINEAR_TOL:.0%}; {change}"
    if not linear:
        return "inconclusive", f"{bend}: not resolved against {LINEAR_TOL:.0%}"
    return "inconclusive", f"{bend}; {change}: the trend is not resolved"


def _judge_oscillation(s: dict, window: WindowSet) -> tuple[str, str]:
    if s.get("n_controls", 0) < MIN_EVENTS or "excess_lo" not in s:
        return "inconclusive", f"too few control times ({s.get('n_controls', 0)})"
    peak = f"spectral peak {s['effect']:.3g} {_ci(s, 'effect')} x the background"
    control = f"control {s['control_effect']:.3g} {_ci(s, 'control')}"
    if s["excess_lo"] > 0 and not s["period_hi"] < PERIOD_SPREAD * s["period_lo"]:
        return "inconclusive", (f"{peak}, above the {control}, but its period "
                                f"{s['period']:.3g} {_ci(s, 'period')} tau_c is not resolved "
                                "(a shape locked to the slips, not yet a wave)")  # fmt: skip
    if s["excess_lo"] > 0:
        period = s["period"]
        speed = 2 * window.height / period if np.isfinite(window.height) else np.nan
        return "agrees", (f"{peak}, above the {control}: period {period:.3g} "
                          f"{_ci(s, 'period')} tau_c; a wave crossing the {window.height:.3g}"
                          f" d bed twice would travel at {speed:.2g} d/tau_c; the scaling "
                          "with the height needs a second height")  # fmt: skip
    if s["excess_hi"] < 0:
        return "disagrees", f"{peak}, below the {control}: no wave locked to the slips"
    return "inconclusive", f"{peak}, {control}: not resolved"


def judge_decrease(s: dict, window: WindowSet, claim: Claim) -> str:
    """The 'slow decrease' before the rise, from the early slope: agrees (falls),
    disagrees (grows), inconclusive, untestable (the window covers under DECREASE_COVER
    of a cycle), or '' for claims without it."""
    if claim.kind != "rises" or "decrease" not in claim.paper:
        return ""
    if not window.cycle_part >= DECREASE_COVER:
        return "untestable"
    if "early_lo" not in s or s["n_events"] < MIN_EVENTS:
        return "inconclusive"
    if s["early_hi"] < 0:
        return "agrees"
    if s["early_lo"] > 0:
        return "disagrees"
    return "inconclusive"


# ----------------------------------------------------------------------------- the table


def verdict_table(windows: list[WindowSet], *, seed: int = 0) -> pd.DataFrame:
    """One row per (measure, window): the claims of CLAIMS on every window before onsets,
    those of AFTER_CLAIMS (TP1's oscillation) on the 'after' window (columns: COLUMNS)."""
    rows = []
    for window in windows:
        chosen = AFTER_CLAIMS if window.name == "after" else CLAIMS
        rows += [verdict_row(window, m, claim, seed) for m, claim in chosen.items()]
    return pd.DataFrame(rows).reindex(columns=list(COLUMNS))


def verdict_row(window: WindowSet, measure: str, claim: Claim, seed: int = 0) -> dict:
    """The verdict row of one claim on one window."""
    row = {"measure": measure, "window": window.name, "paper": claim.paper, "kind": claim.kind,
           "window_length": window.length, "cycle_part": window.cycle_part,
           "effect_name": EFFECT_NAMES[claim.kind]}  # fmt: skip
    if claim.kind == "shown":
        return row | {"verdict": "untestable", "reason": "the paper shows it and states "
                      "nothing of it"}  # fmt: skip
    if window.events is None or measure not in window.events.measures:
        note = window.note or f"{measure} is not measured on this window"
        return row | {"n_events": 0, "verdict": "untestable", "reason": note}
    s = claim_effects(window, measure, claim, seed)
    verdict, reason = judge(claim, s, window) if s["n_events"] >= 2 else (
        "inconclusive", f"too few events ({s['n_events']} < {MIN_EVENTS})")  # fmt: skip
    decrease = judge_decrease(s, window, claim)
    if decrease == "untestable":
        reason += (f"; the slow decrease is untestable here: the window is "
                   f"{window.cycle_part:.1%} of a cycle, under {DECREASE_COVER:.0%}")  # fmt: skip
    if s.get("n_undefined"):
        reason += f"; {s['n_undefined']} samples undefined (left out)"
    keep = {k: v for k, v in s.items() if k in COLUMNS}
    return row | keep | {"decrease": decrease, "verdict": verdict, "reason": reason}
