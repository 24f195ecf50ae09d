"""The HDF5 trajectory file of a run: writer (`RunWriter`) and reader (`open_run`).

The layout (H5MD-inspired: time series are groups of equal-length datasets indexed by
sample or frame, with a ``unit`` attribute on each dataset) is documented in
docs/file-format.md. In short::

    /parameters   seed, creation time, versions, config (TOML text + flat attributes),
                  phases table (name, first_step, last_step)
    /cell         radii, masses, kind; box_width, mu, mu_wall, k_n as attributes
    /wall         step, time, x, y, vx, vy, ax, ay, spring_force, anchor   (n_samples,)
    /frames       step, time, sample (n_frames,); position (n_frames, n, 2) f8, velocity f4;
                  omega (n_frames, n) f4
    /frames/contacts   offsets (n_frames + 1,) i8; flat i, j (i4), fn, ft (f8), is_wall (u1)

The writer buffers samples and frames in memory blocks, hands each full block to a
background thread that appends it and flushes, and runs the file in HDF5 SWMR mode, so a
second process can read everything flushed so far while the run goes on, and a killed
writer leaves a file that is readable up to its last flush.
"""

from __future__ import annotations

import io
import math
import os
import platform
import re
import time
import zlib
from collections.abc import Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import h5py
import numpy as np

from stickslip import __version__
from stickslip.checkpoint import atomic_replace
from stickslip.dem import record
from stickslip.errors import StickslipError
from stickslip.frame import Cell, Contacts, Frame, Wall
from stickslip.h5check import (
    HDF5FileError,
    Superblock,
    bounded_retries,
    header_reads_finish,
    open_file,
    read_superblock,
)

FORMAT = "stickslip-run"
FORMAT_VERSION = 2  # 2: text as fixed-length strings, Fletcher-32 checksums, text_crc32
# Oldest file-format features SWMR needs; files stay readable by HDF5 >= 1.10.
LIBVER = ("v110", "v110")

WALL_FIELDS = ("x", "y", "vx", "vy", "ax", "ay", "spring_force", "anchor")
WALL_COLUMNS = ("step", "time", *WALL_FIELDS)
WALL_DTYPE = np.dtype([("step", "<i8"), ("time", "<f8")] + [(f, "<f8") for f in WALL_FIELDS])
CONTACT_DTYPES = {"i": "<i4", "j": "<i4", "fn": "<f8", "ft": "<f8", "is_wall": "u1"}
PHASE_DTYPE = np.dtype([("name", "S32"), ("first_step", "<i8"), ("last_step", "<i8")])
COMPRESSIONS = ("light", "gzip", "lzf", "none")

_FORCE = "m d / tau_c^2"
UNITS = {
    "time": "tau_c",
    "x": "d",
    "y": "d",
    "vx": "d / tau_c",
    "vy": "d / tau_c",
    "ax": "d / tau_c^2",
    "ay": "d / tau_c^2",
    "spring_force": _FORCE,
    "anchor": "d",
    "position": "d",
    "velocity": "d / tau_c",
    "omega": "1 / tau_c",
    "fn": _FORCE,
    "ft": _FORCE,
    "radii": "d",
    "masses": "m",
}
_CHUNK_BYTES = 1 << 18  # target chunk size, 256 KiB
_READ_CACHE = {"rdcc_nbytes": 32 << 20, "rdcc_nslots": 10007}
_WRITE_CACHE = {"rdcc_nbytes": 0}  # whole-chunk writes go straight to the file


class RunFileError(StickslipError, ValueError):
    """A run file is missing, not HDF5, not a stickslip run, or cannot be written."""


class DamagedRunError(RunFileError):
    """A run file is cut short or damaged: the message says what can still be read."""


# ----------------------------------------------------------------------------- layout


def _filters(chunks: tuple, name: str, compression: str, checksums: bool = True):
    """Chunked layout and HDF5 filters of the dataset ``name`` under a compression policy.

    Every chunk ends with a Fletcher-32 checksum (the last filter, so it covers the bytes
    as stored): damaged bytes are read as an error, not as data.

    ``light`` packs the contact index columns i and j with the lossless scale-offset
    filter (each chunk stored with just the bits its value range needs: 12 of 32 at
    N = 2500) and stores everything else raw: float columns (their mantissas are
    near-random and shrink by < 20 % at 10-30x the write cost), the one-byte is_wall
    flag, and the per-sample and per-frame integers (a few bytes a frame, and packing
    them re-encoded a whole chunk of 32768 rows at every block appended).
    """
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk(chunks)
    if compression == "light" and name in ("i", "j"):
        dcpl.set_scaleoffset(h5py.h5z.SO_INT, 0)  # h5py refuses it with fletcher32=True
    elif compression in ("gzip", "lzf"):
        dcpl.set_shuffle()
        if compression == "gzip":
            dcpl.set_deflate(4)
        else:
            dcpl.set_filter(h5py.h5z.FILTER_LZF, h5py.h5z.FLAG_OPTIONAL)
    if checksums:
        dcpl.set_fletcher32()
    return dcpl


def _chunk_rows(row_bytes: int) -> int:
    """Rows per chunk: the largest power of two with rows * row_bytes <= 256 KiB."""
    return 2 ** max(0, int(math.log2(max(1, _CHUNK_BYTES // row_bytes))))


def _series(group, name: str, dtype, row_shape=(), compression="light", checksums=True):
    """Create an empty, resizable, chunked dataset whose first axis is time."""
    dtype = np.dtype(dtype)
    rows = _chunk_rows(dtype.itemsize * math.prod(row_shape))
    ds = group.create_dataset(
        name,
        shape=(0, *row_shape),
        maxshape=(None, *row_shape),
        dtype=dtype,
        chunks=(rows, *row_shape),
        dcpl=_filters((rows, *row_shape), name, compression, checksums),
    )
    if name in UNITS:
        ds.attrs["unit"] = _text(UNITS[name])
    return ds


def _text(value) -> np.ndarray:
    """A str (or a list of them) as fixed-length UTF-8: kept in its object header, which
    HDF5 checksums, not in HDF5's global heap, which it does not (and whose damage can
    send HDF5 into an endless loop)."""
    data = [v.encode() for v in value] if isinstance(value, list | tuple) else value.encode()
    longest = max(map(len, data), default=1) if isinstance(data, list) else len(data)
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(1, longest)))


def _attr_value(value):
    """A config value as something h5py stores as an attribute."""
    if isinstance(value, str):
        return _text(value)
    if isinstance(value, list | tuple) and any(isinstance(v, str) for v in value):
        return _text([str(v) for v in value])
    return np.asarray(value)


def _python_value(value):
    """An attribute value as plain Python (str, int, float, bool or list)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return [_python_value(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _versions(engine: str | None = None) -> dict[str, str]:
    versions = {"stickslip": __version__, "python": platform.python_version()}
    for dist in ("numpy", "numba", "h5py"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    versions["hdf5"] = h5py.version.hdf5_version
    from stickslip.dem import engine_fingerprint

    versions["engine"] = engine or engine_fingerprint()
    return versions


def _write_header(h5, cell: Cell, config_toml, config_flat, seed, frame_every, engine) -> None:
    h5.attrs["format"] = _text(FORMAT)
    h5.attrs["format_version"] = FORMAT_VERSION
    par = h5.create_group("parameters")
    par.attrs["seed"] = np.int64(seed) if -(2**63) <= seed < 2**63 else _text(str(seed))
    par.attrs["created"] = _text(datetime.now(UTC).isoformat(timespec="seconds"))
    par.attrs["frame_every"] = np.int64(frame_every)
    par.create_dataset("config_toml", data=_text(config_toml))
    cfg = par.create_group("config")
    for key, value in config_flat.items():
        cfg.attrs[key] = _attr_value(value)
    ver = par.create_group("versions")
    for key, value in _versions(engine).items():
        ver.attrs[key] = _text(value)
    par.create_dataset("phases", (0,), PHASE_DTYPE, maxshape=(None,), chunks=(64,),
                       fletcher32=True)  # fmt: skip
    _write_cell(h5.create_group("cell"), cell)
    _seal_text(h5)


def _write_cell(group, cell: Cell) -> None:
    for name, dtype in (("radii", "<f8"), ("masses", "<f8"), ("kind", "i1")):
        data = np.asarray(getattr(cell, name), dtype=dtype)
        ds = group.create_dataset(name, data=data, chunks=data.shape, fletcher32=True)
        if name in UNITS:
            ds.attrs["unit"] = _text(UNITS[name])
    for name in ("box_width", "mu", "mu_wall", "k_n"):
        group.attrs[name] = float(getattr(cell, name))


def _text_crc(h5) -> int:
    """CRC-32 of the text in /parameters (string attributes and config_toml, whose bytes
    are raw data: HDF5 checksums object headers, not contiguous data)."""
    par, crc = h5["parameters"], 0
    for name in ("", "config", "versions"):
        attrs = (par[name] if name else par).attrs
        for key in sorted(attrs):
            value = _python_value(attrs[key])
            if isinstance(value, str) or (isinstance(value, list) and str in map(type, value)):
                crc = zlib.crc32(f"{name}/{key}={value!r}\n".encode(), crc)
    return zlib.crc32(par["config_toml"].asstr()[()].encode(), crc)


_ENDLESS = "reading its header does not finish: HDF5's global heap"


def _heap_free(h5) -> bool:
    """True for a file of format version 2 or later, whose text `_text` keeps out of
    HDF5's global heap (files of version 1 keep it there: reading them is tried in a
    subprocess first)."""
    return int(h5.attrs.get("format_version", 0)) >= 2


def _seal_text(h5) -> None:
    """Store `_text_crc` (in an object header, which HDF5 checksums)."""
    h5["parameters"].attrs["text_crc32"] = np.int64(_text_crc(h5))


def _create_series(h5, n: int, compression: str, checksums: bool = True) -> None:
    def series(group, name, dtype, row_shape=(), policy=compression):
        return _series(group, name, dtype, row_shape, policy, checksums)

    wall = h5.create_group("wall")
    for name in WALL_COLUMNS:
        series(wall, name, WALL_DTYPE[name])
    frames = h5.create_group("frames")
    for name, dtype in (("step", "<i8"), ("time", "<f8"), ("sample", "<i8")):
        series(frames, name, dtype)
    series(frames, "position", "<f8", (n, 2))  # overlaps need full precision
    series(frames, "velocity", "<f4", (n, 2))
    series(frames, "omega", "<f4", (n,))
    contacts = frames.create_group("contacts")
    for name, dtype in CONTACT_DTYPES.items():
        series(contacts, name, dtype)
    offsets = series(contacts, "offsets", "<i8")
    offsets.resize(1, axis=0)
    offsets[0] = 0
    snaps = h5.create_group("snapshots")
    series(snaps, "sample", "<i8", policy="none")
    series(snaps, "bytes", "u1", policy="none")
    snap_offsets = series(snaps, "offsets", "<i8", policy="none")
    snap_offsets.resize(1, axis=0)
    snap_offsets[0] = 0


_SERIES = (
    [f"wall/{c}" for c in WALL_COLUMNS]
    + [f"frames/{c}" for c in ("step", "time", "sample", "position", "velocity", "omega")]
    + [f"frames/contacts/{c}" for c in (*CONTACT_DTYPES, "offsets")]
)


def _key(name: str) -> str:
    """'wall/x', 'frames/position', 'contacts/fn' (for 'frames/contacts/fn'), ..."""
    return name.replace("frames/contacts/", "contacts/")


def _datasets(h5) -> dict[str, h5py.Dataset]:
    """All time-series datasets, keyed by `_key`."""
    return {_key(name): h5[name] for name in _SERIES}


def _check_format(h5, path) -> None:
    """Refuse a file that is not a stickslip run, or lacks a dataset the format needs."""
    fmt = _python_value(h5.attrs.get("format"))
    if fmt != FORMAT:
        raise RunFileError(f"{path}: an HDF5 file but not a stickslip run (format={fmt!r})")
    version = int(h5.attrs.get("format_version", 0))
    if version > FORMAT_VERSION:
        raise RunFileError(f"{path}: written by a newer stickslip (format version {version})")
    for name in (*_SERIES, "parameters/phases", "parameters/config_toml", *_CELL):
        if name not in h5:
            raise RunFileError(f"{path}: incomplete stickslip run file (no {name})")


_CELL = ("cell/radii", "cell/masses", "cell/kind")


def _check_shapes(h5, path) -> None:
    """Every dataset's rank and row shape as the format has them (n particles)."""
    n = h5["cell/radii"].shape[0] if h5["cell/radii"].ndim == 1 else -1
    rows = {"frames/position": (n, 2), "frames/velocity": (n, 2), "frames/omega": (n,)}
    for name in (*_SERIES, *_CELL):
        shape = h5[name].shape
        want = (n,) if name in _CELL else (None, *rows.get(name, ()))
        if len(shape) != len(want) or any(
            w not in (None, s) for w, s in zip(want, shape, strict=True)
        ):
            want_text = str(want).replace("None", "rows")
            raise DamagedRunError(f"{path}: damaged: {name} has shape {shape}, not {want_text}")
    if h5["frames/contacts/offsets"].shape[0] < 1:
        raise DamagedRunError(f"{path}: damaged: frames/contacts/offsets is empty")


def _counts(ds: Mapping[str, h5py.Dataset], rows: Mapping[str, int] | None = None):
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
_HDF5_ERRORS = (OSError, RuntimeError, KeyError, UnicodeDecodeError)
_RETRY_PAUSES = (0.001, 0.004, 0.016, 0.064)  # seconds, in a file a writer has open


def _stored_within(ds: h5py.Dataset, row: int, size: int) -> bool:
    """True if the chunk holding ``row`` (or the contiguous data) lies in ``size`` bytes."""
    if ds.chunks is None:
        offset = ds.id.get_offset()
        return offset is not None and offset + ds.id.get_storage_size() <= size
    info = ds.id.get_chunk_info_by_coord((row,) + (0,) * (ds.ndim - 1))
    return info.byte_offset is not None and info.byte_offset + info.size <= size


def _intact_rows(h5, name: str, size: int, verify: bool) -> int:
    """Leading rows of dataset ``name`` stored within the first ``size`` bytes of the file
    (and, with ``verify``, read back without error: checksums, chunk index)."""
    try:
        ds = h5[name]
        n, step = ds.shape[0], (ds.chunks or ds.shape)[0]
        for row in range(0, n, max(step, 1)):
            if not _stored_within(ds, row, size):
                return row
            if verify:
                try:
                    ds[row : row + step]
                except _HDF5_ERRORS:
                    return row
        return n
    except _HDF5_ERRORS:
        return 0


def _intact_counts(h5, size: int, verify: bool) -> tuple[int, int]:
    """(n_samples, n_frames) whose every byte is in the file (and reads, with verify)."""
    ds, rows = {}, {}
    for name in _SERIES:
        rows[_key(name)] = _intact_rows(h5, name, size, verify)
        ds[_key(name)] = h5[name] if rows[_key(name)] else None
    try:
        return _counts(ds, rows)
    except _HDF5_ERRORS:
        return 0, 0


def _totals(h5) -> tuple[int, int] | None:
    """(samples, frames) the datasets' shapes promise, or None if they cannot be read."""
    try:
        rows = {_key(name): h5[name].shape[0] for name in _SERIES}
    except _HDF5_ERRORS:
        return None
    per_frame = [n for k, n in rows.items() if k.startswith("frames/")]
    n_frames = min(*per_frame, rows["contacts/offsets"] - 1)
    return min(rows[f"wall/{c}"] for c in WALL_COLUMNS), n_frames


def _readable(path, intact: tuple[int, int], totals: tuple[int, int] | None) -> str:
    """'nothing can be read' or which samples and frames are intact."""
    n_samples, n_frames = intact
    if not n_samples and not n_frames:
        return "nothing can be read"
    of_samples, of_frames = (f" of {t:,}" for t in totals) if totals else ("", "")
    frames = f"frames 0-{n_frames - 1:,}{of_frames}" if n_frames else "no frame"
    return (f"intact: the wall series up to sample {n_samples - 1:,}{of_samples} and "
            f"{frames} (stickslip salvage {path} -o OUT.h5 copies them)")  # fmt: skip


# ----------------------------------------------------------------------------- writer


class _Block:
    """In-memory buffer of up to ``n_frames`` frames and ``n_samples`` wall samples, in
    the arrays that the engine's production kernel writes into (dem.record.Buffers)."""

    def __init__(self, n: int, n_frames: int, n_samples: int):
        self.wall_step = np.empty(n_samples, np.int64)
        self.wall = np.empty((len(WALL_COLUMNS) - 1, n_samples))  # rows: time, x, ...
        self.step = np.empty(n_frames, np.int64)
        self.time = np.empty(n_frames, np.float64)
        self.sample = np.empty(n_frames, np.int64)
        self.position = np.empty((n_frames, n, 2), np.float64)
        self.velocity = np.empty((n_frames, n, 2), np.float32)
        self.omega = np.empty((n_frames, n), np.float32)
        self.n_contacts = np.empty(n_frames, np.int64)
        self.contacts = {c: np.empty(3 * n * n_frames, d) for c, d in CONTACT_DTYPES.items()}
        self.fill = np.zeros(3, np.int64)  # wall rows, frames, contacts held

    @property
    def ns(self) -> int:
        return int(self.fill[record.ROWS])

    @property
    def nf(self) -> int:
        return int(self.fill[record.FRAMES])

    @property
    def nc(self) -> int:
        return int(self.fill[record.CONTACTS])

    def full(self) -> bool:
        return self.nf == len(self.step) or self.ns == len(self.wall_step)

    def clear(self) -> None:
        self.fill[:] = 0

    def buffers(self) -> record.Buffers:
        c = self.contacts
        return record.Buffers(self.wall_step, self.wall, self.step, self.time, self.sample,
                              self.position, self.velocity, self.omega, self.n_contacts,
                              c["i"], c["j"], c["fn"], c["ft"], c["is_wall"])  # fmt: skip

    def add_sample(self, step: int, time_: float, wall: Wall) -> None:
        k = self.ns
        self.wall_step[k] = step
        self.wall[:, k] = (time_, *(getattr(wall, f) for f in WALL_FIELDS))
        self.fill[record.ROWS] += 1

    def add_frame(self, frame: Frame, sample: int) -> None:
        k, m, start = self.nf, len(frame.contacts), self.nc
        self.step[k], self.time[k], self.sample[k] = frame.step, frame.time, sample
        self.position[k] = frame.positions
        self.velocity[k] = frame.velocities
        self.omega[k] = frame.omega
        self.reserve(start + m)
        for name, buf in self.contacts.items():
            buf[start : start + m] = getattr(frame.contacts, name)
        self.n_contacts[k] = m
        self.fill[record.FRAMES] += 1
        self.fill[record.CONTACTS] += m

    def reserve(self, size: int) -> None:
        """Room for `size` contacts in the contact buffers."""
        if size > len(self.contacts["i"]):
            size = max(2 * len(self.contacts["i"]), size)
            for name, old in self.contacts.items():
                self.contacts[name] = np.empty(size, old.dtype)
                self.contacts[name][: self.nc] = old[: self.nc]


@dataclass
class _Handle:
    """What `RunWriter.buffer` lends a producer: the buffers, their fill counters, and
    whether the producer stopped because they were full."""

    buffers: record.Buffers
    fill: np.ndarray
    full: bool = False


def _append(ds: h5py.Dataset, start: int, data: np.ndarray) -> None:
    ds.resize(start + len(data), axis=0)
    ds[start : start + len(data)] = data


class RunWriter:
    """Append samples and frames of one run to its HDF5 file (see module docstring).

    Contract: call `append_sample` for every sample, and `append_frame` right after it
    for the samples that are frames (same step). Data reaches the file block by block;
    `flush` forces it (do so before saving a checkpoint, whose counters are then
    `n_samples` and `n_frames`). Use as a context manager or call `close`.

    Options (for `create` and `reopen`): ``block_frames`` frames (default 128) or
    ``block_samples`` samples (default 8192) per block, ``flush_interval`` seconds
    between flushes at most (default 10), ``background`` writes blocks in a thread
    (default True). Memory is two blocks: about 70 MB at N = 2500 with the defaults.
    """

    def __init__(
        self,
        h5: h5py.File,
        *,
        block_frames: int = 128,
        block_samples: int = 8192,
        flush_interval: float = 10.0,
        background: bool = True,
    ):
        if block_frames < 1 or block_samples < 1:
            raise ValueError("block_frames and block_samples must be at least 1")
        self._h5 = h5
        self._ds = _datasets(h5)
        self._phases_ds = h5["parameters/phases"]
        self._n = h5["cell/radii"].shape[0]
        self.frame_every = int(h5["parameters"].attrs["frame_every"])
        self._phases = [tuple(row) for row in self._phases_ds[()].tolist()]
        self._file_samples, self._file_frames = _counts(self._ds)
        self._file_contacts = int(self._ds["contacts/offsets"][self._file_frames])
        self.n_samples, self.n_frames = self._file_samples, self._file_frames
        self._last_step = int(self._ds["wall/step"][-1]) if self.n_samples else None
        self._blocks = [_Block(self._n, block_frames, block_samples) for _ in range(2)]
        self._block = self._blocks[0]
        self._interval, self._last_flush = flush_interval, time.monotonic()
        self._io = ThreadPoolExecutor(1, "stickslip-store") if background else None
        self._job: Future | None = None
        self._failed = False
        self.io_cpu_s = 0.0  # CPU seconds spent writing blocks (on the I/O thread)
        h5.swmr_mode = True

    @classmethod
    def create(
        cls,
        path,
        cell: Cell,
        config_toml: str,
        config_flat: Mapping,
        seed: int,
        *,
        frame_every: int = 1,
        compression: str = "light",
        overwrite: bool = False,
        engine: str | None = None,
        checksums: bool = True,
        **options,
    ) -> RunWriter:
        """Create a new run file (refuses an existing one unless ``overwrite``).

        ``compression``: ``light`` (default: lossless scale-offset packing of the
        contact indices i and j, everything else raw), ``gzip`` (gzip-4 + shuffle on all
        columns), ``lzf`` (lzf + shuffle on all), ``none``. ``config_flat`` maps dotted
        keys to scalars or lists. ``engine`` is recorded as the ``engine`` version
        (default: this build of stickslip.dem, whose runs replay exactly).
        ``checksums=False`` stores chunks without their Fletcher-32 checksum (damaged
        bytes are then read as data; for measuring what the checksums cost).
        """
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, not {compression!r}")
        path = Path(path)
        if path.exists() and not overwrite:
            raise RunFileError(f"{path}: already exists (resume it, or overwrite explicitly)")
        try:
            h5 = h5py.File(path, "w", libver=LIBVER, **_WRITE_CACHE)
        except OSError as exc:
            raise RunFileError(f"{path}: cannot create ({_reason(exc)})") from exc
        try:
            _write_header(h5, cell, config_toml, config_flat, seed, frame_every, engine)
            _create_series(h5, len(cell.radii), compression, checksums)
            return cls(h5, **options)
        except BaseException:
            h5.close()
            path.unlink(missing_ok=True)
            raise

    @classmethod
    def reopen(
        cls, path, n_samples: int, n_frames: int, *, n_phases: int | None = None, **options
    ) -> RunWriter:
        """Open an existing run to continue it, truncated to exactly the given counts.

        The wall series is cut to ``n_samples``, frames and their contacts to
        ``n_frames``, and (if given) the phases table to ``n_phases`` rows. A file left by
        a killed writer is first rebuilt by a copy (HDF5 refuses to reopen it in place).
        """
        path = Path(path)
        h5 = _open_for_append(path)
        try:
            with _damage(path, "cannot resume"):
                _check_format(h5, path)
                _truncate(h5, path, n_samples, n_frames, n_phases)
                return cls(h5, **options)
        except BaseException:
            h5.close()
            raise

    # -- appending

    def append_sample(self, step: int, time_: float, wall: Wall) -> None:
        """Record the wall state of one sample (every sample)."""
        self._block.add_sample(step, time_, wall)
        self.n_samples += 1
        self._last_step = step
        self._after_append()

    def append_frame(self, frame: Frame) -> None:
        """Record a frame; its sample (same step) must have just been appended."""
        if frame.step != self._last_step:
            raise ValueError(f"frame at step {frame.step} has no sample: call append_sample "
                             f"first (last sample step {self._last_step})")  # fmt: skip
        if frame.positions.shape != (self._n, 2):
            raise ValueError(f"positions must have shape ({self._n}, 2)")
        self._block.add_frame(frame, self.n_samples - 1)
        self.n_frames += 1
        self._after_append()

    def recording_counter(self) -> np.ndarray:
        """The counter a compiled producer keeps across `buffer` calls (dem.record: samples
        done, steps into the sample, samples in the file)."""
        return np.array([0, 0, self.n_samples], np.int64)

    @contextmanager
    def buffer(self, n_particles: int, max_contacts: int):
        """The current block's (buffers, fill) for a compiled producer (dem.record) that
        writes wall rows and frames straight into it, as append_sample and append_frame
        would. Set ``.full`` on the yielded handle when the producer stopped for room; on
        exit what it wrote is counted (also after an error) and a full block goes to the
        file. Call `done_recording` after the last one."""
        if n_particles != self._n:  # the kernel writes without bounds checks
            raise ValueError(f"{n_particles} particles, the file has {self._n}")
        block = self._block
        rows, frames = block.ns, block.nf
        handle = _Handle(block.buffers(), block.fill)
        try:
            yield handle
        finally:
            self.n_samples += block.ns - rows
            self.n_frames += block.nf - frames
            if block.ns > rows:
                self._last_step = int(block.wall_step[block.ns - 1])
        if handle.full and block.ns == 0:  # an empty block lacks room for one frame's contacts
            block.reserve(max_contacts)
        elif handle.full:
            self._dispatch()

    def done_recording(self) -> None:
        """After a run of `buffer` calls: flush if the block is full or the interval passed."""
        self._after_append()

    def mark_phase(self, name: str, first_step: int, last_step: int) -> None:
        """Record a finished phase; a row with the same name is replaced (for resume)."""
        if len(name.encode()) > PHASE_DTYPE["name"].itemsize:
            raise ValueError(f"phase name {name!r} longer than 32 bytes")
        row = (name.encode(), int(first_step), int(last_step))
        names = [r[0] for r in self._phases]
        if row[0] in names:
            self._phases[names.index(row[0])] = row
        else:
            self._phases.append(row)
        self._submit(self._write_phases, np.array(self._phases, PHASE_DTYPE))

    def append_snapshot(self, sample: int, arrays: Mapping[str, np.ndarray]) -> None:
        """Store a complete restart state taken after `sample` samples (for replay)."""
        buf = io.BytesIO()
        np.savez(buf, allow_pickle=False, **arrays)
        self._dispatch()
        self._submit(self._write_snapshot, int(sample), np.frombuffer(buf.getvalue(), "u1"))

    def is_frame_sample(self, sample: int) -> bool:
        """True if sample number ``sample`` (0-based) is to be stored as a frame."""
        return sample % self.frame_every == 0

    def flush(self) -> None:
        """Write everything buffered, flush the file, and wait until it is done."""
        self._dispatch()
        self._wait()

    def close(self) -> None:
        """Flush (unless a write failed) and close the file. Idempotent."""
        if self._h5 is None:
            return
        try:
            if self._failed:
                self._wait()  # re-raise a write error not yet reported
            else:
                self.flush()
        finally:
            if self._io is not None:
                self._io.shutdown(wait=True)
            self._h5.close()
            self._h5 = None

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- block hand-off

    def _after_append(self) -> None:
        if self._block.full() or time.monotonic() - self._last_flush > self._interval:
            self._dispatch()

    def _dispatch(self) -> None:
        """Hand the current block to the writer; continue filling the other one."""
        block = self._block
        self._submit(self._write_block, block)
        self._block = self._blocks[1] if block is self._blocks[0] else self._blocks[0]
        self._last_flush = time.monotonic()

    def _submit(self, fn, *args) -> None:
        """Run ``fn`` on the I/O thread after the previous job (at most one in flight)."""
        self._wait()
        if self._io is None:
            self._guard(fn, *args)
        else:
            self._job = self._io.submit(self._guard, fn, *args)

    def _wait(self) -> None:
        job, self._job = self._job, None
        if job is not None:
            job.result()

    def _guard(self, fn, *args) -> None:
        start = time.thread_time()
        try:
            fn(*args)
        except BaseException:
            self._failed = True
            raise
        finally:
            self.io_cpu_s += time.thread_time() - start

    # -- I/O thread

    def _write_block(self, block: _Block) -> None:
        ds = self._ds
        if block.ns:
            _append(ds["wall/step"], self._file_samples, block.wall_step[: block.ns])
            for row, name in enumerate(WALL_COLUMNS[1:]):
                _append(ds[f"wall/{name}"], self._file_samples, block.wall[row, : block.ns])
            self._file_samples += block.ns
        if block.nf:
            self._write_frames(block)
        self._h5.flush()
        block.clear()

    def _write_frames(self, block: _Block) -> None:
        """Append frames: contacts first, the offsets and steps that index them last."""
        ds, nf, f0 = self._ds, block.nf, self._file_frames
        for name, buf in block.contacts.items():
            _append(ds[f"contacts/{name}"], self._file_contacts, buf[: block.nc])
        for name in ("position", "velocity", "omega", "time", "sample"):
            _append(ds[f"frames/{name}"], f0, getattr(block, name)[:nf])
        offsets = self._file_contacts + np.cumsum(block.n_contacts[:nf])
        _append(ds["contacts/offsets"], f0 + 1, offsets)
        _append(ds["frames/step"], f0, block.step[:nf])
        self._file_frames += nf
        self._file_contacts += block.nc

    def _write_snapshot(self, sample: int, blob: np.ndarray) -> None:
        """Append one snapshot: bytes first, then the sample and offset that index them."""
        snaps = self._h5["snapshots"]
        n = snaps["sample"].shape[0]
        end = int(snaps["offsets"][n])
        _append(snaps["bytes"], end, blob)
        _append(snaps["offsets"], n + 1, np.array([end + len(blob)], np.int64))
        _append(snaps["sample"], n, np.array([sample], np.int64))
        self._h5.flush()

    def _write_phases(self, rows: np.ndarray) -> None:
        self._phases_ds.resize(len(rows), axis=0)
        self._phases_ds[:] = rows
        self._h5.flush()


_PLAIN = {
    "filter returned failure during read": "a data chunk fails its checksum",
    "incorrect metadata checksum after all read attempts": "HDF5 metadata fails its checksum",
}


def _reason(exc: BaseException) -> str:
    """The first line of an error's message, without h5py's wrapping."""
    if isinstance(exc, UnicodeDecodeError):
        return "text that is not UTF-8"
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    text = text.splitlines()[0] if text.strip() else type(exc).__name__
    inner = re.fullmatch(r"(?:Unable to|Can't) [^(]*\((.*)\)", text)
    text = inner.group(1) if inner else text
    return _PLAIN.get(text, text)


@contextmanager
def _damage(path, consequence: str):
    """Raise an HDF5 error inside as a one-line `DamagedRunError` naming the file."""
    try:
        yield
    except _HDF5_ERRORS as exc:
        raise DamagedRunError(f"{path}: damaged ({_reason(exc)}); {consequence}") from exc


def _open_for_append(path: Path) -> h5py.File:
    block = _superblock(path)
    if block.cut_short:
        raise DamagedRunError(
            f"{path}: cut short at {block.size:,} of {block.eof:,} bytes; cannot resume "
            "(stickslip salvage copies what is intact)"
        )
    with _open_for_read(path, block) as h5, _damage(path, "cannot resume"):
        swmr, heap_free = h5.swmr_mode, _heap_free(h5)
    if not heap_free and not header_reads_finish(path, swmr=swmr):
        raise DamagedRunError(f"{path}: damaged ({_ENDLESS}); cannot resume")
    try:
        return h5py.File(path, "r+", libver=LIBVER, **_WRITE_CACHE)
    except OSError as exc:
        if "h5clear" not in str(exc):
            raise RunFileError(f"{path}: cannot open for writing ({_reason(exc)})") from exc
    _rebuild(path)
    return h5py.File(path, "r+", libver=LIBVER, **_WRITE_CACHE)


def _rebuild(path: Path) -> None:
    """Copy a file left open by a killed writer into a clean one, replacing it."""
    tmp = path.with_name(f".{path.name}.rebuild")
    with open_file(path, swmr=True) as src, h5py.File(tmp, "w", libver=LIBVER) as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            src.copy(src[name], dst, name=name)
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    atomic_replace(tmp, path)


def _rows(name: str, n_samples: int, n_frames: int, n_contacts: int) -> int:
    """Rows of the dataset `name` (a `_key`) in a run of these counts."""
    if name.startswith("wall/"):
        return n_samples
    if name == "contacts/offsets":
        return n_frames + 1
    return n_contacts if name.startswith("contacts/") else n_frames


def _truncate(h5, path, n_samples: int, n_frames: int, n_phases: int | None) -> None:
    ds = _datasets(h5)
    have_samples, have_frames = _counts(ds)
    if n_samples > have_samples or n_frames > have_frames:
        raise RunFileError(
            f"{path}: holds {have_samples} samples and {have_frames} frames, "
            f"fewer than the {n_samples} and {n_frames} to resume from"
        )
    if n_frames and ds["frames/sample"][n_frames - 1] >= n_samples:
        raise RunFileError(f"{path}: frame {n_frames - 1} belongs to a sample past {n_samples}")
    n_contacts = int(ds["contacts/offsets"][n_frames])
    for name, d in ds.items():
        d.resize(_rows(name, n_samples, n_frames, n_contacts), axis=0)
    if n_phases is not None:
        h5["parameters/phases"].resize(min(n_phases, h5["parameters/phases"].shape[0]), axis=0)
    if "snapshots" in h5:
        snaps = h5["snapshots"]
        keep = int(np.searchsorted(snaps["sample"][()], n_samples, side="right"))
        keep = min(keep, snaps["offsets"].shape[0] - 1)
        snaps["sample"].resize(keep, axis=0)
        snaps["bytes"].resize(int(snaps["offsets"][keep]), axis=0)
        snaps["offsets"].resize(keep + 1, axis=0)


# ----------------------------------------------------------------------------- reader


def open_run(path, *, salvage: bool = False) -> Run:
    """Open a run file for reading (also while it is being written). See `Run`.

    The file is checked first (`Run`); ``salvage=True`` opens a cut-short or damaged
    file with only its intact samples and frames instead of refusing it.
    """
    return Run(path, salvage=salvage)


def _superblock(path: Path) -> Superblock:
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    if not path.is_file():
        raise RunFileError(f"{path}: not a file")
    try:
        return read_superblock(path)
    except HDF5FileError as exc:
        raise RunFileError(f"{path}: {exc}") from None
    except OSError as exc:
        raise RunFileError(f"{path}: cannot read ({_reason(exc)})") from exc


def _open_for_read(path: Path, block: Superblock) -> h5py.File:
    """Open for reading: in SWMR mode if a writer has (or had) the file open, or to look
    into a cut-short file (SWMR readers skip HDF5's own end-of-file check)."""
    cut = f"cut short at {block.size:,} of {block.eof:,} bytes"
    if block.cut_short and (block.version < 3 or not bounded_retries()):
        raise DamagedRunError(f"{path}: {cut}; nothing can be read")
    swmr = block.version >= 3 and (block.open_for_writing or block.cut_short)
    try:
        return open_file(path, swmr=swmr, cache=_READ_CACHE)
    except OSError as exc:
        raise DamagedRunError(f"{path}: {cut if block.cut_short else 'damaged'} "
                              f"({_reason(exc)}); nothing can be read") from exc  # fmt: skip


class WallSeries(Mapping):
    """Read-only mapping ``name -> (n_samples,) array`` of the wall series."""

    def __init__(self, run: Run):
        self._run = run

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in WALL_COLUMNS:
            raise KeyError(name)
        run = self._run
        return run._read(f"the wall series ({name})",
                         lambda: run._ds[f"wall/{name}"][: run.n_samples])  # fmt: skip

    def __iter__(self) -> Iterator[str]:
        return iter(WALL_COLUMNS)

    def __len__(self) -> int:
        return len(WALL_COLUMNS)


class Run:
    """A run file opened for reading.

    Attributes: ``cell`` (Cell), ``config_toml`` (str), ``config`` (flat dict), ``seed``,
    ``versions`` (dict), ``created`` (ISO 8601 str), ``frame_every``, ``phases`` (list
    of dicts name/first_step/last_step), ``wall`` (`WallSeries`), ``n_samples``,
    ``n_frames``. Frames come back as `Frame` objects whose arrays are views into a
    freshly read block (safe to keep): positions float64, velocities, omega float32 as stored,
    contact forces float64, is_wall bool. For a file still being
    written, `refresh` updates the counts to what the writer has flushed.

    Opening checks the file: its size against the end of file HDF5 recorded, that the
    header and the datasets the format needs read back with the shapes it has. A file cut
    short or damaged raises `DamagedRunError` saying which samples and frames are intact;
    with ``salvage=True`` the run opens with just those (every chunk read once to verify
    it). Damage found later, while reading, raises `DamagedRunError` naming the frame.
    """

    def __init__(self, path, *, salvage: bool = False):
        self.path = Path(path)
        self.salvage = salvage
        block = _superblock(self.path)
        for pause in _RETRY_PAUSES if block.open_for_writing else ():
            try:
                return self._open(block)
            except DamagedRunError:  # or caught a live writer's metadata half written
                time.sleep(pause)
                block = _superblock(self.path)
        self._open(block)

    def _open(self, block: Superblock) -> None:
        self._h5 = _open_for_read(self.path, block)
        try:
            self._check(block)
        except BaseException:
            self._h5.close()
            raise

    def _check(self, block: Superblock) -> None:
        self._size = block.size
        problem = f"cut short at {block.size:,} of {block.eof:,} bytes" if block.cut_short else ""
        try:
            if not _heap_free(self._h5) and not header_reads_finish(
                self.path, swmr=self._h5.swmr_mode
            ):
                raise OSError(_ENDLESS)
            _check_format(self._h5, self.path)
            _check_shapes(self._h5, self.path)
            self._ds = _datasets(self._h5)
            self._read_header()
        except (*_HDF5_ERRORS, RunFileError) as exc:
            if isinstance(exc, RunFileError) and not problem:
                raise
            problem = problem or f"damaged ({_reason(exc)})"
            raise DamagedRunError(f"{self.path}: {problem}; nothing can be read") from exc
        self.wall = WallSeries(self)
        if problem and not self.salvage:
            intact = _intact_counts(self._h5, block.size, verify=False)
            raise DamagedRunError(
                f"{self.path}: {problem}; {_readable(self.path, intact, _totals(self._h5))}"
            )
        self._count()

    def _read_header(self) -> None:
        par, cell = self._h5["parameters"], self._h5["cell"]
        self.seed = int(_python_value(par.attrs["seed"]))
        self.created = _python_value(par.attrs["created"])
        self.frame_every = int(par.attrs["frame_every"])
        self.config_toml = par["config_toml"].asstr()[()]
        self.config = {k: _python_value(v) for k, v in par["config"].attrs.items()}
        self.versions = {k: _python_value(v) for k, v in par["versions"].attrs.items()}
        if "text_crc32" in par.attrs and int(par.attrs["text_crc32"]) != _text_crc(self._h5):
            raise OSError("the config and versions text does not match its checksum")
        for name in _CELL:
            if not _stored_within(self._h5[name], 0, self._size):
                raise OSError(f"{name} lies past the end of the file")
        self.cell = Cell(
            radii=cell["radii"][()],
            masses=cell["masses"][()],
            kind=cell["kind"][()],
            **{k: float(cell.attrs[k]) for k in ("box_width", "mu", "mu_wall", "k_n")},
        )

    def _count(self) -> None:
        """Set n_samples, n_frames (salvage: the intact ones) and the snapshot count."""
        if self.salvage:
            self.n_samples, self.n_frames = _intact_counts(self._h5, self._size, verify=True)
            self._lost = (self.n_samples, self.n_frames) != _totals(self._h5)
        else:
            counts = self._read("the sample and frame counts", lambda: _counts(self._ds))
            self.n_samples, self.n_frames = counts
            self._lost = False
        self._n_snapshots = self._count_snapshots()

    def _read(self, what: str, read):
        """``read()``, its HDF5 errors raised as `DamagedRunError` naming ``what``."""
        with _damage(self.path, f"cannot read {what}; stickslip salvage {self.path} "
                     "-o OUT.h5 copies what is intact"):  # fmt: skip
            return self._retry(read)

    def _retry(self, read):
        """``read()``, tried again a few times in a file a writer has open (a chunk read
        while the writer rewrites it fails its checksum)."""
        for pause in _RETRY_PAUSES if self._h5.swmr_mode else ():
            try:
                return read()
            except _HDF5_ERRORS:
                time.sleep(pause)
        return read()

    def _phase_rows(self) -> list[tuple]:
        ds = self._h5["parameters/phases"]
        if self._h5.swmr_mode:
            ds.refresh()
        return ds[()].tolist()

    @property
    def phases(self) -> list[dict]:
        """Finished phases in order: dicts with name, first_step, last_step.

        Salvaged with samples lost: the phases that end by the last intact sample.
        """
        try:
            rows = self._read("the phases table", self._phase_rows)
        except DamagedRunError:
            if not self.salvage:
                raise
            rows = []
        if self._lost:
            last = int(self.wall["step"][-1]) if self.n_samples else -1
            rows = [row for row in rows if row[2] <= last]
        return [{"name": n.decode(), "first_step": int(a), "last_step": int(b)}
                for n, a, b in rows]  # fmt: skip

    def refresh(self) -> None:
        """See data flushed by a live writer since opening (no-op for a closed file)."""
        if self._h5.swmr_mode:
            self._read("what the writer flushed", lambda: [d.refresh() for d in self._ds.values()])
        self._count()

    def _count_snapshots(self) -> int:
        """Snapshots complete in the file (salvage: intact, and of intact samples)."""
        if "snapshots" not in self._h5:
            return 0
        snaps = self._h5["snapshots"]
        if self._h5.swmr_mode:
            self._read("the snapshot index", lambda: [snaps[n].refresh() for n in snaps])
        if not self.salvage:
            return min(snaps["sample"].shape[0], snaps["offsets"].shape[0] - 1)
        rows = {n: _intact_rows(snaps, n, self._size, True) for n in ("sample", "offsets", "bytes")}
        n = min(rows["sample"], rows["offsets"] - 1)
        if n <= 0:
            return 0
        ends, samples = snaps["offsets"][1 : n + 1], snaps["sample"][:n]
        return int(np.count_nonzero((ends <= rows["bytes"]) & (samples <= self.n_samples)))

    @property
    def snapshot_samples(self) -> np.ndarray:
        """Sample counts after which a complete restart state was stored (for replay)."""
        if not self._n_snapshots:
            return np.empty(0, np.int64)
        return self._read("the snapshot index",
                          lambda: self._h5["snapshots/sample"][: self._n_snapshots])  # fmt: skip

    def snapshot(self, k: int) -> dict[str, np.ndarray]:
        """The k-th stored restart state (arrays of `System.state()`)."""
        snaps = self._h5["snapshots"]
        a, b = self._read(f"snapshot {k}", lambda: snaps["offsets"][k : k + 2])
        blob = self._read(f"snapshot {k}", lambda: snaps["bytes"][a:b].tobytes())
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            return {name: z[name] for name in z.files}

    def frame(self, k: int) -> Frame:
        """Frame number ``k`` (negative counts from the end)."""
        index = k + self.n_frames if k < 0 else k
        if not 0 <= index < self.n_frames:
            raise IndexError(f"frame {k} out of range (the run has {self.n_frames} frames)")
        return next(self._read_block(index, index + 1))

    def frames(self, start: int = 0, stop: int | None = None, block: int = 64) -> Iterator[Frame]:
        """Iterate frames ``start <= k < stop``, reading ``block`` frames at a time."""
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        for a in range(start, stop, block):
            yield from self._read_block(a, min(a + block, stop))

    def frame_pairs(self, start: int = 0, stop: int | None = None) -> Iterator[tuple]:
        """Iterate ``(frame k, frame k+1)`` for consecutive stored frames in the range."""
        previous = None
        for frame in self.frames(start, stop):
            if previous is not None:
                yield previous, frame
            previous = frame

    def _read_block(self, a: int, b: int) -> Iterator[Frame]:
        """Frames a..b-1; on damage, those before the first damaged frame, then an error
        naming it."""
        if b - a == 1:
            arrays = self._read(f"frame {a}", lambda: self._read_arrays(a, b))
        else:
            try:
                arrays = self._retry(lambda: self._read_arrays(a, b))
            except _HDF5_ERRORS:
                for k in range(a, b):
                    yield from self._read_block(k, k + 1)
                return
        yield from _block_frames(*arrays)

    def _read_arrays(self, a: int, b: int):
        ds = self._ds
        offsets = ds["contacts/offsets"][a : b + 1]
        flat = {c: ds[f"contacts/{c}"][offsets[0] : offsets[-1]] for c in CONTACT_DTYPES}
        per = {c: ds[f"frames/{c}"][a:b] for c in ("step", "time", "sample", "position")}
        per |= {c: ds[f"frames/{c}"][a:b] for c in ("velocity", "omega")}
        lo, hi = int(per["sample"].min()), int(per["sample"].max()) + 1
        if lo < 0 or hi > self.n_samples:
            raise OSError(f"frames/sample points past the wall series ({hi - 1})")
        walls = {f: ds[f"wall/{f}"][lo:hi] for f in WALL_FIELDS}
        return offsets, flat, per, walls, lo

    def _copy_into(self, h5: h5py.File) -> None:
        """Write this run's header and its samples, frames and snapshots into ``h5``."""
        _write_header(h5, self.cell, self.config_toml, self.config, self.seed,
                      self.frame_every, self.versions.get("engine"))  # fmt: skip
        h5["parameters"].attrs["created"] = _text(self.created)
        versions = h5["parameters/versions"].attrs
        for key in list(versions):
            del versions[key]
        versions.update({k: _text(str(v)) for k, v in self.versions.items()})
        _seal_text(h5)
        _create_series(h5, len(self.cell.radii), _compression(self._ds))
        n_contacts = int(self._ds["contacts/offsets"][self.n_frames])
        out = _datasets(h5)
        for name, ds in self._ds.items():
            _copy_rows(ds, out[name], _rows(name, self.n_samples, self.n_frames, n_contacts))
        phases = np.array([(p["name"].encode(), p["first_step"], p["last_step"])
                           for p in self.phases], PHASE_DTYPE)  # fmt: skip
        _append(h5["parameters/phases"], 0, phases)
        n = self._n_snapshots
        if n:
            snaps, out = self._h5["snapshots"], h5["snapshots"]
            _copy_rows(snaps["sample"], out["sample"], n)
            _copy_rows(snaps["offsets"], out["offsets"], n + 1)
            _copy_rows(snaps["bytes"], out["bytes"], int(snaps["offsets"][n]))

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def salvage(src, dst, *, overwrite: bool = False) -> tuple[int, int]:
    """Copy the intact samples and frames of a cut-short or damaged run file (with its
    header, the phases that end by the last intact sample, and the intact snapshots) into
    a new run file ``dst``. Returns (n_samples, n_frames) copied."""
    dst = Path(dst)
    if dst.exists() and not overwrite:
        raise RunFileError(f"{dst}: already exists (overwrite explicitly)")
    if dst.exists() and dst.resolve() == Path(src).resolve():
        raise RunFileError(f"{dst}: salvage into another file than the damaged one")
    tmp = dst.with_name(f".{dst.name}.salvage")
    with open_run(src, salvage=True) as run:
        try:
            with h5py.File(tmp, "w", libver=LIBVER) as h5:
                run._copy_into(h5)
            atomic_replace(tmp, dst)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return run.n_samples, run.n_frames


def _compression(ds: Mapping[str, h5py.Dataset]) -> str:
    """The compression policy a run file was written with (`COMPRESSIONS`)."""
    if ds["contacts/fn"].compression in ("gzip", "lzf"):
        return ds["contacts/fn"].compression
    return "light" if ds["contacts/i"].scaleoffset is not None else "none"


def _copy_rows(src: h5py.Dataset, dst: h5py.Dataset, n: int) -> None:
    """Append rows 0..n-1 of ``src`` to ``dst`` (from row 0), 64 MiB at a time."""
    row_bytes = src.dtype.itemsize * math.prod(src.shape[1:])
    step = max(1, (64 << 20) // max(1, row_bytes))
    for a in range(0, n, step):
        _append(dst, a, src[a : min(a + step, n)])


def _block_frames(offsets, flat, per, walls, lo) -> Iterator[Frame]:
    """The `Frame` objects of a block of arrays read by `Run._read_arrays`."""
    for k in range(len(per["step"])):
        s, e = offsets[k] - offsets[0], offsets[k + 1] - offsets[0]
        row = int(per["sample"][k]) - lo
        yield Frame(
            step=int(per["step"][k]),
            time=float(per["time"][k]),
            positions=per["position"][k],
            velocities=per["velocity"][k],
            omega=per["omega"][k],
            contacts=Contacts(
                i=flat["i"][s:e],
                j=flat["j"][s:e],
                fn=flat["fn"][s:e],
                ft=flat["ft"][s:e],
                is_wall=flat["is_wall"][s:e].view(np.bool_),
            ),
            wall=Wall(**{f: float(walls[f][row]) for f in WALL_FIELDS}),
        )
