"""The verdict's windows, cut from a run's measure tables (stickslip.analysis.verdict.WindowSet).

- ``fixed``: the paper's 20 tau_c before each onset, events whose window is clear of the
  previous slip; ``all``: the same window over every event, as the paper averaged.
- ``cycle``: CYCLE_PART of the mean interval between slips before each onset (the part
  of the cycle the paper's window covers), from the per-sample table where it fits in
  the measured 20 tau_c, else from the strided rows (one row every `stride` samples).
- ``after``: from each slip's end on, AFTER_PART of the median stick (at most
  AFTER_MAX), from the strided rows: where TP1's aftershock waves would show.

Each comes with control times (stickslip.analysis.cycles.control_onsets): stick times not
followed by a slip within the window, as many as there are events, seeded by the run's
seed. Times in tau_c; docs/events.md, section 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from stickslip.analysis.cycles import control_onsets, phase_epochs, windows_after, windows_before
from stickslip.analysis.effects import Epochs
from stickslip.analysis.epochs import epoch_average
from stickslip.analysis.slips import SlipEvents
from stickslip.analysis.verdict import WindowSet, verdict_table

WINDOW = 20.0  # tau_c before each onset (Sec. 4.2: Delta t = -20 .. 0)
CYCLE_PART = 0.15  # the paper's window: 20 tau_c of its 3e5 x 0.2 / 465 = 129 tau_c cycle
AFTER_PART = 0.5  # of the median stick: the 'after' window
AFTER_MAX = 200.0  # tau_c
MIN_BINS = 11  # samples a hinge or a periodogram needs (stickslip.analysis.effects.HINGE_MARGIN)


def window_samples(dt: float, length: float = WINDOW) -> int:
    """Samples in a window of `length` tau_c at sample spacing dt (tau_c)."""
    return max(4, int(round(length / dt)))


@dataclass(frozen=True)
class RunTables:
    """What the windows of one run are cut from.

    table: the per-sample measure table (with_derived), measured in the WINDOW before
    each onset; controls: the same at the control times `control_at` (None: none
    measured); strided: rows every `stride` samples with a `sample` column (None: none);
    dt: sample spacing (tau_c); realization: its label in an ensemble (None: one run)."""

    events: SlipEvents
    table: pd.DataFrame
    controls: pd.DataFrame | None
    control_at: np.ndarray
    strided: pd.DataFrame | None
    stride: int
    dt: float
    seed: int
    realization: int | None = None


def control_times(events: SlipEvents, dt: float, seed: int) -> np.ndarray:
    """The control times of the fixed window: one per event (docs/events.md, 3)."""
    return control_onsets(events.onsets, events.previous_ends(), events.ends,
                          events.n_samples, window_samples(dt), len(events), seed)  # fmt: skip


@dataclass(frozen=True)
class Lengths:
    """The windows' lengths (tau_c), common to every run of an ensemble."""

    cycle: float
    after: float
    mean_interval: float


def lengths(intervals, sticks) -> Lengths:
    """From the intervals between onsets and the stick durations (end to next onset) of
    every run (tau_c)."""
    intervals = np.asarray(intervals, dtype=float)
    sticks = np.asarray(sticks, dtype=float)
    mean = float(np.nanmean(intervals)) if np.isfinite(intervals).any() else np.nan
    stick = float(np.nanmedian(sticks)) if np.isfinite(sticks).any() else np.nan
    return Lengths(CYCLE_PART * mean, min(AFTER_PART * stick, AFTER_MAX), mean)


def stick_durations(table: pd.DataFrame) -> np.ndarray:
    """Time from each slip's end to the next onset (tau_c), from an events table."""
    sticks = table["onset_time"].to_numpy(float)[1:] - table["end_time"].to_numpy(float)[:-1]
    return sticks[np.isfinite(sticks) & (sticks > 0)]


# ----------------------------------------------------------------------------- one run


def run_epochs(run: RunTables, span: Lengths) -> dict[str, tuple]:
    """{window: (events Epochs, controls Epochs, note)} of one run; None where it cannot
    be cut (the note says why)."""
    n = window_samples(run.dt)
    out = {"fixed": _from_table(run, n, clean=True), "all": _from_table(run, n, clean=False)}
    out["cycle"] = _cycle(run, span, n)
    out["after"] = _after(run, span)
    out["phase"] = _phase(run)
    return out


def _phase(run: RunTables):
    """Cycle-phase epochs (cycles.phase_epochs) of the run's strided rows."""
    if run.strided is None or len(run.events) < 2:
        return None, None, "no strided rows or fewer than two onsets"
    cols = [c for c in _columns(run) if c in run.strided.columns]
    values, centres = phase_epochs(run.strided["sample"].to_numpy(),
                                   run.strided[cols].to_numpy(dtype=float), run.events.onsets)
    return _labelled(values, centres, cols, run.realization), None, ""


def _labelled(values, tau, measures, realization=None) -> Epochs:
    """Epochs of per-event values, every event labelled with the run's realization."""
    groups = None if realization is None else np.full(values.shape[0], realization)
    return Epochs(values, np.asarray(tau, dtype=float), tuple(measures), groups)


def _of_stats(stats, realization=None) -> Epochs:
    return _labelled(stats.values, stats.delta_t, stats.measures, realization)


def _columns(run: RunTables) -> list[str]:
    return [c for c in run.table.columns if c not in ("time", "sample")]


def _from_table(run: RunTables, window: int, clean: bool):
    cols = _columns(run)
    stats = epoch_average(run.table, run.events, window=window, columns=cols,
                          exclude_overlap=clean, dt=run.dt)  # fmt: skip
    events = _of_stats(stats, run.realization)
    controls = None
    if run.controls is not None and len(run.control_at):
        c = epoch_average(run.controls, run.control_at, window=window, columns=cols,
                          exclude_overlap=False, dt=run.dt)  # fmt: skip
        controls = _of_stats(c, run.realization)
    return events, controls, ""


def _cycle(run: RunTables, span: Lengths, measured: int):
    if not np.isfinite(span.cycle):
        return None, None, "no interval between slips: the cycle window is undefined"
    n = int(round(span.cycle / run.dt))
    if n <= measured:
        if n < MIN_BINS:
            return None, None, f"the cycle window ({span.cycle:.3g} tau_c) is too short"
        return _from_table(run, n, clean=True)
    if run.strided is None:
        return None, None, (f"the cycle window ({span.cycle:.3g} tau_c) is longer than the "
                            f"{WINDOW:g} tau_c measured at every sample, and the run has no "
                            "strided measure rows")  # fmt: skip
    bins = max(MIN_BINS, int(round(n / run.stride)))
    width = bins * run.stride
    prev = run.events.previous_ends()
    onsets = run.events.onsets
    clean = (onsets - width >= np.maximum(prev, 0)) & (onsets - width >= 0)
    tau = -(bins - np.arange(bins) - 0.5) * run.stride * run.dt
    ctrl = control_onsets(onsets, prev, run.events.ends, run.events.n_samples, width,
                          int(clean.sum()), run.seed)  # fmt: skip
    return _strided_pair(run, windows_before, onsets[clean], ctrl, bins, tau)


def _after(run: RunTables, span: Lengths):
    if run.strided is None:
        return None, None, "the run has no strided measure rows to follow a slip with"
    if not np.isfinite(span.after):
        return None, None, "no stick between slips: the after window is undefined"
    bins = int(round(span.after / (run.stride * run.dt)))
    if bins < MIN_BINS:
        return None, None, (f"the stick after a slip ({span.after:.3g} tau_c) holds under "
                            f"{MIN_BINS} strided rows")  # fmt: skip
    width = bins * run.stride
    ends = run.events.ends
    nxt = np.append(run.events.onsets[1:], run.events.n_samples)
    ok = (ends >= 0) & (ends + width <= nxt)
    tau = (np.arange(bins) + 0.5) * run.stride * run.dt
    ctrl = control_onsets(run.events.onsets, run.events.previous_ends(), ends,
                          run.events.n_samples, width, int(ok.sum()), run.seed)  # fmt: skip
    return _strided_pair(run, windows_after, ends[ok], ctrl, bins, tau)


def _strided_pair(run: RunTables, cut, anchors, controls, bins: int, tau):
    cols = [c for c in _columns(run) if c in run.strided.columns]
    samples = run.strided["sample"].to_numpy()
    values = run.strided[cols].to_numpy(dtype=float)
    ev = _labelled(cut(samples, values, anchors, bins, run.stride), tau, cols, run.realization)
    ct = _labelled(cut(samples, values, controls, bins, run.stride), tau, cols, run.realization)
    return ev, ct, ""


# ----------------------------------------------------------------------------- pooled


def pooled_verdict(tables, events: list[SlipEvents], heights) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(verdict, phase table) pooled over runs: `tables` yields each run's RunTables in
    turn (one in memory at a time), `events` are their SlipEvents in the same order,
    `heights` their bed heights (d). The window lengths come from every run's events."""
    intervals = np.concatenate([e.table["interval"].to_numpy(float) for e in events])
    sticks = np.concatenate([stick_durations(e.table) for e in events])
    span = lengths(intervals, sticks)
    parts = [run_epochs(t, span) for t in tables]
    heights = np.asarray(heights, dtype=float)
    height = float(np.nanmean(heights)) if np.isfinite(heights).any() else np.nan
    return verdict_table(window_sets(parts, span, height)), phase_table(parts)


def window_sets(parts: list[dict[str, tuple]], span: Lengths, height: float) -> list[WindowSet]:
    """The WindowSets of the verdict from the run_epochs of every run (pooled)."""
    out = []
    for name in ("fixed", "cycle", "all", "after"):
        got = [p[name] for p in parts]
        events = [g[0] for g in got if g[0] is not None]
        note = next((g[2] for g in got if g[0] is None), "")
        length = {"cycle": span.cycle, "after": span.after}.get(name, WINDOW)
        if not events:
            out.append(WindowSet(name, None, None, length, length / span.mean_interval, note))
            continue
        controls = [g[1] for g in got if g[1] is not None]
        out.append(WindowSet(name, Epochs.pooled(events),
                             Epochs.pooled(controls) if controls else None, length,
                             length / span.mean_interval, height=height))  # fmt: skip
    return out


def phase_table(parts: list[dict[str, tuple]]) -> pd.DataFrame:
    """The cycle-phase curves pooled over the runs' cycles: index phase (0 -> 1, the bins'
    centres), columns <measure>_mean, <measure>_sem (over cycles) and n (cycles); empty
    when no run has strided rows."""
    from stickslip.analysis.epochs import nan_mean_sem

    got = [p["phase"][0] for p in parts if p.get("phase", (None,))[0] is not None]
    if not got:
        return pd.DataFrame(index=pd.Index([], name="phase"))
    ep = Epochs.pooled(got)
    mean, sem, n = nan_mean_sem(ep.values)
    cols = {}
    for j, m in enumerate(ep.measures):
        cols[f"{m}_mean"], cols[f"{m}_sem"] = mean[:, j], sem[:, j]
    cols["n"] = n.max(axis=1)
    return pd.DataFrame(cols, index=pd.Index(np.round(ep.tau, 6), name="phase"))
