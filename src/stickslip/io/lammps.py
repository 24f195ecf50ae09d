"""LAMMPS text dumps to and from the stickslip run file (mapping: docs/interop.md).

Two dumps describe a trajectory, with the same timesteps:

- atoms: ``dump custom`` with (by default) the columns ``id type x y vx vy omegaz radius``
  and optionally ``mass`` (else m = (2 r)^2: area-proportional, small disk d = 1 has m = 1);
- contacts: ``dump local`` with, per pair, both atom ids and the force on the FIRST atom
  split into a normal part (``compute pair/local fx fy``) and a tangential part (the
  p-columns of the granular pair styles), by default ``c_ids[1] c_ids[2] c_pl[1] c_pl[2]
  c_pl[3] c_pl[4]``.

Atom types in ``wall_types = (bottom, top)`` are the wall rows, every other type is a
system particle. Particles are stored system, bottom, top, each by increasing id.
Contacts are keyed by atom ids (LAMMPS reorders local rows between steps), so the row
order is irrelevant; fn and ft are recomputed in stickslip's convention (i < j, n from j
to i, force on i = fn n + ft t, t = (-n_y, n_x)).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, replace
from itertools import chain
from pathlib import Path

import h5py
import numpy as np
import tomli_w

from stickslip.model.config import Config
from stickslip.model.errors import StickslipError, StickslipWarning
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall, min_image_x
from stickslip.store import WALL_COLUMNS, RunWriter, open_run

ATOM_COLUMNS = {
    "id": "id", "type": "type", "x": "x", "y": "y", "vx": "vx", "vy": "vy",
    "omega": "omegaz", "radius": "radius", "mass": "mass",
}  # fmt: skip
OPTIONAL_ATOM_COLUMNS = ("mass",)
CONTACT_COLUMNS = {
    "id1": "c_ids[1]", "id2": "c_ids[2]",  # compute property/local patom1 patom2
    "fx": "c_pl[1]", "fy": "c_pl[2]",  # compute pair/local fx fy: normal force on id1
    "tx": "c_pl[3]", "ty": "c_pl[4]",  # compute pair/local p1 p2: tangential force on id1
}  # fmt: skip
EXPORT_TYPES = {SYSTEM: 1, BOTTOM: 2, TOP: 3}
_FMT = "%.17g"  # shortest text that reads back to the same float64


class LammpsFormatError(StickslipError, ValueError):
    """A LAMMPS dump that cannot be read: the message names the file and the line."""


class LammpsImportWarning(StickslipWarning):
    """What the import changed or doubts: clipped normal forces, masses not of disks."""


def _error(path, line: int, message: str) -> LammpsFormatError:
    return LammpsFormatError(f"{path}:{line}: {message}")


# ----------------------------------------------------------------------------- reading


@dataclass
class DumpBlock:
    """One timestep of a dump: its data table and where each part sits in the file."""

    path: Path
    step: int
    step_line: int
    time: float | None
    count_line: int
    x_bounds: tuple[float, float]
    names: list[str]
    header_line: int
    data: np.ndarray  # (rows, len(names)) float64

    def column(self, name: str, field: str, option: str) -> np.ndarray:
        """The column called ``name`` (error naming the header line if absent)."""
        if name not in self.names:
            raise _error(
                self.path, self.header_line,
                f"missing column {name!r} ({field}); the dump has {' '.join(self.names)} "
                f"(map another name with {option}={{{field!r}: ...}})",
            )  # fmt: skip
        return self.data[:, self.names.index(name)]

    def row_line(self, row: int) -> int:
        return self.header_line + 1 + row


class _Lines:
    """Numbered lines of an open text file."""

    def __init__(self, fh, path: Path):
        self.fh, self.path, self.n = fh, path, 0

    def get(self) -> str | None:
        text = self.fh.readline()
        if text:
            self.n += 1
        return text or None

    def need(self, what: str) -> str:
        text = self.get()
        if text is None:
            raise _error(self.path, self.n + 1, f"file ends early (expected {what})")
        return text

    def number(self, kind, what: str):
        text = self.need(what)
        try:
            return kind(text.split()[0])
        except (ValueError, IndexError):
            raise _error(self.path, self.n, f"expected {what}, got {text.strip()!r}") from None


def read_dump(path, item: str) -> Iterator[DumpBlock]:
    """Blocks of a LAMMPS text dump; ``item`` is ``ATOMS`` (dump custom) or ``ENTRIES``
    (dump local)."""
    path = Path(path)
    try:
        fh = open(path)
    except OSError as exc:
        raise LammpsFormatError(f"{path}: cannot read ({exc.strerror})") from None
    with fh:
        lines = _Lines(fh, path)
        while (block := _read_block(lines, item)) is not None:
            yield block


def _read_block(lines: _Lines, item: str) -> DumpBlock | None:
    head: dict = {"time": None, "x_bounds": (math.nan, math.nan)}
    while (text := lines.get()) is not None:
        if not text.strip():
            continue
        if not text.startswith("ITEM:"):
            raise _error(lines.path, lines.n, f"expected an 'ITEM:' line, got {text.strip()!r}")
        name = text[5:].strip()
        if name.split()[0] == item:
            return _read_table(lines, head, name.split()[1:])
        _read_item(lines, name, item, head)
    if "step" in head:
        raise _error(lines.path, lines.n + 1, f"file ends early (expected ITEM: {item})")
    return None


def _read_item(lines: _Lines, name: str, item: str, head: dict) -> None:
    if name == "TIMESTEP":
        head["step"] = lines.number(int, "a timestep")
        head["step_line"] = lines.n
    elif name == "TIME":
        head["time"] = lines.number(float, "a time")
    elif name.startswith("NUMBER OF"):
        head["count"] = lines.number(int, "a count")
        head["count_line"] = lines.n
    elif name.startswith("BOX BOUNDS"):
        bounds = [lines.need("box bounds").split() for _ in range(3)]
        try:
            head["x_bounds"] = (float(bounds[0][0]), float(bounds[0][1]))
        except (ValueError, IndexError):
            raise _error(lines.path, lines.n - 2, "unreadable x box bounds") from None
    elif name.split()[0] in ("ATOMS", "ENTRIES"):
        other = "dump custom (ITEM: ATOMS)" if item == "ATOMS" else "dump local (ITEM: ENTRIES)"
        raise _error(lines.path, lines.n, f"ITEM: {name.split()[0]}: expected a {other}")
    else:
        lines.need(f"the value of ITEM: {name}")  # e.g. UNITS: one value line


def _read_table(lines: _Lines, head: dict, names: list[str]) -> DumpBlock:
    if "step" not in head or "count" not in head:
        raise _error(lines.path, lines.n, "table without ITEM: TIMESTEP and ITEM: NUMBER OF")
    header_line = lines.n
    rows = [lines.need(f"{head['count']} table rows") for _ in range(head["count"])]
    data = _parse_rows(rows, len(names), lines.path, header_line + 1)
    return DumpBlock(lines.path, head["step"], head["step_line"], head["time"],
                     head["count_line"], head["x_bounds"], names, header_line, data)  # fmt: skip


def _parse_rows(rows: list[str], n_columns: int, path: Path, first_line: int) -> np.ndarray:
    if not rows:
        return np.empty((0, n_columns))
    try:
        data = np.loadtxt(rows, dtype=np.float64, ndmin=2)
        if data.shape == (len(rows), n_columns):
            return data
    except ValueError:
        pass
    for k, row in enumerate(rows):
        fields = row.split()
        if len(fields) != n_columns:
            raise _error(path, first_line + k, f"expected {n_columns} values, got {len(fields)}")
        try:
            [float(v) for v in fields]
        except ValueError:
            raise _error(path, first_line + k, f"not a number in {row.strip()!r}") from None
    raise _error(path, first_line, "unreadable table")  # pragma: no cover


# ----------------------------------------------------------------------------- import


@dataclass(frozen=True)
class _Layout:
    """Particle order of the run: which atom id is which stickslip index."""

    ids: np.ndarray  # (n,) atom id of every index
    types: np.ndarray  # (n,) LAMMPS type of every index
    sorted_ids: np.ndarray
    index_of_sorted: np.ndarray  # index of sorted_ids[k]
    cell: Cell
    columns: Mapping[str, str]

    def index(self, ids: np.ndarray) -> tuple[np.ndarray, int | None]:
        """(indices of ids, first position of an unknown id or None)."""
        pos = np.clip(np.searchsorted(self.sorted_ids, ids), 0, len(self.ids) - 1)
        bad = np.flatnonzero(self.sorted_ids[pos] != ids)
        return self.index_of_sorted[pos], (int(bad[0]) if bad.size else None)


def _layout(block: DumpBlock, columns, wall_types, box_width, physics) -> _Layout:
    col = {f: _atom_column(block, columns, f) for f in columns if f != "mass"}
    ids, types = col["id"].astype(np.int64), col["type"].astype(np.int64)
    kind = np.full(len(ids), SYSTEM, np.int8)
    kind[types == wall_types[0]] = BOTTOM
    kind[types == wall_types[1]] = TOP
    order = np.lexsort((ids, kind))
    if np.unique(ids).size != ids.size:
        raise _error(block.path, block.header_line, "duplicate atom ids")
    radii = col["radius"][order]
    masses = _masses(block, columns, radii, order)
    lo, hi = block.x_bounds
    width = float(box_width) if box_width is not None else hi - lo
    if not width > 0:
        raise _error(block.path, block.header_line, "no x box bounds: pass box_width")
    cell = Cell(radii, masses, kind[order], width, **physics)
    sorted_ids = np.sort(ids)
    index_of_sorted = np.empty(len(ids), np.int64)
    index_of_sorted[np.searchsorted(sorted_ids, ids[order])] = np.arange(len(ids))
    return _Layout(ids[order], types[order], sorted_ids, index_of_sorted, cell, columns)


def _atom_column(block: DumpBlock, columns, field: str) -> np.ndarray:
    return block.column(columns[field], field, "atom_columns")


def _masses(block: DumpBlock, columns, radii: np.ndarray, order: np.ndarray) -> np.ndarray:
    if columns.get("mass") not in block.names:
        return (2 * radii) ** 2
    masses = _atom_column(block, columns, "mass")[order]
    _check_disk_masses(block, radii, masses)
    return masses


def _check_disk_masses(block: DumpBlock, radii: np.ndarray, masses: np.ndarray) -> None:
    """Warn if the masses are not proportional to the disks' areas: LAMMPS's atom_style
    sphere gives a disk a sphere's mass (m ~ r^3) even in 2D."""
    ratio = masses / radii**2
    if np.allclose(ratio, ratio[0], rtol=1e-6, atol=0) or not np.all(ratio > 0):
        return
    slope = np.polyfit(np.log(radii), np.log(masses), 1)[0]
    warnings.warn(
        f"{block.path}:{block.header_line}: masses are not proportional to the disks' "
        f"areas (m / r^2 from {ratio.min():.4g} to {ratio.max():.4g}, m ~ r^{slope:.2f}; "
        "LAMMPS's atom_style sphere gives a sphere's mass): kinetic energies and Ek/Ep "
        "follow these masses; for disks use 'set group all density/disc RHO' in LAMMPS",
        LammpsImportWarning,
        stacklevel=4,
    )


def _atoms(layout: _Layout, block: DumpBlock) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, velocities, omega) of one atoms block in the run's particle order."""
    n = len(layout.ids)
    if len(block.data) != n:
        raise _error(block.path, block.count_line,
                     f"the number of atoms changed from {n} to {len(block.data)}")  # fmt: skip
    col = {f: _atom_column(block, layout.columns, f)
           for f in ("id", "type", "x", "y", "vx", "vy", "omega")}  # fmt: skip
    idx, bad = layout.index(col["id"].astype(np.int64))
    if bad is not None:
        raise _error(block.path, block.row_line(bad),
                     f"atom id {int(col['id'][bad])} is not in the first frame")  # fmt: skip
    if np.any(layout.types[idx] != col["type"]):
        row = int(np.flatnonzero(layout.types[idx] != col["type"])[0])
        raise _error(block.path, block.row_line(row), "the atom's type changed")
    width = layout.cell.box_width
    x = np.mod(col["x"] - block.x_bounds[0] if math.isfinite(block.x_bounds[0]) else col["x"],
               width)  # fmt: skip
    x[x >= width] = 0.0
    positions, velocities, omega = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
    positions[idx] = np.column_stack([x, col["y"]])
    velocities[idx] = np.column_stack([col["vx"], col["vy"]])
    omega[idx] = col["omega"]
    return positions, velocities, omega


@dataclass
class _Clipped:
    """Contacts whose normal force was negative (LAMMPS's dashpot is not clipped)."""

    contacts: int = 0
    frames: int = 0
    smallest: float = 0.0

    def clip(self, fn: np.ndarray) -> np.ndarray:
        """fn with its negative values set to 0, counted."""
        negative = fn < 0
        if negative.any():
            self.contacts += int(negative.sum())
            self.frames += 1
            self.smallest = min(self.smallest, float(fn.min()))
        return np.where(negative, 0.0, fn)

    def warn(self, path, n_frames: int) -> None:
        if self.contacts:
            warnings.warn(
                f"{path}: {self.contacts} contacts in {n_frames} frames with a negative "
                f"normal force ({self.frames} frame{'s' * (self.frames != 1)} with any, "
                f"the smallest {self.smallest:.3g}): "
                "clipped to 0, as stickslip's engine clips its dashpot",
                LammpsImportWarning,
                stacklevel=3,
            )


def _contacts(layout: _Layout, block: DumpBlock, positions, columns, clipped) -> Contacts:
    """The contacts of one local block, keyed by atom ids, in stickslip's convention;
    negative normal forces are clipped to 0 (counted by ``clipped``)."""
    col = {f: block.column(name, f, "contact_columns") for f, name in columns.items() if name}
    a, bad_a = layout.index(col["id1"].astype(np.int64))
    b, bad_b = layout.index(col["id2"].astype(np.int64))
    for bad, field in ((bad_a, "id1"), (bad_b, "id2")):
        if bad is not None:
            raise _error(block.path, block.row_line(bad),
                         f"contact names unknown atom id {int(col[field][bad])}")  # fmt: skip
    force = np.column_stack([col["fx"], col["fy"]])
    if "tx" in col:
        force += np.column_stack([col["tx"], col["ty"]])
    c = Contacts.from_pair_forces(layout.cell, positions, a, b, force)
    return replace(c, fn=clipped.clip(c.fn))


def _normals(positions, i, j, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals from j to i (minimum image in x) and the centre distances."""
    d = min_image_x(positions[i] - positions[j], width)
    dist = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return d / dist[:, None], dist


def _derived_wall(layout: _Layout, positions, velocities, contacts, previous_x) -> Wall:
    """Top-wall state from its particles; ax, ay, the spring force and the anchor are
    completed by `_with_accelerations`.

    x: the first top-wall particle's x, unwrapped across frames; y its y; vx, vy: mean
    top-wall velocity; spring_force so far: minus the x force of the layer on the wall.
    """
    cell = layout.cell
    top = np.flatnonzero(cell.kind == TOP)
    if not top.size:
        return Wall(*([math.nan] * 8))
    x = positions[top[0], 0]
    if previous_x is not None:
        x += cell.box_width * np.round((previous_x - x) / cell.box_width)
    on_top = cell.kind[contacts.j] == TOP
    n, _ = _normals(positions, contacts.i[on_top], contacts.j[on_top], cell.box_width)
    push = float(np.sum(contacts.fn[on_top] * n[:, 0] - contacts.ft[on_top] * n[:, 1]))
    vx, vy = velocities[top].mean(axis=0)
    return Wall(float(x), float(positions[top[0], 1]), float(vx), float(vy), 0.0, 0.0,
                push, math.nan)  # fmt: skip


def _with_accelerations(frames: Iterable[Frame], wall_mass: float, k_s) -> Iterator[Frame]:
    """Complete the derived wall states: ax, ay by central differences of vx, vy in time
    (one-sided at the ends); spring_force = M ax - (x force of the layer on the wall),
    Newton's law for the rigid wall of mass M; anchor = x + spring_force / k_s."""
    frames = iter(frames)
    previous, current = None, next(frames, None)
    while current is not None:
        following = next(frames, None)
        yield _complete(current, previous or current, following or current, wall_mass, k_s)
        previous, current = current, following


def _complete(frame: Frame, before: Frame, after: Frame, wall_mass: float, k_s) -> Frame:
    span = after.time - before.time
    ax = (after.wall.vx - before.wall.vx) / span if span > 0 else 0.0
    ay = (after.wall.vy - before.wall.vy) / span if span > 0 else 0.0
    spring = frame.wall.spring_force + wall_mass * ax
    anchor = frame.wall.x + spring / k_s if k_s else math.nan
    return replace(frame, wall=replace(frame.wall, ax=ax, ay=ay, spring_force=spring,
                                       anchor=anchor))  # fmt: skip


@dataclass(frozen=True)
class WallTable:
    """A text table of the top wall's state by timestep (header: column names)."""

    path: Path
    names: list[str]
    data: np.ndarray
    rows_by_step: dict[int, int]

    @property
    def full(self) -> bool:
        """Every wall column present: each row is a sample (frames at matching steps)."""
        return set(WALL_COLUMNS) <= set(self.names)

    def sample(self, row: int) -> tuple[int, float, dict[str, float]]:
        values = dict(zip(self.names, self.data[row].tolist(), strict=True))
        return int(values.pop("step")), values.pop("time", math.nan), values

    def apply(self, frame: Frame) -> Frame:
        """The frame with the wall (and time) values of its step's row."""
        row = self.rows_by_step.get(frame.step)
        if row is None:
            raise LammpsFormatError(f"{self.path}: no row for timestep {frame.step}")
        _, time, values = self.sample(row)
        time = frame.time if math.isnan(time) else time
        return replace(frame, time=time, wall=replace(frame.wall, **values))


def read_wall_table(path) -> WallTable:
    """Read a wall table: a header line of names (``step`` and any of time, x, y, vx, vy,
    ax, ay, spring_force, anchor; a leading ``#`` is ignored), then one row per timestep."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise LammpsFormatError(f"{path}: cannot read ({exc.strerror})") from None
    names = lines[0].lstrip("#").split() if lines else []
    for name in names:
        if name not in WALL_COLUMNS:
            raise _error(path, 1, f"unknown column {name!r} (known: {' '.join(WALL_COLUMNS)})")
    if "step" not in names:
        raise _error(path, 1, "the header must name a 'step' column")
    rows = [line for line in lines[1:] if line.strip()]
    data = _parse_rows(rows, len(names), path, 2)
    steps = data[:, names.index("step")].astype(np.int64)
    if np.any(np.diff(steps) <= 0):
        raise _error(path, 2 + int(np.flatnonzero(np.diff(steps) <= 0)[0]) + 1,
                     "steps must increase")  # fmt: skip
    return WallTable(path, names, data, {int(s): k for k, s in enumerate(steps)})


def _frames(layout, atoms, contacts_path, contact_columns, dt, clipped) -> Iterator[Frame]:
    """Frames of the two dumps, checked against each other (ax, ay still zero)."""
    contacts = read_dump(contacts_path, "ENTRIES")
    previous: DumpBlock | None = None
    wall_x = None
    for block in atoms:
        if previous is not None and block.step <= previous.step:
            raise _error(
                block.path,
                block.step_line,
                f"timestep {block.step} after {previous.step}: steps must increase",
            )
        local = next(contacts, None)
        if local is None:
            raise LammpsFormatError(
                f"{contacts_path}: ends before timestep {block.step} "
                f"({block.path}:{block.step_line})"
            )
        if local.step != block.step:
            raise _error(local.path, local.step_line, f"timestep {local.step} does not match "
                         f"timestep {block.step} at {block.path}:{block.step_line}")  # fmt: skip
        positions, velocities, omega = _atoms(layout, block)
        found = _contacts(layout, local, positions, contact_columns, clipped)
        wall = _derived_wall(layout, positions, velocities, found, wall_x)
        wall_x, previous = wall.x, block
        time = block.time if block.time is not None else block.step * dt
        yield Frame(block.step, time, positions, velocities, omega, found, wall)
    if (extra := next(contacts, None)) is not None:
        raise _error(extra.path, extra.step_line,
                     f"timestep {extra.step} is not in the atoms dump")  # fmt: skip


class _Sink:
    """A RunWriter that remembers the first and last sample step."""

    def __init__(self, writer: RunWriter):
        self.writer, self.first_step, self.last_step = writer, 0, 0

    @property
    def n_samples(self) -> int:
        return self.writer.n_samples

    def append_sample(self, step: int, time: float, wall: Wall) -> None:
        if not self.writer.n_samples:
            self.first_step = step
        self.last_step = step
        self.writer.append_sample(step, time, wall)

    def append_frame(self, frame: Frame) -> None:
        self.writer.append_frame(frame)


def _write(writer: _Sink, frames: Iterable[Frame], walls: WallTable | None) -> list[int]:
    """Append every sample and frame; return the sample index of every frame."""
    frame_samples = []
    rows = iter(range(len(walls.data))) if walls is not None and walls.full else None
    for frame in frames:
        frame = walls.apply(frame) if walls is not None else frame
        if rows is None:
            writer.append_sample(frame.step, frame.time, frame.wall)
        else:
            _samples_until(writer, walls, rows, frame.step)
        frame_samples.append(writer.n_samples - 1)
        writer.append_frame(frame)
    for row in rows or ():
        step, time, values = walls.sample(row)
        writer.append_sample(step, time, Wall(**values))
    return frame_samples


def _samples_until(writer: _Sink, walls: WallTable, rows, step: int) -> None:
    """Append wall-table samples up to and including timestep ``step``."""
    for row in rows:
        sample_step, time, values = walls.sample(row)
        if sample_step > step:
            break
        writer.append_sample(sample_step, time, Wall(**values))
        if sample_step == step:
            return
    raise LammpsFormatError(f"{walls.path}: no row for timestep {step}")


def _frame_every(frame_samples: list[int]) -> int:
    """k if the frames are samples 0, k, 2k, ... else 1."""
    gaps = np.diff(frame_samples)
    if frame_samples and frame_samples[0] == 0 and gaps.size and np.all(gaps == gaps[0]):
        return int(gaps[0])
    return 1


IMPORT_ENGINE = "LAMMPS dump import"  # what an imported run records as its engine


def import_record(atoms_dump) -> str:
    """The engine record of a run imported from LAMMPS dumps: not our engine's
    fingerprint (the run was not computed by it and is never replayed by it)."""
    return f"{IMPORT_ENGINE} ({Path(atoms_dump).name})"


def import_lammps(
    atoms_dump,
    contacts_dump,
    out_path,
    *,
    box_width: float | None = None,
    wall_types: tuple[int, int] = (2, 3),
    dt: float = 1.0,
    wall_table=None,
    atom_columns: Mapping[str, str] | None = None,
    contact_columns: Mapping[str, str | None] | None = None,
    mu: float | None = None,
    mu_wall: float | None = None,
    k_n: float | None = None,
    k_s: float | None = None,
    wall_mass: float | None = None,
    config: Mapping | None = None,
    overwrite: bool = False,
) -> Path:
    """Convert an atoms dump and a contacts dump (same timesteps) into a run file.

    box_width: periodic x length (default: the dump's x box bounds). wall_types: the
    LAMMPS atom types of the (bottom, top) wall rows. dt: timestep (tau_c) for the time
    of frames without ``ITEM: TIME``. wall_table: optional text table of the wall state
    by step (`read_wall_table`); with every wall column, each row is a sample, else its
    values replace the derived ones at the frames. atom_columns, contact_columns: map
    stickslip fields to other dump column names (defaults `ATOM_COLUMNS`,
    `CONTACT_COLUMNS`; ``{"tx": None, "ty": None}`` reads fx, fy as the total force).
    mu, mu_wall, k_n: the cell's contact parameters (default: `Config`'s). k_s: spring
    constant, for the derived spring anchor; wall_mass: the top wall's mass M (default:
    the sum of its particles' masses) for the derived spring force. config: extra keys
    for the run's config record (e.g. pressure, v_s). Raises LammpsFormatError naming
    the file and line.

    Negative normal forces (LAMMPS's dashpot is not clipped) are clipped to 0, and masses
    not proportional to the disks' areas are kept; both raise a `LammpsImportWarning`.
    """
    defaults = Config()
    physics = {name: float(getattr(defaults, name) if value is None else value)
               for name, value in (("mu", mu), ("mu_wall", mu_wall), ("k_n", k_n))}  # fmt: skip
    atom_cols = ATOM_COLUMNS | dict(atom_columns or {})
    contact_cols = CONTACT_COLUMNS | dict(contact_columns or {})
    walls = read_wall_table(wall_table) if wall_table is not None else None
    atoms = read_dump(atoms_dump, "ATOMS")
    first = next(atoms, None)
    if first is None:
        raise LammpsFormatError(f"{atoms_dump}: no ITEM: ATOMS block")
    layout = _layout(first, atom_cols, wall_types, box_width, physics)
    clipped = _Clipped()
    frames = _frames(layout, chain([first], atoms), contacts_dump, contact_cols, dt, clipped)
    flat = _config_record(layout.cell, dt, config)
    out_path = Path(out_path)
    with RunWriter.create(out_path, layout.cell, tomli_w.dumps(flat), flat, 0,
                          frame_every=1, overwrite=overwrite,
                          engine=import_record(atoms_dump)) as writer:  # fmt: skip
        sink = _Sink(writer)
        mass = wall_mass or float(layout.cell.masses[layout.cell.kind == TOP].sum())
        frame_samples = _write(sink, _with_accelerations(frames, mass, k_s), walls)
        writer.mark_phase("production", sink.first_step, sink.last_step)
    _set_frame_every(out_path, _frame_every(frame_samples))
    clipped.warn(contacts_dump, len(frame_samples))
    return out_path


def _config_record(cell: Cell, dt: float, extra: Mapping | None) -> dict:
    """The run's config record: what the dumps tell, plus the caller's keys."""
    record = {
        "source": "LAMMPS dumps",
        "n_particles": cell.n_system,
        "top_wall_particles": int(np.count_nonzero(cell.kind == TOP)),
        "box_width": cell.box_width,
        "mu": cell.mu,
        "mu_wall": cell.mu_wall,
        "k_n": cell.k_n,
        "dt": float(dt),
    }
    return record | dict(extra or {})


def _set_frame_every(path: Path, every: int) -> None:
    with h5py.File(path, "r+") as h5:
        h5["parameters"].attrs["frame_every"] = np.int64(every)


# ----------------------------------------------------------------------------- export


def export_lammps(run_path, out_prefix) -> dict[str, Path]:
    """Write a run as LAMMPS text dumps that `import_lammps` reads back.

    Files: PREFIX.atoms.dump (``id type x y vx vy omegaz radius mass``; ids are index + 1,
    types system 1, bottom 2, top 3), PREFIX.contacts.dump (`CONTACT_COLUMNS`: ids, the
    normal and the tangential force on the first atom) and PREFIX.wall.txt (every sample's
    wall state). Returns {"atoms": ..., "contacts": ..., "wall": ...}.
    """
    prefix = str(out_prefix)
    kinds = (("atoms", "dump"), ("contacts", "dump"), ("wall", "txt"))
    paths = {name: Path(f"{prefix}.{name}.{ext}") for name, ext in kinds}
    with (
        open_run(run_path) as run,
        open(paths["atoms"], "w") as fa,
        open(paths["contacts"], "w") as fc,
    ):
        cell = run.cell
        types = np.array([EXPORT_TYPES[k] for k in (SYSTEM, BOTTOM, TOP)])[cell.kind]
        for frame in run.frames():
            _write_atoms(fa, cell, frame, types)
            _write_contacts(fc, cell, frame)
        wall = run.wall
        table = np.column_stack([wall[name] for name in WALL_COLUMNS])
    np.savetxt(paths["wall"], table, fmt=["%d"] + [_FMT] * (len(WALL_COLUMNS) - 1),
               header=" ".join(WALL_COLUMNS))  # fmt: skip
    return paths


def _write_header(fh, cell: Cell, frame: Frame, item: str, count: int, names) -> None:
    y, r = frame.positions[:, 1], cell.radii
    fh.write(
        f"ITEM: TIME\n{frame.time!r}\nITEM: TIMESTEP\n{frame.step}\n"
        f"ITEM: NUMBER OF {'ATOMS' if item == 'ATOMS' else 'ENTRIES'}\n{count}\n"
        f"ITEM: BOX BOUNDS pp ff pp\n0 {cell.box_width!r}\n"
        f"{float(np.min(y - r))!r} {float(np.max(y + r))!r}\n-0.5 0.5\n"
        f"ITEM: {item} {' '.join(names)}\n"
    )


def _write_atoms(fh, cell: Cell, frame: Frame, types: np.ndarray) -> None:
    names = [ATOM_COLUMNS[f] for f in ("id", "type", "x", "y", "vx", "vy", "omega", "radius")]
    _write_header(fh, cell, frame, "ATOMS", len(types), [*names, "mass"])
    v = frame.velocities.astype(np.float64)
    table = np.column_stack([np.arange(1, len(types) + 1), types, frame.positions, v,
                             frame.omega.astype(np.float64), cell.radii, cell.masses])  # fmt: skip
    np.savetxt(fh, table, fmt=["%d", "%d"] + [_FMT] * 7)


def _write_contacts(fh, cell: Cell, frame: Frame) -> None:
    c = frame.contacts
    _write_header(fh, cell, frame, "ENTRIES", len(c), CONTACT_COLUMNS.values())
    n, _ = _normals(frame.positions, c.i, c.j, cell.box_width)
    table = np.column_stack([c.i + 1, c.j + 1, c.fn * n[:, 0], c.fn * n[:, 1],
                             -c.ft * n[:, 1], c.ft * n[:, 0]])  # fmt: skip
    np.savetxt(fh, table, fmt=["%d", "%d"] + [_FMT] * 4)
