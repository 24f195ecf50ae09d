"""Reading LAMMPS text dumps: blocks of ``ITEM:`` sections (the format: docs/interop.md)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stickslip.model.errors import StickslipError, StickslipWarning
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, min_image_x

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
FLOAT_FORMAT = "%.17g"  # shortest text that reads back to the same float64


class LammpsFormatError(StickslipError, ValueError):
    """A LAMMPS dump that cannot be read: the message names the file and the line."""


class LammpsImportWarning(StickslipWarning):
    """What the import changed or doubts: clipped normal forces, masses not of disks."""


def format_error(path, line: int, message: str) -> LammpsFormatError:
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
            raise format_error(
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
            raise format_error(self.path, self.n + 1, f"file ends early (expected {what})")
        return text

    def number(self, kind, what: str):
        text = self.need(what)
        try:
            return kind(text.split()[0])
        except (ValueError, IndexError):
            raise format_error(self.path, self.n,
                               f"expected {what}, got {text.strip()!r}") from None  # fmt: skip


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
            raise format_error(lines.path, lines.n,
                               f"expected an 'ITEM:' line, got {text.strip()!r}")  # fmt: skip
        name = text[5:].strip()
        if name.split()[0] == item:
            return _read_table(lines, head, name.split()[1:])
        _read_item(lines, name, item, head)
    if "step" in head:
        raise format_error(lines.path, lines.n + 1, f"file ends early (expected ITEM: {item})")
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
            raise format_error(lines.path, lines.n - 2, "unreadable x box bounds") from None
    elif name.split()[0] in ("ATOMS", "ENTRIES"):
        other = "dump custom (ITEM: ATOMS)" if item == "ATOMS" else "dump local (ITEM: ENTRIES)"
        raise format_error(lines.path, lines.n, f"ITEM: {name.split()[0]}: expected a {other}")
    else:
        lines.need(f"the value of ITEM: {name}")  # e.g. UNITS: one value line


def _read_table(lines: _Lines, head: dict, names: list[str]) -> DumpBlock:
    if "step" not in head or "count" not in head:
        raise format_error(lines.path, lines.n, "table without ITEM: TIMESTEP and ITEM: NUMBER OF")
    header_line = lines.n
    rows = [lines.need(f"{head['count']} table rows") for _ in range(head["count"])]
    data = parse_rows(rows, len(names), lines.path, header_line + 1)
    return DumpBlock(lines.path, head["step"], head["step_line"], head["time"],
                     head["count_line"], head["x_bounds"], names, header_line, data)  # fmt: skip


def parse_rows(rows: list[str], n_columns: int, path: Path, first_line: int) -> np.ndarray:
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
            raise format_error(path, first_line + k,
                               f"expected {n_columns} values, got {len(fields)}")  # fmt: skip
        try:
            [float(v) for v in fields]
        except ValueError:
            raise format_error(path, first_line + k, f"not a number in {row.strip()!r}") from None
    raise format_error(path, first_line, "unreadable table")  # pragma: no cover

def normals(positions, i, j, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals from j to i (minimum image in x) and the centre distances."""
    d = min_image_x(positions[i] - positions[j], width)
    dist = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return d / dist[:, None], dist
