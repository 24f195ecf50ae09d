"""How much of a run file is intact: its superblock, the rows of each dataset stored
within the file, checksums, and errors as one line (docs/file-format.md).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from stickslip.store.h5check import (
    HDF5FileError,
    Superblock,
    bounded_retries,
    open_file,
    read_superblock,
)
from stickslip.store.layout import (
    CONTACT_DTYPES,
    READ_CACHE,
    SERIES,
    WALL_COLUMNS,
    DamagedRunError,
    RunFileError,
    UnreadableRunError,
    dataset_key,
)

ENDLESS = "reading its header does not finish: HDF5's global heap"


def heap_is_free(h5) -> bool:
    """True for a file of format version 2 or later, whose text `text_array` keeps out of
    HDF5's global heap (files of version 1 keep it there: reading them is tried in a
    subprocess first)."""
    return int(h5.attrs.get("format_version", 0)) >= 2


def stored_counts(ds: Mapping[str, h5py.Dataset], rows: Mapping[str, int] | None = None):
    """(n_samples, n_frames) that are complete in every dataset (safe under SWMR).

    ``rows``: how many leading rows of each dataset to trust (default: all it has).
    """
    rows = rows or {k: d.shape[0] for k, d in ds.items()}
    n_samples = min(rows[f"wall/{c}"] for c in WALL_COLUMNS)
    per_frame = [n for k, n in rows.items() if k.startswith("frames/")]
    n_frames = max(0, min(*per_frame, rows["contacts/offsets"] - 1))
    n_contacts = min(rows[f"contacts/{c}"] for c in CONTACT_DTYPES)
    if n_frames > 0 and ds["contacts/offsets"][n_frames] > n_contacts:
        offsets = ds["contacts/offsets"][: n_frames + 1]
        n_frames = int(np.searchsorted(offsets, n_contacts, side="right")) - 1
    if n_frames > 0 and ds["frames/sample"][n_frames - 1] >= n_samples:  # wall cut shorter
        n_frames = int(np.searchsorted(ds["frames/sample"][:n_frames], n_samples))
    return n_samples, n_frames


# HDF5 errors as h5py raises them (KeyError: an object that cannot be opened;
# UnicodeDecodeError: damaged text)
HDF5_ERRORS = (OSError, RuntimeError, KeyError, UnicodeDecodeError)
RETRY_PAUSES = (0.001, 0.004, 0.016, 0.064)  # seconds, in a file a writer has open


def stored_within(ds: h5py.Dataset, row: int, size: int) -> bool:
    """True if the chunk holding ``row`` (or the contiguous data) lies in ``size`` bytes."""
    if ds.chunks is None:
        offset = ds.id.get_offset()
        return offset is not None and offset + ds.id.get_storage_size() <= size
    info = ds.id.get_chunk_info_by_coord((row,) + (0,) * (ds.ndim - 1))
    return info.byte_offset is not None and info.byte_offset + info.size <= size


def intact_rows(h5, name: str, size: int, verify: bool) -> int:
    """Leading rows of dataset ``name`` stored within the first ``size`` bytes of the file
    (and, with ``verify``, read back without error: checksums, chunk index)."""
    try:
        ds = h5[name]
        n, step = ds.shape[0], (ds.chunks or ds.shape)[0]
        for row in range(0, n, max(step, 1)):
            if not stored_within(ds, row, size):
                return row
            if verify:
                try:
                    ds[row : row + step]
                except HDF5_ERRORS:
                    return row
        return n
    except HDF5_ERRORS:
        return 0


def intact_counts(h5, size: int, verify: bool) -> tuple[int, int]:
    """(n_samples, n_frames) whose every byte is in the file (and reads, with verify)."""
    ds, rows = {}, {}
    for name in SERIES:
        rows[dataset_key(name)] = intact_rows(h5, name, size, verify)
        ds[dataset_key(name)] = h5[name] if rows[dataset_key(name)] else None
    try:
        return stored_counts(ds, rows)
    except HDF5_ERRORS:
        return 0, 0


def recorded_totals(h5) -> tuple[int, int] | None:
    """(samples, frames) the datasets' shapes promise, or None if they cannot be read."""
    try:
        rows = {dataset_key(name): h5[name].shape[0] for name in SERIES}
    except HDF5_ERRORS:
        return None
    per_frame = [n for k, n in rows.items() if k.startswith("frames/")]
    n_frames = min(*per_frame, rows["contacts/offsets"] - 1)
    return min(rows[f"wall/{c}"] for c in WALL_COLUMNS), n_frames


def readable_summary(path, intact: tuple[int, int], totals: tuple[int, int] | None) -> str:
    """'nothing can be read' or which samples and frames are intact."""
    n_samples, n_frames = intact
    if not n_samples and not n_frames:
        return "nothing can be read"
    of_samples, of_frames = (f" of {t:,}" for t in totals) if totals else ("", "")
    frames = f"frames 0-{n_frames - 1:,}{of_frames}" if n_frames else "no frame"
    return (f"intact: the wall series up to sample {n_samples - 1:,}{of_samples} and "
            f"{frames} (stickslip salvage {path} -o OUT.h5 copies them)")  # fmt: skip


_PLAIN = {
    "filter returned failure during read": "a data chunk fails its checksum",
    "incorrect metadata checksum after all read attempts": "HDF5 metadata fails its checksum",
}


def error_reason(exc: BaseException) -> str:
    """The first line of an error's message, without h5py's wrapping."""
    if isinstance(exc, UnicodeDecodeError):
        return "text that is not UTF-8"
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    text = text.splitlines()[0] if text.strip() else type(exc).__name__
    inner = re.fullmatch(r"(?:Unable to|Can't) [^(]*\((.*)\)", text)
    text = inner.group(1) if inner else text
    return _PLAIN.get(text, text)


@contextmanager
def damage_as_error(path, consequence: str):
    """Raise an HDF5 error inside as a one-line `DamagedRunError` naming the file."""
    try:
        yield
    except HDF5_ERRORS as exc:
        raise DamagedRunError(f"{path}: damaged ({error_reason(exc)}); {consequence}") from exc


def checked_superblock(path: Path) -> Superblock:
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    if not path.is_file():
        raise RunFileError(f"{path}: not a file")
    try:
        return read_superblock(path)
    except HDF5FileError as exc:
        kind = UnreadableRunError if "nothing can be read" in str(exc) else RunFileError
        raise kind(f"{path}: {exc}") from None
    except OSError as exc:
        raise RunFileError(f"{path}: cannot read ({error_reason(exc)})") from exc


def open_for_read(path: Path, block: Superblock) -> h5py.File:
    """Open for reading: in SWMR mode if a writer has (or had) the file open, or to look
    into a cut-short file (SWMR readers skip HDF5's own end-of-file check)."""
    cut = f"cut short at {block.size:,} of {block.eof:,} bytes"
    if block.cut_short and (block.version < 3 or not bounded_retries()):
        raise UnreadableRunError(f"{path}: {cut}; nothing can be read")
    swmr = block.version >= 3 and (block.open_for_writing or block.cut_short)
    try:
        return open_file(path, swmr=swmr, cache=READ_CACHE)
    except OSError as exc:
        what = cut if block.cut_short else "damaged"
        raise UnreadableRunError(f"{path}: {what} ({error_reason(exc)}); nothing can be "
                                 "read") from exc  # fmt: skip
