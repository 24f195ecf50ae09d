"""The run file's layout: format constants, units, errors, dataset creation and the
header (docs/file-format.md). How much of a file is intact: stickslip.store.integrity.
"""

from __future__ import annotations

import math
import platform
import zlib
from collections.abc import Mapping
from datetime import UTC, datetime
from importlib import metadata

import h5py
import numpy as np

from stickslip import __version__
from stickslip.model.errors import StickslipError
from stickslip.model.frame import Cell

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
READ_CACHE = {"rdcc_nbytes": 32 << 20, "rdcc_nslots": 10007}
WRITE_CACHE = {"rdcc_nbytes": 0}  # whole-chunk writes go straight to the file


class RunFileError(StickslipError, ValueError):
    """A run file is missing, not HDF5, not a stickslip run, or cannot be written."""


class DamagedRunError(RunFileError):
    """A run file is cut short or damaged: the message says what can still be read."""


class UnreadableRunError(DamagedRunError):
    """A run file so cut short or damaged that nothing in it can be read."""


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
        ds.attrs["unit"] = text_array(UNITS[name])
    return ds


def text_array(value) -> np.ndarray:
    """A str (or a list of them) as fixed-length UTF-8: kept in its object header, which
    HDF5 checksums, not in HDF5's global heap, which it does not (and whose damage can
    send HDF5 into an endless loop)."""
    data = [v.encode() for v in value] if isinstance(value, list | tuple) else value.encode()
    longest = max(map(len, data), default=1) if isinstance(data, list) else len(data)
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(1, longest)))


def _attr_value(value):
    """A config value as something h5py stores as an attribute."""
    if isinstance(value, str):
        return text_array(value)
    if isinstance(value, list | tuple) and any(isinstance(v, str) for v in value):
        return text_array([str(v) for v in value])
    return np.asarray(value)


def python_value(value):
    """An attribute value as plain Python (str, int, float, bool or list)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return [python_value(v) for v in value.tolist()]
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


def write_header(h5, cell: Cell, config_toml, config_flat, seed, frame_every, engine) -> None:
    h5.attrs["format"] = text_array(FORMAT)
    h5.attrs["format_version"] = FORMAT_VERSION
    par = h5.create_group("parameters")
    par.attrs["seed"] = np.int64(seed) if -(2**63) <= seed < 2**63 else text_array(str(seed))
    par.attrs["created"] = text_array(datetime.now(UTC).isoformat(timespec="seconds"))
    par.attrs["frame_every"] = np.int64(frame_every)
    par.create_dataset("config_toml", data=text_array(config_toml))
    cfg = par.create_group("config")
    for key, value in config_flat.items():
        cfg.attrs[key] = _attr_value(value)
    ver = par.create_group("versions")
    for key, value in _versions(engine).items():
        ver.attrs[key] = text_array(value)
    par.create_dataset("phases", (0,), PHASE_DTYPE, maxshape=(None,), chunks=(64,),
                       fletcher32=True)  # fmt: skip
    _write_cell(h5.create_group("cell"), cell)
    seal_text(h5)


def _write_cell(group, cell: Cell) -> None:
    for name, dtype in (("radii", "<f8"), ("masses", "<f8"), ("kind", "i1")):
        data = np.asarray(getattr(cell, name), dtype=dtype)
        ds = group.create_dataset(name, data=data, chunks=data.shape, fletcher32=True)
        if name in UNITS:
            ds.attrs["unit"] = text_array(UNITS[name])
    for name in ("box_width", "mu", "mu_wall", "k_n"):
        group.attrs[name] = float(getattr(cell, name))


def create_series(h5, n: int, compression: str, checksums: bool = True) -> None:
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


SERIES = (
    [f"wall/{c}" for c in WALL_COLUMNS]
    + [f"frames/{c}" for c in ("step", "time", "sample", "position", "velocity", "omega")]
    + [f"frames/contacts/{c}" for c in (*CONTACT_DTYPES, "offsets")]
)


def dataset_key(name: str) -> str:
    """'wall/x', 'frames/position', 'contacts/fn' (for 'frames/contacts/fn'), ..."""
    return name.replace("frames/contacts/", "contacts/")


def datasets_of(h5) -> dict[str, h5py.Dataset]:
    """All time-series datasets, keyed by `dataset_key`."""
    return {dataset_key(name): h5[name] for name in SERIES}


def check_format(h5, path) -> None:
    """Refuse a file that is not a stickslip run, or lacks a dataset the format needs."""
    fmt = python_value(h5.attrs.get("format"))
    if fmt != FORMAT:
        raise RunFileError(f"{path}: an HDF5 file but not a stickslip run (format={fmt!r})")
    version = int(h5.attrs.get("format_version", 0))
    if version > FORMAT_VERSION:
        raise RunFileError(f"{path}: written by a newer stickslip (format version {version})")
    for name in (*SERIES, "parameters/phases", "parameters/config_toml", *CELL_DATASETS):
        if name not in h5:
            raise RunFileError(f"{path}: incomplete stickslip run file (no {name})")


CELL_DATASETS = ("cell/radii", "cell/masses", "cell/kind")


def check_shapes(h5, path) -> None:
    """Every dataset's rank and row shape as the format has them (n particles)."""
    n = h5["cell/radii"].shape[0] if h5["cell/radii"].ndim == 1 else -1
    rows = {"frames/position": (n, 2), "frames/velocity": (n, 2), "frames/omega": (n,)}
    for name in (*SERIES, *CELL_DATASETS):
        shape = h5[name].shape
        want = (n,) if name in CELL_DATASETS else (None, *rows.get(name, ()))
        if len(shape) != len(want) or any(
            w not in (None, s) for w, s in zip(want, shape, strict=True)
        ):
            want_text = str(want).replace("None", "rows")
            raise DamagedRunError(f"{path}: damaged: {name} has shape {shape}, not {want_text}")
    if h5["frames/contacts/offsets"].shape[0] < 1:
        raise DamagedRunError(f"{path}: damaged: frames/contacts/offsets is empty")


def append_rows(ds: h5py.Dataset, start: int, data: np.ndarray) -> None:
    ds.resize(start + len(data), axis=0)
    ds[start : start + len(data)] = data


def compression_of(ds: Mapping[str, h5py.Dataset]) -> str:
    """The compression policy a run file was written with (`COMPRESSIONS`)."""
    if ds["contacts/fn"].compression in ("gzip", "lzf"):
        return ds["contacts/fn"].compression
    return "light" if ds["contacts/i"].scaleoffset is not None else "none"


def copy_rows(src: h5py.Dataset, dst: h5py.Dataset, n: int) -> None:
    """Append rows 0..n-1 of ``src`` to ``dst`` (from row 0), 64 MiB at a time."""
    row_bytes = src.dtype.itemsize * math.prod(src.shape[1:])
    step = max(1, (64 << 20) // max(1, row_bytes))
    for a in range(0, n, step):
        append_rows(dst, a, src[a : min(a + step, n)])


def dataset_rows(name: str, n_samples: int, n_frames: int, n_contacts: int) -> int:
    """Rows of the dataset `name` (a `dataset_key`) in a run of these counts."""
    if name.startswith("wall/"):
        return n_samples
    if name == "contacts/offsets":
        return n_frames + 1
    return n_contacts if name.startswith("contacts/") else n_frames


def seal_text(h5) -> None:
    """Store `text_crc` (in an object header, which HDF5 checksums)."""
    h5["parameters"].attrs["text_crc32"] = np.int64(text_crc(h5))


def text_crc(h5) -> int:
    """CRC-32 of the text in /parameters (string attributes and config_toml, whose bytes
    are raw data: HDF5 checksums object headers, not contiguous data)."""
    par, crc = h5["parameters"], 0
    for name in ("", "config", "versions"):
        attrs = (par[name] if name else par).attrs
        for key in sorted(attrs):
            value = python_value(attrs[key])
            if isinstance(value, str) or (isinstance(value, list) and str in map(type, value)):
                crc = zlib.crc32(f"{name}/{key}={value!r}\n".encode(), crc)
    return zlib.crc32(par["config_toml"].asstr()[()].encode(), crc)
