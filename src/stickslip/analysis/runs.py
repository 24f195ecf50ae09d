"""Measures before every slip of a run, by exact replay of the windows that matter, and
their superposed-epoch statistics (means over events, the ranking of the measures).

A run stores its wall series at every sample but (for long runs) few frames. The
superposed-epoch analysis of the paper needs every measure at every sample of the
`window` samples before each slip onset; `measure_windows` recomputes exactly those
frames from the run's snapshots (see stickslip.simulate.replay) and measures them, so the cost
grows with the number of slips, not with the length of the run. A run that stored every
sample's frame and cannot be replayed (made by another engine, such as a LAMMPS run, or
imported) is measured from its stored frames.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from tqdm import tqdm

from stickslip.analysis.epochs import epoch_average
from stickslip.analysis.rise import rise_summary
from stickslip.analysis.slips import SlipDetection, SlipEvents, wall_slips
from stickslip.analysis.windows import RunTables, control_times, pooled_verdict, window_samples
from stickslip.measures import registry
from stickslip.measures.pipeline import COLUMNS, MeasureAccumulator, measure_table, warm_up
from stickslip.model.errors import StickslipError
from stickslip.simulate.replay import frame_source
from stickslip.store import open_run

MIN_MEAN_EVENTS = 2  # events for means with standard errors (a verdict: verdict.MIN_EVENTS)
TABLE_WALL_COLUMNS = {"time": "time", "wall_x": "x", "wall_y": "y", "wall_vx": "vx",
                      "wall_ax": "ax", "spring_force": "spring_force"}  # table -> wall series


def run_events(path, params: SlipDetection | None = None) -> SlipEvents:
    """Slip events of a run, detected from its wall series (Sec. 3.1); a StickslipError
    when it has no wall v_x (a run imported without a wall table)."""
    with open_run(path) as run:
        vx = np.asarray(run.wall["vx"])
        if vx.size and np.isnan(vx).all():
            raise StickslipError(
                f"{path}: no wall vx (NaN at every sample: imported without a wall table "
                "or without its vx column): slip detection needs it; "
                f"'stickslip measures {path}' works without it")  # fmt: skip
        return wall_slips(run.wall, params)


def relaxation_steps(path) -> int | None:
    """Steps the run's relaxation took (relax_max_steps when it was cut there), from its
    phases table; None before the relaxation has ended."""
    with open_run(path) as run:
        relax = [p for p in run.phases if p["name"] == "relax"]
    return int(relax[0]["last_step"] - relax[0]["first_step"]) if relax else None


def wall_table(path) -> pd.DataFrame:
    """A table with every measure column, the wall ones filled at every sample."""
    with open_run(path) as run:
        n = run.n_samples
        table = pd.DataFrame(np.full((n, len(COLUMNS)), np.nan), columns=list(COLUMNS))
        for column, name in TABLE_WALL_COLUMNS.items():
            table[column] = run.wall[name]
    return table


def windows(onsets, window: int, n_samples: int) -> list[tuple[int, int]]:
    """Merged sample ranges [a, b) covering onset - window .. onset + 1 of each onset
    (the extra sample completes the pair measures at the onset)."""
    spans = sorted((max(0, int(o) - window), min(n_samples, int(o) + 2)) for o in onsets)
    merged: list[list[int]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def run_measures(path, *, progress: bool = False) -> pd.DataFrame:
    """The measure table of a run's stored frames (a row per frame; the same table as Dask
    tasks: stickslip.orchestrate.dask.measure_table_dask). For the windows before slips
    of a long run, see `measure_windows`."""
    with open_run(path) as run:
        return measure_table(run.cell, run.frames(), progress=progress, source=path)


def measure_windows(path, onsets, window: int = 100, *, progress: bool = False,
                    triangles: bool = True, aside: bool = False) -> pd.DataFrame:  # fmt: skip
    """Measure table of a run (a row per sample): wall columns everywhere, every network
    measure in the `window` samples before each onset and at the onset (NaN elsewhere).
    aside: measure the later half of the windows in a second process (a spare core)."""
    table = wall_table(path)
    spans = windows(onsets, window, len(table))
    mine, theirs = _halves(spans) if aside else (spans, [])
    bar = tqdm(total=sum(b - a for a, b in spans), desc="  measures", unit="frame",
               disable=not progress, mininterval=1.0)  # fmt: skip
    helper = None
    if theirs:
        from stickslip.simulate.aside import Aside

        helper = Aside(on_progress=bar.update)
        helper.submit("stickslip.analysis.runs:measure_spans", str(path), theirs, triangles,
                      progress=True)  # fmt: skip
    try:
        if progress and spans:
            warm_up()  # compile the measures first: the bar's rate is then the real one
            bar.reset()

        def done(n=1):
            bar.update(n)
            if helper is not None:
                helper.poll()

        parts = measure_spans(path, mine, triangles, done)
        if helper is not None:
            parts += helper.result()
        bar.close()
    finally:
        if helper is not None:
            helper.stop()
    for a, values in parts:
        last = a + len(values) - 1 if a + len(values) < len(table) else a + len(values)
        table.iloc[a:last] = values[: last - a]  # the extra sample's pair measures: unknown
    return table


def measure_spans(path, spans, triangles: bool = True, done=None) -> list:
    """[(a, values)] for each span (a, b) of samples: the measure rows of samples a..b-1
    (`MeasureAccumulator`, table columns), frames replayed or stored. done(1): per frame."""
    frames = frame_source(path)
    with open_run(path) as run:
        cell = run.cell
    parts = []
    for a, b in spans:
        acc = MeasureAccumulator(cell, triangles=triangles, source=path, first=a)
        for frame in frames(a, b):
            acc.add(frame)
            if done is not None:
                done(1)
        parts.append((a, acc.table().to_numpy()))
    return parts


def _halves(spans):
    """The spans split in two runs of consecutive spans with about as many samples each."""
    if len(spans) < 2:
        return spans, []
    sizes = np.cumsum([b - a for a, b in spans])
    cut = min(int(np.searchsorted(sizes, sizes[-1] / 2)) + 1, len(spans) - 1)
    return spans[:cut], spans[cut:]


# ----------------------------------------------------------------------------- statistics


def run_stats(table: pd.DataFrame, events: SlipEvents, wall_time):
    """Superposed-epoch statistics of a run's measure table (`with_derived` applied)."""
    onsets, previous = table_rows(events, wall_time, table["time"].to_numpy())
    return event_stats(table, onsets, previous)


def with_derived(table: pd.DataFrame) -> pd.DataFrame:
    """The table plus the moduli of the shear stresses plotted in the appendix; f_bc
    undefined (NaN) where no contact broke (r_bc = 0), also in tables measured before it
    was (they hold 0 there)."""
    table = table.reset_index(drop=True)
    extra = {name: table[c].abs() for name, c in registry.MODULI.items() if c in table.columns}
    if "f_bc" in table.columns and "r_bc" in table.columns:
        extra["f_bc"] = table["f_bc"].where(table["r_bc"] != 0)
    return table.assign(**extra)


def table_rows(events: SlipEvents, wall_time, table_time) -> tuple[np.ndarray, np.ndarray]:
    """Onsets and previous-slip ends of the events as table rows: the first row at or after
    the sample's time (the same index when every sample is a frame); -1 stays -1, an end
    past the wall series maps past the table."""

    def rows(idx):
        idx = np.asarray(idx, dtype=np.int64)
        inside = (idx >= 0) & (idx < len(wall_time))
        t = np.asarray(wall_time)[np.clip(idx, 0, len(wall_time) - 1)]
        r = np.clip(np.searchsorted(table_time, t - 1e-9), 0, max(len(table_time) - 1, 0))
        return np.where(inside, r, np.where(idx < 0, idx, len(table_time)))

    return rows(events.onsets), rows(events.previous_ends())


def event_stats(table: pd.DataFrame, onsets, previous):
    """Superposed-epoch statistics over the WINDOW before each onset, all measures."""
    dt = sample_spacing(table["time"].to_numpy())
    return epoch_average(table, onsets, window=window_samples(dt), previous_ends=previous,
                         dt=dt)  # fmt: skip


def sample_spacing(time) -> float:
    """The spacing of a series' samples (tau_c): the median step, 0.2 for fewer than two."""
    time = np.asarray(time, dtype=float)
    return float(np.median(np.diff(time))) if time.size > 1 else 0.2


# ----------------------------------------------------------------------------- verdict inputs


def run_seed(path) -> int:
    """The seed of the config a run file was made with (0 when it records none)."""
    import tomllib

    with open_run(path) as run:
        return int(tomllib.loads(run.config_toml or "").get("seed", 0))


def bed_height(path) -> float:
    """The bed's height (d): the top wall's particles above the bottom wall's, their
    mean y in the run's first stored frame (NaN without one)."""
    from stickslip.model.frame import BOTTOM, TOP

    with open_run(path) as run:
        if run.n_frames == 0:
            return float("nan")
        kind, y = run.cell.kind, run.frame(0).positions[:, 1]
    return float(y[kind == TOP].mean() - y[kind == BOTTOM].mean())


def run_spacing(path) -> tuple[int, float]:
    """(samples, their spacing in tau_c) of a run's wall series."""
    with open_run(path) as run:
        return run.n_samples, sample_spacing(run.wall["time"])


def run_control_times(path, events: SlipEvents) -> np.ndarray:
    """The control times of a run (windows.control_times, seeded by its config's seed)."""
    return control_times(events, run_spacing(path)[1], run_seed(path))


def control_measures(path, events: SlipEvents, *, at=None, progress: bool = False,
                     aside: bool = False) -> tuple[np.ndarray, pd.DataFrame]:  # fmt: skip
    """The control times of a run (`at`, default run_control_times) and the measure
    table of the WINDOW before each (measure_windows)."""
    at = run_control_times(path, events) if at is None else at
    window = window_samples(run_spacing(path)[1])
    return at, measure_windows(path, at, window, progress=progress, aside=aside)


def strided_rows(path, stride: int, cache=None) -> pd.DataFrame | None:
    """The run's strided measure rows where they are at hand without replay: the
    forecast's cached table `cache` (Parquet), else the rows recorded in production;
    None otherwise."""
    import tomllib
    from pathlib import Path

    from stickslip.measures.strided import recorded_rows
    from stickslip.model.config import from_dict

    if cache is not None and Path(cache).exists():
        try:
            return pd.read_parquet(cache)
        except Exception:  # noqa: BLE001 (pyarrow raises many kinds on a damaged file)
            pass
    with open_run(path) as run:
        text, n = run.config_toml, run.n_samples
    try:
        config = from_dict(tomllib.loads(text), source=str(path)).to_dict()
    except (ValueError, StickslipError):  # not our config (an imported run): no rows
        return None
    return recorded_rows(path, int(stride), config, n)


def run_tables(path, events: SlipEvents, table: pd.DataFrame, controls=None, strided=None,
               stride: int = 10, realization: int | None = None) -> RunTables:  # fmt: skip
    """What the verdict's windows of one run are cut from (stickslip.analysis.windows.RunTables).
    controls: (control times, their measure table) or None; strided: rows or None."""
    at, ctrl = controls if controls is not None else (np.zeros(0, np.int64), None)
    n, dt = run_spacing(path)
    derived = None if strided is None or len(table) != n else with_derived(strided)
    return RunTables(events, with_derived(table), None if ctrl is None else with_derived(ctrl),
                     at, derived, int(stride), dt, run_seed(path), realization)  # fmt: skip


def ranking(stats) -> pd.DataFrame:
    """rise_summary of the paper's measures, group added, ranked by |log ratio|."""
    measures = [m.name for m in registry.precursors() if m.name in stats.measures]
    columns = [
        "rank",
        "group",
        "early_mean",
        "late_mean",
        "ratio",
        "ratio_sem",
        "shape",
        "nonlinearity",
        "curvature_z",
        "slope",
        "curvature",
        "curvature_sem",
    ]
    if stats.n_used < MIN_MEAN_EVENTS or not measures:
        return pd.DataFrame(columns=columns, index=pd.Index([], name="measure"))
    rise = rise_summary(stats).loc[measures]
    ratio = rise["ratio"].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.abs(np.log(np.abs(ratio)))
    rise = rise.assign(group=[registry.group_of(m) for m in measures], _score=score)
    rise = rise.sort_values("_score", ascending=False, na_position="last")
    rise["rank"] = np.arange(1, len(rise) + 1)
    return rise[columns]


def run_verdict(path, events: SlipEvents, table: pd.DataFrame, controls=None,
                strided=None, stride: int = 10) -> tuple[pd.DataFrame, pd.DataFrame]:  # fmt: skip
    """(verdict, phase) of one run: the verdict table (stickslip.analysis.verdict) on every window
    it supports and the cycle-phase curves (windows.phase_table); controls and strided
    as `run_tables`."""
    tables = run_tables(path, events, table, controls, strided, stride)
    return pooled_verdict([tables], [events], [bed_height(path)])
