"""Every measure of a frame and of a pair of consecutive frames, in one table.

Rows are samples; pair measures in row t compare frames t and t+1 (the paper's
W2(FN(t), FN(t + tau_c/5))); the last row has NaN for them. Units are reduced: length d,
mass m, time tau_c; forces m d / tau_c^2.

Every column, its unit and meaning: `stickslip.measures.registry` (docs/measures.md).

Persistence is computed once per frame and reused for both pairs the frame belongs to.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.measures.contacts import broken_contacts, coordination, friction_measures
from stickslip.measures.kinematics import energies, speed_stats
from stickslip.measures.networks import (
    MeasureError,
    SystemContacts,
    differential_force_network,
    force_network,
    resolve,
    system_contacts,
)
from stickslip.measures.percolation import percolation_thresholds
from stickslip.measures.registry import COLUMNS
from stickslip.measures.stress import cauchy_stress
from stickslip.measures.topology import persistence, total_persistence, wasserstein
from stickslip.model.frame import Cell, Frame

Diagrams = tuple[np.ndarray, np.ndarray]


def frame_diagrams(
    cell: Cell, frame: Frame, *, sc: SystemContacts | None = None, triangles: bool = True
) -> Diagrams:
    """(PD0, PD1) of the force network FN(t) of the system particles."""
    edges, weights = force_network(cell, frame, sc=sc)
    return persistence(cell.n_system, edges, weights, triangles=triangles)


def frame_measures(
    cell: Cell,
    frame: Frame,
    *,
    sc: SystemContacts | None = None,
    diagrams: Diagrams | None = None,
    triangles: bool = True,
) -> dict[str, float]:
    """The static measures of one frame (every column but the pair measures)."""
    sc = resolve(cell, frame, sc)
    if diagrams is None:
        diagrams = frame_diagrams(cell, frame, sc=sc, triangles=triangles)
    w = frame.wall
    ft_fn, rmn = friction_measures(cell, frame, sc=sc)
    v_mean, v_std = speed_stats(cell, frame)
    ek, ep, ek_ep = energies(cell, frame, sc=sc)
    sxx, sxy, syx, syy = cauchy_stress(cell, frame, sc=sc)
    return {
        "time": float(frame.time), "wall_x": w.x, "wall_y": w.y, "wall_vx": w.vx,
        "wall_ax": w.ax, "spring_force": w.spring_force, "Z": coordination(cell, frame, sc=sc),
        "Ft_Fn": ft_fn, "RMN": rmn, "TP0": total_persistence(diagrams[0]),
        "TP1": total_persistence(diagrams[1]), "v_mean": v_mean, "v_std": v_std,
        "Ek": ek, "Ep": ep, "Ek_Ep": ek_ep, "sxx": sxx, "sxy": sxy, "syx": syx, "syy": syy,
    }  # fmt: skip


def dfn_percolation(
    cell: Cell,
    frame_a: Frame,
    frame_b: Frame,
    *,
    sc_a: SystemContacts | None = None,
    sc_b: SystemContacts | None = None,
) -> tuple[float, float]:
    """(f_plr, f_ptb) of DFN(t); a particle touches a wall if it does at t or t+1.

    Minimum-image x displacements are taken from the positions at t.
    """
    sc_a, sc_b = resolve(cell, frame_a, sc_a), resolve(cell, frame_b, sc_b)
    edges, weights = differential_force_network(cell, frame_a, frame_b, sc_a=sc_a, sc_b=sc_b)
    bottom = np.flatnonzero(sc_a.at_bottom | sc_b.at_bottom)
    top = np.flatnonzero(sc_a.at_top | sc_b.at_top)
    x = frame_a.positions[: cell.n_system, 0]
    return percolation_thresholds(edges, weights, x, cell.box_width, bottom, top)


def pair_measures(
    cell: Cell,
    frame_a: Frame,
    frame_b: Frame,
    *,
    sc_a: SystemContacts | None = None,
    sc_b: SystemContacts | None = None,
    diagrams_a: Diagrams | None = None,
    diagrams_b: Diagrams | None = None,
    triangles: bool = True,
) -> dict[str, float]:
    """The pair measures of frames t (a) and t+1 (b): W2B0, W2B1, f_plr, f_ptb, r_bc, f_bc."""
    sc_a, sc_b = resolve(cell, frame_a, sc_a), resolve(cell, frame_b, sc_b)
    if diagrams_a is None:
        diagrams_a = frame_diagrams(cell, frame_a, sc=sc_a, triangles=triangles)
    if diagrams_b is None:
        diagrams_b = frame_diagrams(cell, frame_b, sc=sc_b, triangles=triangles)
    f_plr, f_ptb = dfn_percolation(cell, frame_a, frame_b, sc_a=sc_a, sc_b=sc_b)
    r_bc, f_bc = broken_contacts(cell, frame_a, frame_b, sc_a=sc_a, sc_b=sc_b)
    return {
        "W2B0": wasserstein(diagrams_a[0], diagrams_b[0]),
        "W2B1": wasserstein(diagrams_a[1], diagrams_b[1]),
        "f_plr": f_plr, "f_ptb": f_ptb, "r_bc": r_bc, "f_bc": f_bc,
    }  # fmt: skip


class MeasureAccumulator:
    """Feed frames one at a time (e.g. from a live simulation); get the table at any time.

    Holds only the previous frame, its contacts and diagrams, plus one row of floats per frame.
    A frame the measures cannot take raises `MeasureError` naming ``source`` (e.g. the run
    file), the frame (``first`` + its position in the stream, and its step) and the contact.
    """

    def __init__(self, cell: Cell, *, triangles: bool = True, source=None, first: int = 0):
        self.cell = cell
        self.triangles = triangles
        self.source, self.first = source, first
        self._rows: list[np.ndarray] = []
        self._prev: tuple[Frame, SystemContacts, Diagrams, dict[str, float]] | None = None

    def __len__(self) -> int:
        return len(self._rows) + (self._prev is not None)

    def add(self, frame: Frame) -> None:
        """Measure `frame`; complete the pair measures of the previous row."""
        try:
            self._add(frame)
        except ValueError as exc:
            where = f"{self.source}: " if self.source is not None else ""
            raise MeasureError(f"{where}frame {self.first + len(self)} (step {frame.step}): "
                               f"{exc}") from exc  # fmt: skip

    def _add(self, frame: Frame) -> None:
        now = measured(self.cell, frame, triangles=self.triangles)
        row = frame_row(self.cell, now)
        if self._prev is not None:
            before, before_row = self._prev
            self._rows.append(as_row(with_pair(self.cell, before_row, before, now)))
        self._prev = (now, row)

    def table(self) -> pd.DataFrame:
        """A DataFrame with `COLUMNS`, one row per frame added (the last without a pair)."""
        rows = list(self._rows)
        if self._prev is not None:
            rows.append(as_row(self._prev[1]))
        data = np.array(rows, dtype=np.float64).reshape(len(rows), len(COLUMNS))
        return pd.DataFrame(data, columns=list(COLUMNS))


# ----------------------------------------------------------------------------- the row builder
# A row of the measure table, the one way every table, the strided rows included, makes
# it: measured(frame), its frame_row, with_pair against the next frame's measured, as_row.


def measured(cell: Cell, frame: Frame, *, triangles: bool = True) -> tuple:
    """What a frame's row and its pair measures need: (frame, contacts, diagrams)."""
    sc = system_contacts(cell, frame)
    return frame, sc, frame_diagrams(cell, frame, sc=sc, triangles=triangles)


def frame_row(cell: Cell, m: tuple) -> dict[str, float]:
    """The frame measures of a `measured` frame, by column name."""
    frame, sc, diagrams = m
    return frame_measures(cell, frame, sc=sc, diagrams=diagrams)


def with_pair(cell: Cell, row: dict[str, float], a: tuple, b: tuple) -> dict[str, float]:
    """`row` (frame a's) completed by the pair measures of frame a against frame b, both
    `measured`."""
    (fa, sa, da), (fb, sb, db) = a, b
    row.update(pair_measures(cell, fa, fb, sc_a=sa, sc_b=sb, diagrams_a=da, diagrams_b=db))
    return row


def as_row(values: dict[str, float]) -> np.ndarray:
    """The COLUMNS row of measures by name (NaN for a missing one)."""
    return np.array([values.get(c, np.nan) for c in COLUMNS], dtype=np.float64)


def measure_table(
    cell: Cell,
    frames: Iterable[Frame],
    *,
    progress: bool = False,
    triangles: bool = True,
    source=None,
    first: int = 0,
) -> pd.DataFrame:
    """Stream `frames` (consecutive samples) through a `MeasureAccumulator`; return its table.

    ``source`` and ``first`` (the number of the first frame) name a frame in errors."""
    acc = MeasureAccumulator(cell, triangles=triangles, source=source, first=first)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc="measures", unit="frame")
    for frame in frames:
        acc.add(frame)
    return acc.table()


def write_table(df: pd.DataFrame, path) -> Path:
    """Write `df` as Parquet (suffix .parquet, pyarrow) or CSV (suffix .csv); return path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        df.to_parquet(path, engine="pyarrow", index=False)
    elif suffix == ".csv":
        df.to_csv(path, index=False)
    else:
        raise ValueError(f"unknown table format {suffix!r}: use .parquet or .csv")
    return path


def warm_up() -> None:
    """Compile (or load from numba's cache) every measure kernel on a tiny frame pair, so
    that a progress bar started afterwards times measuring, not compiling."""
    from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Contacts, Wall

    kind = np.array([SYSTEM] * 4 + [BOTTOM, TOP], dtype=np.int8)
    radii = np.full(6, 0.5)
    cell = Cell(radii, np.ones(6), kind, 4.0, 0.7, 2.0, 1.0)
    pos = np.array([[0.5, 1.0], [1.4, 1.0], [0.9, 1.8], [1.9, 1.8], [0.6, 0.1], [1.2, 2.7]])
    i = np.array([0, 0, 1, 1, 2, 0, 2], np.int32)
    j = np.array([1, 2, 2, 3, 3, 4, 5], np.int32)
    fn = np.array([1.0, 0.8, 0.6, 0.5, 0.7, 0.3, 0.2])
    contacts = Contacts(i, j, fn, 0.1 * fn, kind[j] != SYSTEM)
    wall = Wall(1.2, 2.7, 0.0, 0.0, 0.0, 0.0, 0.1, 1.3)
    frames = [Frame(k, 0.2 * k, pos + 0.01 * k, np.full((6, 2), 1e-3), np.zeros(6), contacts,
                    wall) for k in range(2)]  # fmt: skip
    measure_table(cell, frames)
    # a tiny frame's diagrams have every death 0 (the 1D path): the general W2 matching
    wasserstein([[0.1, 0.5], [0.2, 0.3]], [[0.15, 0.45]])
