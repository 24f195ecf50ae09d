"""A stickslip run file as LAMMPS text dumps (stickslip.io.lammps, docs/interop.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stickslip.io.lammps.dump import (
    ATOM_COLUMNS,
    CONTACT_COLUMNS,
    EXPORT_TYPES,
    FLOAT_FORMAT,
    normals,
)
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Frame
from stickslip.store import WALL_COLUMNS, open_run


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
    np.savetxt(paths["wall"], table, fmt=["%d"] + [FLOAT_FORMAT] * (len(WALL_COLUMNS) - 1),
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
    np.savetxt(fh, table, fmt=["%d", "%d"] + [FLOAT_FORMAT] * 7)


def _write_contacts(fh, cell: Cell, frame: Frame) -> None:
    c = frame.contacts
    _write_header(fh, cell, frame, "ENTRIES", len(c), CONTACT_COLUMNS.values())
    n, _ = normals(frame.positions, c.i, c.j, cell.box_width)
    table = np.column_stack([c.i + 1, c.j + 1, c.fn * n[:, 0], c.fn * n[:, 1],
                             -c.ft * n[:, 1], c.ft * n[:, 0]])  # fmt: skip
    np.savetxt(fh, table, fmt=["%d", "%d"] + [FLOAT_FORMAT] * 4)
