"""What a report shows, computed before anything is drawn: `RunAnalysis`, the results of a
run or of an ensemble, and `Featured`, the slip shown in detail with the frames its
figures draw (stickslip.present.report renders both and computes nothing).

Times in tau_c.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.epochs import EpochStats, epoch_derivative
from stickslip.analysis.runs import ranking, run_stats, run_verdict, table_rows, with_derived
from stickslip.analysis.slips import SlipEvents
from stickslip.measures.pipeline import frame_diagrams
from stickslip.model.frame import Cell
from stickslip.simulate.replay import frame_source
from stickslip.store import open_run

WALL_SERIES = ("time", "x", "y", "vx", "spring_force")  # what the figures draw of the wall
NETWORK_LEAD = 4.0  # Fig. 4: the networks at t0 - 4 and at t0
ANIMATION_SPAN = (-8.0, 3.0)  # Delta t range of the animation
MAX_ANIMATION_FRAMES = 40


@dataclass(frozen=True)
class Featured:
    """The run whose slip is shown in detail (Figs. 2-5, the animation).

    wall: its WALL_SERIES; table: its measure table (with_derived); row: the onset's row
    in it (None: no slip to show); networks: ((frame, next frame) at t0 - NETWORK_LEAD,
    the same at t0) and diagrams: the persistence diagrams (PD0, PD1) of those two frames,
    both empty when the table's rows are not the run's frames or samples; animation:
    (frame, next frame) pairs over ANIMATION_SPAN (empty unless animated); realization:
    its label in an ensemble."""

    cell: Cell
    wall: dict[str, np.ndarray]
    events: SlipEvents
    table: pd.DataFrame
    row: int | None
    networks: tuple = ()
    diagrams: tuple = ()
    animation: tuple = ()
    realization: int | None = None


@dataclass(frozen=True)
class RunAnalysis:
    """Everything a report shows.

    title: what it is of; facts: a run's headline values (units in docs/report.md; an
    ensemble's come from its realizations); events: the events table as events.csv
    holds it; stats: the superposed-epoch statistics, derivatives their time
    derivatives; ranking:
    runs.ranking; verdict and phase: the verdict table and cycle-phase curves; featured:
    the slip shown in detail (None: none); forecast: a ForecastResult or None;
    realizations: an ensemble's table of realizations (None for one run)."""

    title: str
    facts: dict
    events: pd.DataFrame
    stats: EpochStats
    derivatives: EpochStats
    ranking: pd.DataFrame
    verdict: pd.DataFrame
    phase: pd.DataFrame | None
    featured: Featured | None
    forecast: object | None = None
    realizations: pd.DataFrame | None = None


def analyze_run(run_path, table: pd.DataFrame, events: SlipEvents, *, verdict=None,
                phase=None, forecast=None, animate: bool = True) -> RunAnalysis:  # fmt: skip
    """The RunAnalysis of one run from its measure table and slips; verdict (and phase)
    from runs.run_verdict without control times when not given."""
    table = with_derived(table)
    with open_run(run_path) as run:
        wall = {k: np.asarray(run.wall[k]) for k in WALL_SERIES}
        stats = run_stats(table, events, wall["time"])
        featured = featured_slip(run_path, run, wall, table, events, stats, animate)
        facts = _run_facts(run, wall)
    if verdict is None:
        verdict, phase = run_verdict(run_path, events, table)
    rows = events.table.rename_axis("event").reset_index()
    return RunAnalysis(facts["run_file"], facts, rows, stats, epoch_derivative(stats),
                       ranking(stats), verdict, phase, featured, forecast)  # fmt: skip


def analyze_ensemble(realizations: pd.DataFrame, events: pd.DataFrame, stats: EpochStats,
                     verdict: pd.DataFrame, *, phase=None, featured=None, forecast=None,
                     animate: bool = True) -> RunAnalysis:  # fmt: skip
    """The RunAnalysis of an ensemble: its realizations table, every onset (`events`,
    with `realization`), the pooled statistics and verdict; featured: (index, run path,
    measure table, SlipEvents) of the realization whose slip is shown, or None."""
    shown = None
    if featured is not None:
        index, run_path, table, own_events = featured
        table = with_derived(table)
        with open_run(run_path) as run:
            wall = {k: np.asarray(run.wall[k]) for k in WALL_SERIES}
            own = run_stats(table, own_events, wall["time"])
            shown = featured_slip(run_path, run, wall, table, own_events, own, animate,
                                  realization=index)  # fmt: skip
    return RunAnalysis(f"ensemble of {len(realizations)} realizations", {}, events, stats,
                       epoch_derivative(stats), ranking(stats), verdict, phase, shown,
                       forecast, realizations)  # fmt: skip


def featured_slip(run_path, run, wall, table, events, stats, animate: bool,
                  realization=None) -> Featured:  # fmt: skip
    """The Featured slip of an open run: the first event of the statistics whose slip the
    table covers (featured_row), its frames replayed where the run did not store them."""
    onsets, _ = table_rows(events, wall["time"], table["time"].to_numpy())
    row = featured_row(onsets, stats, len(table))
    networks, diagrams, animation = (), (), ()
    if row is not None and row + 1 < len(table) and len(table) in (run.n_frames, run.n_samples):
        frames = sample_frames(run_path, run, by_sample=len(table) == run.n_samples)
        times = table["time"].to_numpy()
        networks = tuple(tuple(frames(k, k + 2)) for k in network_rows(times, row))
        diagrams = tuple(frame_diagrams(run.cell, frame) for frame, _ in networks)
        if animate:
            animation = animation_pairs(frames, times, row)
    return Featured(run.cell, wall, events, table, row, networks, diagrams, animation,
                    realization)  # fmt: skip


def featured_row(onsets, stats, n_rows: int) -> int | None:
    """Row of the onset shown in detail: the first event used in the statistics whose
    slip is covered by the table, else the first event, else None."""
    used = [int(o) for o in stats.onsets if o + 5 < n_rows]
    if used:
        return used[0]
    return int(onsets[0]) if len(onsets) else None


def network_rows(times: np.ndarray, row: int) -> tuple[int, int]:
    """The rows of Fig. 4's networks: NETWORK_LEAD before the onset, and the onset."""
    early = int(np.clip(np.searchsorted(times, times[row] - NETWORK_LEAD - 1e-9), 0, row))
    return early, row


def animation_pairs(frames, times: np.ndarray, row: int) -> tuple:
    """(frame, next frame) pairs over ANIMATION_SPAN around the onset's row, at most
    MAX_ANIMATION_FRAMES of them (evenly strided)."""
    t0 = times[row]
    lo = int(np.searchsorted(times, t0 + ANIMATION_SPAN[0] - 1e-9))
    hi = int(min(np.searchsorted(times, t0 + ANIMATION_SPAN[1] + 1e-9), len(times) - 1))
    stride = max(1, -(-(hi - lo) // MAX_ANIMATION_FRAMES))
    span = frames(lo, hi + 1)
    return tuple((span[k - lo], span[k - lo + 1]) for k in range(lo, hi, stride))


def sample_frames(run_path, run, *, by_sample: bool):
    """frames(a, b): the frames of table rows a..b-1. Rows are stored frames, or (for a
    table with a row per sample) samples, recomputed exactly by replay when the run did
    not store every sample's frame."""
    if not by_sample:
        return lambda a, b: [run.frame(k) for k in range(a, b)]
    frames = frame_source(run_path)
    return lambda a, b: list(frames(a, b))


def _run_facts(run, wall) -> dict:
    """The headline values of a run: file name, N, Lx (d), p, v_s, duration (tau_c),
    samples and frames."""
    t = wall["time"]
    return {"run_file": Path(run.path).name, "n_system": run.cell.n_system,
            "box_width": run.cell.box_width, "pressure": run.config.get("pressure"),
            "v_s": run.config.get("v_s"), "duration": float(t[-1] - t[0]) if len(t) else 0.0,
            "n_samples": len(t), "n_frames": run.n_frames}  # fmt: skip
