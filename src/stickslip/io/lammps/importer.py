"""LAMMPS dumps into a stickslip run file (stickslip.io.lammps, docs/interop.md)."""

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

from stickslip.io.lammps.dump import (
    ATOM_COLUMNS,
    CONTACT_COLUMNS,
    DumpBlock,
    LammpsFormatError,
    LammpsImportWarning,
    format_error,
    normals,
    parse_rows,
    read_dump,
)
from stickslip.model.config import Config
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall
from stickslip.store import WALL_COLUMNS, RunWriter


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
        raise format_error(block.path, block.header_line, "duplicate atom ids")
    radii = col["radius"][order]
    masses = _masses(block, columns, radii, order)
    lo, hi = block.x_bounds
    width = float(box_width) if box_width is not None else hi - lo
    if not width > 0:
        raise format_error(block.path, block.header_line, "no x box bounds: pass box_width")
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
        raise format_error(block.path, block.count_line,
                     f"the number of atoms changed from {n} to {len(block.data)}")  # fmt: skip
    col = {f: _atom_column(block, layout.columns, f)
           for f in ("id", "type", "x", "y", "vx", "vy", "omega")}  # fmt: skip
    idx, bad = layout.index(col["id"].astype(np.int64))
    if bad is not None:
        raise format_error(block.path, block.row_line(bad),
                     f"atom id {int(col['id'][bad])} is not in the first frame")  # fmt: skip
    if np.any(layout.types[idx] != col["type"]):
        row = int(np.flatnonzero(layout.types[idx] != col["type"])[0])
        raise format_error(block.path, block.row_line(row), "the atom's type changed")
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
            raise format_error(block.path, block.row_line(bad),
                         f"contact names unknown atom id {int(col[field][bad])}")  # fmt: skip
    force = np.column_stack([col["fx"], col["fy"]])
    if "tx" in col:
        force += np.column_stack([col["tx"], col["ty"]])
    c = Contacts.from_pair_forces(layout.cell, positions, a, b, force)
    return replace(c, fn=clipped.clip(c.fn))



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
    n, _ = normals(positions, contacts.i[on_top], contacts.j[on_top], cell.box_width)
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
            known = " ".join(WALL_COLUMNS)
            raise format_error(path, 1, f"unknown column {name!r} (known: {known})")
    if "step" not in names:
        raise format_error(path, 1, "the header must name a 'step' column")
    rows = [line for line in lines[1:] if line.strip()]
    data = parse_rows(rows, len(names), path, 2)
    steps = data[:, names.index("step")].astype(np.int64)
    if np.any(np.diff(steps) <= 0):
        raise format_error(path, 2 + int(np.flatnonzero(np.diff(steps) <= 0)[0]) + 1,
                     "steps must increase")  # fmt: skip
    return WallTable(path, names, data, {int(s): k for k, s in enumerate(steps)})


def _frames(layout, atoms, contacts_path, contact_columns, dt, clipped) -> Iterator[Frame]:
    """Frames of the two dumps, checked against each other (ax, ay still zero)."""
    contacts = read_dump(contacts_path, "ENTRIES")
    previous: DumpBlock | None = None
    wall_x = None
    for block in atoms:
        if previous is not None and block.step <= previous.step:
            raise format_error(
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
            raise format_error(local.path, local.step_line, f"timestep {local.step} does not match "
                         f"timestep {block.step} at {block.path}:{block.step_line}")  # fmt: skip
        positions, velocities, omega = _atoms(layout, block)
        found = _contacts(layout, local, positions, contact_columns, clipped)
        wall = _derived_wall(layout, positions, velocities, found, wall_x)
        wall_x, previous = wall.x, block
        time = block.time if block.time is not None else block.step * dt
        yield Frame(block.step, time, positions, velocities, omega, found, wall)
    if (extra := next(contacts, None)) is not None:
        raise format_error(extra.path, extra.step_line,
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


