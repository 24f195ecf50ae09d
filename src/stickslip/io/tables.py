"""CSV or Parquet tables of particles, contacts and the wall into a run file (docs/interop.md,
"Tables from other codes and experiments").

Three tables, each CSV or Parquet (told apart by the file's first bytes), one row per
particle per frame, per contact per frame, and per frame:

- particles: ``frame, id, x, y, radius``; optional ``vx, vy, omega, kind, mass`` (kind 0
  system, 1 bottom wall, 2 top wall; default 0; mass default (2 r)^2);
- contacts: ``frame, i, j, fn``; optional ``ft`` (i and j are particle ids, in either order);
- wall (optional): ``time``; optional ``x, y, vx, vy, ax, ay, spring_force, anchor`` and
  ``frame``; one row per frame, in frame order.

Every value is taken as given (no unit conversion). Particles are stored system, bottom,
top, each by increasing id; every frame must list the same particles with the same
radius, kind and mass. A frame's step is its frame number; its time is the wall table's,
else frame x ``dt``. What a table does not give is stored as NaN (velocities, the wall
series, the constants k_n and mu, the time) with a `TableImportWarning` naming the
measures it leaves undefined; ft missing is stored as 0.

A table that cannot be imported raises `TableFormatError` with one line naming the file,
the row (counted from 1 after the header; for CSV also the line) and the column. The run
file is written under a temporary name beside the output and renamed at the end: it is
whole or absent.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip import __version__
from stickslip.model.errors import StickslipError, StickslipWarning
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall
from stickslip.store import WALL_FIELDS, RunFileError, RunWriter
from stickslip.store.checkpoint import atomic_replace

PARTICLE_COLUMNS = ("frame", "id", "x", "y", "radius")
OPTIONAL_PARTICLE_COLUMNS = ("vx", "vy", "omega", "kind", "mass")
CONTACT_COLUMNS = ("frame", "i", "j", "fn")
OPTIONAL_CONTACT_COLUMNS = ("ft",)
WALL_TABLE_COLUMNS = ("time",)
OPTIONAL_WALL_COLUMNS = ("frame", *WALL_FIELDS)
KINDS = {SYSTEM: "system", BOTTOM: "bottom wall", TOP: "top wall"}
IMPORT_ENGINE = "table import"  # what an imported run records as its engine
_PARQUET_MAGIC = b"PAR1"
_EXISTS = "already exists (--force, or overwrite=True, replaces it)"


def _num(value) -> str:
    """A number as Python writes it (shortest exact text), also for numpy scalars."""
    return repr(value.item() if isinstance(value, np.generic) else value)


class TableFormatError(StickslipError, ValueError):
    """A table that cannot be imported: one line naming the file, the row and the column."""


class TableImportWarning(StickslipWarning):
    """What a table does not give, and the measures it leaves undefined; ignored columns."""


# ----------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class Table:
    """One table as read: its columns by name, and where each row sits in the file."""

    path: Path
    frame: pd.DataFrame
    csv: bool  # CSV: a row's line is its row + 1 (the header is line 1)

    def __len__(self) -> int:
        return len(self.frame)

    def where(self, pos: int) -> str:
        """'row R (line L)' (CSV) or 'row R' (Parquet) of the row at position ``pos``
        (``len(self)``: the row after the last)."""
        last = int(self.frame.index[-1]) if len(self.frame) else -1
        row = int(self.frame.index[pos]) + 1 if pos < len(self.frame) else last + 2
        return f"row {row} (line {row + 1})" if self.csv else f"row {row}"

    def error(self, pos: int | None, column: str, message: str) -> TableFormatError:
        """The one-line error at row position ``pos`` (None: the header) of ``column``."""
        if pos is None:
            where = "header (line 1)" if self.csv else "schema"
        else:
            where = self.where(pos)
        return TableFormatError(f"{self.path}: {where}, column '{column}': {message}")

    def has(self, name: str) -> bool:
        return name in self.frame.columns

    def numbers(self, name: str, *, finite: bool = True) -> np.ndarray:
        """Column ``name`` as float64; an error at the first value that is not a number
        (or, with ``finite``, NaN or infinite)."""
        raw = self.frame[name]
        values = pd.to_numeric(raw, errors="coerce")
        bad = np.flatnonzero(values.isna().to_numpy() & raw.notna().to_numpy())
        if bad.size:
            raise self.error(int(bad[0]), name, f"not a number: {str(raw.iloc[bad[0]])!r}")
        data = values.to_numpy(dtype=np.float64, na_value=np.nan)
        if finite:
            bad = np.flatnonzero(~np.isfinite(data))
            if bad.size:
                what = "empty or NaN" if np.isnan(data[bad[0]]) else f"{_num(data[bad[0]])}"
                raise self.error(int(bad[0]), name, f"{what} in a required column")
        return data

    def integers(self, name: str) -> np.ndarray:
        """Column ``name`` as int64; an error at the first value that is not an integer."""
        raw = self.frame[name]
        if pd.api.types.is_integer_dtype(raw.dtype) and not raw.isna().any():
            return raw.to_numpy(dtype=np.int64)
        data = self.numbers(name)
        bad = np.flatnonzero((data != np.round(data)) | (np.abs(data) >= 2.0**53))
        if bad.size:
            raise self.error(int(bad[0]), name, f"not an integer: {_num(data[bad[0]])}")
        return data.astype(np.int64)


def read_table(path, required, optional=()) -> Table:
    """Read a CSV or Parquet table (Parquet if the file starts with its magic bytes)
    that must hold the ``required`` columns; columns in neither list are ignored with a
    `TableImportWarning`. Fully blank CSV lines are skipped (they keep their line)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            parquet = fh.read(4) == _PARQUET_MAGIC
    except OSError as exc:
        raise TableFormatError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        if parquet:
            frame = pd.read_parquet(path).reset_index(drop=True)
        else:
            frame = pd.read_csv(path, skip_blank_lines=False, skipinitialspace=True)
    except (ValueError, OSError, pd.errors.ParserError) as exc:
        kind = "Parquet" if parquet else "CSV"
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise TableFormatError(f"{path}: not a readable {kind} table ({text})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    table = Table(path, frame, not parquet)
    seen = set()
    for name in frame.columns:
        if name in seen:
            raise table.error(None, name, "named twice")
        seen.add(name)
    for name in required:
        if name not in seen:
            raise table.error(None, name, f"missing (the table has {', '.join(frame.columns)}; "
                              f"it needs {', '.join(required)})")  # fmt: skip
    ignored = [c for c in frame.columns if c not in (*required, *optional)]
    if ignored:
        warnings.warn(f"{path}: ignored columns {', '.join(ignored)} (known: "
                      f"{', '.join((*required, *optional))})",
                      TableImportWarning, stacklevel=3)  # fmt: skip
    if table.csv:  # blank lines (every value NaN) keep their row numbers but are dropped
        blank = frame.isna().all(axis=1).to_numpy()
        if blank.any():
            table = Table(path, frame[~blank], True)
    return table


# ----------------------------------------------------------------------------- particles


@dataclass(frozen=True)
class _Particles:
    """The cell and every frame's particle state, in the run's particle order."""

    cell: Cell
    ids: np.ndarray  # (n,) id of every index
    frames: np.ndarray  # (n_frames,) frame numbers, increasing
    positions: np.ndarray  # (n_frames, n, 2)
    velocities: np.ndarray  # (n_frames, n, 2), NaN where the table has none
    omega: np.ndarray  # (n_frames, n)
    columns: tuple[str, ...]  # the table's columns

    def index(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(indices of ids, mask of ids that are no particle's)."""
        return _lookup(self.ids, ids)


def _lookup(particle_ids: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index of each of ids in particle_ids, mask of the ids that are not there)."""
    order = np.argsort(particle_ids, kind="stable")
    sorted_ids = particle_ids[order]
    pos = np.clip(np.searchsorted(sorted_ids, ids), 0, len(sorted_ids) - 1)
    return order[pos], sorted_ids[pos] != ids


def _frame_order(table: Table, frames: np.ndarray) -> np.ndarray:
    """Row positions where each frame starts (an error where the frame number falls)."""
    down = np.flatnonzero(np.diff(frames) < 0)
    if down.size:
        k = int(down[0]) + 1
        raise table.error(k, "frame", f"frame {frames[k]} after frame {frames[k - 1]}: rows "
                          "must come in increasing frame order")  # fmt: skip
    return np.flatnonzero(np.concatenate([[True], np.diff(frames) != 0]))


def _read_particles(path, box_width: float, physics: Mapping[str, float]) -> _Particles:
    table = read_table(path, PARTICLE_COLUMNS, OPTIONAL_PARTICLE_COLUMNS)
    if not len(table):
        raise TableFormatError(f"{table.path}: no rows")
    frame_no = table.integers("frame")
    starts = _frame_order(table, frame_no)
    ids = table.integers("id")
    x, y = table.numbers("x"), table.numbers("y")
    radius = table.numbers("radius")
    kind = table.integers("kind") if table.has("kind") else np.zeros(len(table), np.int64)
    mass = table.numbers("mass") if table.has("mass") else (2 * radius) ** 2
    for name, values, ok, rule in (
        ("radius", radius, radius > 0, "must be > 0"),
        ("kind", kind, np.isin(kind, list(KINDS)), "must be 0 (system), 1 (bottom wall) or 2 "
         "(top wall)"),
        ("mass", mass, mass > 0, "must be > 0"),
    ):  # fmt: skip
        bad = np.flatnonzero(~ok)
        if bad.size and table.has(name):
            raise table.error(int(bad[0]), name, f"{_num(values[bad[0]])} {rule}")

    # the first frame fixes the particles, their order and their radius, kind and mass
    n = int(starts[1]) if len(starts) > 1 else len(table)
    first_ids = ids[:n]
    _no_repeats(table, first_ids, 0, frame_no[0])
    order = np.lexsort((first_ids, kind[:n]))
    if not np.any(kind[:n] == SYSTEM):
        raise table.error(0, "kind", f"frame {frame_no[0]} has no system particle (kind 0)")
    cell = Cell(radius[order], mass[order], kind[order].astype(np.int8), float(box_width),
                **physics)  # fmt: skip
    particle_ids, frames = first_ids[order], frame_no[starts]

    idx, unknown = _lookup(particle_ids, ids)
    if unknown.any():
        k = int(np.flatnonzero(unknown)[0])
        raise table.error(k, "id", f"particle {ids[k]} is not in the first frame "
                          f"({frame_no[0]}): every frame lists the same particles")  # fmt: skip
    frame_pos = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, len(table))))
    _same_set(table, frame_no, ids, idx, frame_pos, starts, particle_ids)
    for name, values, stored in (("radius", radius, cell.radii), ("kind", kind, cell.kind),
                                 ("mass", mass, cell.masses)):  # fmt: skip
        bad = np.flatnonzero(values != stored[idx])
        if bad.size and table.has(name):
            k = int(bad[0])
            raise table.error(k, name, f"particle {ids[k]} has {name} {_num(values[k])} in frame "
                              f"{frame_no[k]}, {_num(stored[idx[k]])} in the first frame "
                              "(a particle's radius, kind and mass stay the same)")  # fmt: skip

    shape = (len(starts), len(first_ids))
    positions = np.empty((*shape, 2))
    x = np.mod(x, box_width)
    x[x >= box_width] = 0.0
    positions[frame_pos, idx] = np.column_stack([x, y])
    velocities = np.full((*shape, 2), np.nan)
    omega = np.full(shape, np.nan)
    for column, name in ((0, "vx"), (1, "vy")):
        if table.has(name):
            velocities[frame_pos, idx, column] = table.numbers(name, finite=False)
    if table.has("omega"):
        omega[frame_pos, idx] = table.numbers("omega", finite=False)
    columns = tuple(table.frame.columns)
    return _Particles(cell, particle_ids, frames, positions, velocities, omega, columns)


def _no_repeats(table: Table, ids: np.ndarray, offset: int, frame: int) -> None:
    """An error at the second row of a particle id listed twice in one frame."""
    _, first = np.unique(ids, return_index=True)
    if first.size != ids.size:
        again = np.setdiff1d(np.arange(ids.size), first)[0]
        earlier = int(np.flatnonzero(ids == ids[again])[0])
        raise table.error(offset + int(again), "id", f"particle {ids[again]} is listed twice "
                          f"in frame {frame} (also {table.where(offset + earlier)})")  # fmt: skip


def _same_set(table, frame_no, ids, idx, frame_pos, starts, particle_ids) -> None:
    """Every frame lists every particle of the first frame exactly once."""
    n = len(particle_ids)
    key = frame_pos * n + idx
    _, first = np.unique(key, return_index=True)
    if first.size != key.size:
        again = int(np.setdiff1d(np.arange(key.size), first)[0])
        f = frame_pos[again]
        _no_repeats(table, ids[starts[f] : again + 1], int(starts[f]), int(frame_no[again]))
    counts = np.bincount(frame_pos, minlength=len(starts))
    short = np.flatnonzero(counts != n)
    if short.size:
        f = int(short[0])
        rows = idx[frame_pos == f]
        missing = particle_ids[np.setdiff1d(np.arange(n), rows)[0]]
        raise table.error(int(starts[f]), "id", f"frame {frame_no[starts[f]]} (from this row) "
                          f"lacks particle {missing} of the first frame: every frame lists "
                          "the same particles")  # fmt: skip


# ----------------------------------------------------------------------------- contacts


def _read_contacts(path, particles: _Particles) -> tuple[list[Contacts], bool]:
    """Every frame's contacts in the run's convention; whether the table has ft."""
    table = read_table(path, CONTACT_COLUMNS, OPTIONAL_CONTACT_COLUMNS)
    n_frames, cell = len(particles.frames), particles.cell
    if not len(table):
        return [_contacts(cell, *(np.empty(0, t) for t in ("i8", "i8", "f8", "f8")))
                for _ in range(n_frames)], table.has("ft")  # fmt: skip
    frame_no = table.integers("frame")
    _frame_order(table, frame_no)
    frame_pos = np.searchsorted(particles.frames, frame_no)
    absent = np.flatnonzero(particles.frames[np.minimum(frame_pos, n_frames - 1)] != frame_no)
    if absent.size:
        k = int(absent[0])
        raise table.error(k, "frame", f"frame {frame_no[k]} is not in the particles table")
    ends = {}
    for name in ("i", "j"):
        ids = table.integers(name)
        idx, unknown = particles.index(ids)
        if unknown.any():
            k = int(np.flatnonzero(unknown)[0])
            raise table.error(k, name, f"particle {ids[k]} is not in the particles table")
        ends[name] = (ids, idx)
    (ids_i, a), (ids_j, b) = ends["i"], ends["j"]
    same = np.flatnonzero(a == b)
    if same.size:
        k = int(same[0])
        raise table.error(k, "j", f"particle {ids_j[k]} in contact with itself")
    fn = table.numbers("fn")
    negative = np.flatnonzero(fn < 0)
    if negative.size:
        k = int(negative[0])
        raise table.error(k, "fn", f"{_num(fn[k])}: a normal force magnitude must be >= 0")
    ft = table.numbers("ft") if table.has("ft") else np.zeros(len(table))
    i, j = np.minimum(a, b), np.maximum(a, b)
    n = len(particles.ids)
    key = (frame_pos * n + i) * n + j
    _, first = np.unique(key, return_index=True)
    if first.size != key.size:
        k = int(np.setdiff1d(np.arange(key.size), first)[0])
        earlier = int(np.flatnonzero(key == key[k])[0])
        raise table.error(k, "i, j", f"contact {ids_i[k]}-{ids_j[k]} in frame {frame_no[k]} "
                          f"repeats {table.where(earlier)}: a pair is listed once per frame, "
                          "as i-j or j-i")  # fmt: skip
    walls = cell.kind[i] != SYSTEM  # i < j: both are wall particles
    if walls.any():
        warnings.warn(f"{table.path}: {int(walls.sum())} contacts between two wall "
                      "particles dropped", TableImportWarning, stacklevel=3)  # fmt: skip
    keep = ~walls
    frame_pos, i, j, fn, ft = frame_pos[keep], i[keep], j[keep], fn[keep], ft[keep]
    order = np.lexsort((j, i, frame_pos))
    bounds = np.searchsorted(frame_pos[order], np.arange(n_frames + 1))
    out = []
    for f in range(n_frames):
        rows = order[bounds[f] : bounds[f + 1]]
        out.append(_contacts(cell, i[rows], j[rows], fn[rows], ft[rows]))
    return out, table.has("ft")


def _contacts(cell: Cell, i, j, fn, ft) -> Contacts:
    return Contacts(i.astype(np.int32), j.astype(np.int32), fn.astype(np.float64),
                    ft.astype(np.float64), cell.kind[j] != SYSTEM)  # fmt: skip


# ----------------------------------------------------------------------------- wall


def _read_wall(path, particles: _Particles) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time, wall fields) of every frame from the wall table (NaN for absent fields)."""
    table = read_table(path, WALL_TABLE_COLUMNS, OPTIONAL_WALL_COLUMNS)
    n_frames = len(particles.frames)
    time = table.numbers("time")
    if len(table) != n_frames:
        pos = min(len(table), n_frames)
        what = (f"{n_frames} frames in the particles table, {len(table)} rows here: one row "
                "per frame, in frame order")  # fmt: skip
        if len(table) > n_frames:
            raise table.error(pos, "time", f"no frame for this row ({what})")
        raise table.error(len(table), "time", f"missing ({what})")
    back = np.flatnonzero(np.diff(time) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise table.error(k, "time", f"time {_num(time[k])} after {_num(time[k - 1])}: times must "
                          "increase")  # fmt: skip
    if table.has("frame"):
        frames = table.integers("frame")
        bad = np.flatnonzero(frames != particles.frames)
        if bad.size:
            k = int(bad[0])
            raise table.error(k, "frame", f"frame {frames[k]} where the particles table's "
                              f"frame number {k + 1} is {particles.frames[k]} (one row per "
                              "frame, in frame order)")  # fmt: skip
    fields = {f: table.numbers(f, finite=False) if table.has(f) else np.full(n_frames, np.nan)
              for f in WALL_FIELDS}  # fmt: skip
    return time, fields


# ----------------------------------------------------------------------------- import


def import_record(paths) -> str:
    """The engine record of a run imported from tables: the importer and its version,
    and the tables' file names (not our engine's fingerprint: the run was not computed
    by it and is never replayed by it)."""
    names = ", ".join(Path(p).name for p in paths if p is not None)
    return f"{IMPORT_ENGINE} {__version__} ({names})"


def import_table(
    particles,
    contacts,
    out_path,
    *,
    box_width: float,
    wall=None,
    dt: float | None = None,
    k_n: float | None = None,
    mu: float | None = None,
    mu_wall: float | None = None,
    config: Mapping | None = None,
    overwrite: bool = False,
) -> Path:
    """Convert a particles table and a contacts table (and a wall table) into a run file.

    box_width: the periodic x length Lx. wall: the wall table, one row per frame in frame
    order; without it the wall series is NaN (per-frame and pair measures work, slip
    detection does not). dt: time per frame number (a frame's time = frame x dt) when
    there is no wall table (else NaN times). k_n (Ep, Ek_Ep), mu (RMN), mu_wall: the
    cell's constants, NaN when not given. config: extra keys for the run's config record
    (e.g. pressure, k_s, v_s). Raises `TableFormatError` naming the file, row and column;
    warns (`TableImportWarning`) of what the tables and options do not give.
    """
    out_path = Path(out_path)
    if out_path.exists() and not overwrite:
        raise RunFileError(f"{out_path}: {_EXISTS}")
    width = _option("box_width", box_width, positive=True)
    dt = None if dt is None else _option("dt", dt, positive=True)
    physics = {name: math.nan if value is None else _option(name, value, positive=name == "k_n")
               for name, value in (("mu", mu), ("mu_wall", mu_wall), ("k_n", k_n))}  # fmt: skip
    p = _read_particles(particles, width, physics)
    found, has_ft = _read_contacts(contacts, p)
    if wall is not None:
        time, fields = _read_wall(wall, p)
    else:
        time = p.frames * (math.nan if dt is None else float(dt))
        fields = {f: np.full(len(p.frames), np.nan) for f in WALL_FIELDS}
    _warn_missing(particles, contacts, wall, p, has_ft, fields, dt, k_n, mu)

    sources = [particles, contacts, wall]
    flat = _config_record(p.cell, sources, dt if wall is None else None, config)
    toml = ("# imported by stickslip import-table: not a stickslip config (what the tables\n"
            "# and options gave is in /parameters/config)\n")  # fmt: skip
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".tmp",
                                    dir=out_path.parent)  # fmt: skip
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with RunWriter.create(tmp, p.cell, toml, flat, 0, frame_every=1, overwrite=True,
                              engine=import_record(sources)) as writer:  # fmt: skip
            for frame in _frames(p, found, time, fields):
                writer.append_sample(frame.step, frame.time, frame.wall)
                writer.append_frame(frame)
            writer.mark_phase("production", int(p.frames[0]), int(p.frames[-1]))
        if out_path.exists() and not overwrite:
            raise RunFileError(f"{out_path}: {_EXISTS}")
        atomic_replace(tmp, out_path)
    finally:
        tmp.unlink(missing_ok=True)
    return out_path


def _option(name: str, value, *, positive: bool) -> float:
    """An option's value as a float: finite and > 0 (``positive``) or >= 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not (math.isfinite(number) and (number > 0 if positive else number >= 0)):
        rule = "a positive number" if positive else "a number >= 0"
        raise StickslipError(f"{name} = {value!r}: must be {rule}")
    return number


def _frames(p: _Particles, contacts, time, fields) -> Iterator[Frame]:
    for f, number in enumerate(p.frames):
        wall = Wall(**{name: float(fields[name][f]) for name in WALL_FIELDS})
        yield Frame(int(number), float(time[f]), p.positions[f], p.velocities[f], p.omega[f],
                    contacts[f], wall)  # fmt: skip


def _warn_missing(particles, contacts, wall, p, has_ft, fields, dt, k_n, mu) -> None:
    """One `TableImportWarning` per thing the import lacks, naming what it leaves undefined."""
    lacks = []
    no_v = [c for c in ("vx", "vy") if c not in p.columns]
    if no_v:
        lacks.append(f"{Path(particles).name} has no {', '.join(no_v)}: velocities NaN, so "
                     "v_mean, v_std, Ek and Ek_Ep are NaN")  # fmt: skip
    if not has_ft:
        lacks.append(
            f"{Path(contacts).name} has no ft: tangential forces stored as 0, so "
            "Ft_Fn and RMN are 0 and the stresses hold the normal forces only"
        )
    if k_n is None:
        lacks.append("no k_n: Ep and Ek_Ep are NaN")
    if mu is None:
        lacks.append("no mu: RMN (mobilized contacts) is undefined")
    if wall is None:
        times = "frame x dt" if dt is not None else "NaN (no dt either)"
        lacks.append(f"no wall table: the wall series is NaN and the times are {times}; "
                     "the measures of frames and pairs work, slip detection (report, "
                     "forecast) cannot run")  # fmt: skip
    else:
        if dt is not None:
            lacks.append(f"dt ignored: {Path(wall).name} gives the times")
        if np.isnan(fields["vx"]).all():
            lacks.append(f"{Path(wall).name} has no vx: slip detection (report, forecast) "
                         "cannot run on it")  # fmt: skip
    for text in lacks:
        warnings.warn(text, TableImportWarning, stacklevel=3)


def _config_record(cell: Cell, sources, dt, extra: Mapping | None) -> dict:
    """The run's config record: what the tables and options tell, plus the caller's keys
    (constants not given are left out: `stickslip info` shows them as unknown)."""
    names = ", ".join(Path(s).name for s in sources if s is not None)
    record = {
        "source": f"tables ({names})",
        "n_particles": cell.n_system,
        "top_wall_particles": int(np.count_nonzero(cell.kind == TOP)),
        "box_width": cell.box_width,
    }
    record |= {k: getattr(cell, k) for k in ("mu", "mu_wall", "k_n")
               if math.isfinite(getattr(cell, k))}  # fmt: skip
    if dt is not None:
        record["dt"] = float(dt)
    return record | dict(extra or {})
