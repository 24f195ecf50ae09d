"""Repairing run files: cutting a reopened file back to its last checkpoint, and salvaging
the intact part of a damaged one into a new file.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from stickslip.store.checkpoint import atomic_replace
from stickslip.store.h5check import (
    header_reads_finish,
    open_file,
)
from stickslip.store.integrity import (
    ENDLESS,
    checked_superblock,
    damage_as_error,
    error_reason,
    heap_is_free,
    open_for_read,
    stored_counts,
)
from stickslip.store.layout import (
    LIBVER,
    PHASE_DTYPE,
    SERIES,
    WRITE_CACHE,
    DamagedRunError,
    RunFileError,
    append_rows,
    compression_of,
    copy_rows,
    create_series,
    dataset_rows,
    datasets_of,
    seal_text,
    text_array,
    write_header,
)
from stickslip.store.reader import Run, open_run


def open_for_append(path: Path) -> h5py.File:
    block = checked_superblock(path)
    if block.cut_short:
        raise DamagedRunError(
            f"{path}: cut short at {block.size:,} of {block.eof:,} bytes; cannot resume "
            "(stickslip salvage copies what is intact)"
        )
    with open_for_read(path, block) as h5, damage_as_error(path, "cannot resume"):
        swmr, heap_free = h5.swmr_mode, heap_is_free(h5)
    if not heap_free and not header_reads_finish(path, swmr=swmr):
        raise DamagedRunError(f"{path}: damaged ({ENDLESS}); cannot resume")
    try:
        return h5py.File(path, "r+", libver=LIBVER, **WRITE_CACHE)
    except OSError as exc:
        if "h5clear" not in str(exc):
            raise RunFileError(f"{path}: cannot open for writing ({error_reason(exc)})") from exc
    _rebuild(path)
    return h5py.File(path, "r+", libver=LIBVER, **WRITE_CACHE)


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



TAIL = "file:"  # checkpoint entries that keep the run file's last, partly filled chunks


def _growing(h5) -> list[str]:
    """The datasets that appending grows: the series, the snapshots and the phases."""
    snapshots = [f"snapshots/{name}" for name in ("sample", "offsets", "bytes")]
    return [*SERIES, *(snapshots if "snapshots" in h5 else ()), "parameters/phases"]


def chunk_tail(h5) -> dict[str, np.ndarray]:
    """The rows of every growing dataset in its last, partly filled chunk, keyed
    ``file:<dataset>``, with its first row under ``file:<dataset>:start``.

    Appending rewrites that chunk in place (rows already there included), so a writer
    killed in mid-write can leave it failing its checksum: a checkpoint keeps this copy
    (at most one chunk, 256 KiB, a dataset) and `restore_tail` writes it back."""
    tail = {}
    for name in _growing(h5):
        ds = h5[name]
        n = ds.shape[0]
        start = n - n % ds.chunks[0]
        rows = ds[start:n]
        if rows.dtype.names:  # h5py's string metadata, which .npz does not keep
            rows = rows.astype([(f, rows.dtype[f].str) for f in rows.dtype.names])
        tail[f"{TAIL}{name}"] = rows
        tail[f"{TAIL}{name}:start"] = np.int64(start)
    return tail


def restore_tail(h5, path, arrays) -> None:
    """Write back the chunks a checkpoint kept (`chunk_tail`; other ``arrays`` are
    ignored). Each dataset is first cut to its kept chunk's first row, which drops that
    chunk unread, whatever a killed writer left of it."""
    for key, rows in arrays.items():
        if not key.startswith(TAIL) or key.endswith(":start"):
            continue
        name, start = key[len(TAIL) :], int(arrays[f"{key}:start"])
        ds = h5[name]
        if ds.shape[0] < start + len(rows):
            raise RunFileError(f"{path}: {name} holds {ds.shape[0]} rows, fewer than the "
                               f"{start + len(rows)} its checkpoint vouches for")  # fmt: skip
        ds.resize(start, axis=0)
        append_rows(ds, start, rows)


def truncate_to(h5, path, n_samples: int, n_frames: int, n_phases: int | None) -> None:
    ds = datasets_of(h5)
    have_samples, have_frames = stored_counts(ds)
    if n_samples > have_samples or n_frames > have_frames:
        raise RunFileError(
            f"{path}: holds {have_samples} samples and {have_frames} frames, "
            f"fewer than the {n_samples} and {n_frames} to resume from"
        )
    if n_frames and ds["frames/sample"][n_frames - 1] >= n_samples:
        raise RunFileError(f"{path}: frame {n_frames - 1} belongs to a sample past {n_samples}")
    n_contacts = int(ds["contacts/offsets"][n_frames])
    for name, d in ds.items():
        d.resize(dataset_rows(name, n_samples, n_frames, n_contacts), axis=0)
    if n_phases is not None:
        h5["parameters/phases"].resize(min(n_phases, h5["parameters/phases"].shape[0]), axis=0)
    if "snapshots" in h5:
        snaps = h5["snapshots"]
        keep = int(np.searchsorted(snaps["sample"][()], n_samples, side="right"))
        keep = min(keep, snaps["offsets"].shape[0] - 1)
        snaps["sample"].resize(keep, axis=0)
        snaps["bytes"].resize(int(snaps["offsets"][keep]), axis=0)
        snaps["offsets"].resize(keep + 1, axis=0)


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
                copy_run(run, h5)
            atomic_replace(tmp, dst)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return run.n_samples, run.n_frames


def copy_run(run: Run, h5: h5py.File) -> None:
    """Write an open run's header and its (intact) samples, frames and snapshots into ``h5``."""
    write_header(h5, run.cell, run.config_toml, run.config, run.seed,
                  run.frame_every, run.versions.get("engine"))  # fmt: skip
    h5["parameters"].attrs["created"] = text_array(run.created)
    versions = h5["parameters/versions"].attrs
    for key in list(versions):
        del versions[key]
    versions.update({k: text_array(str(v)) for k, v in run.versions.items()})
    seal_text(h5)
    create_series(h5, len(run.cell.radii), compression_of(run.datasets))
    n_contacts = int(run.datasets["contacts/offsets"][run.n_frames])
    out = datasets_of(h5)
    for name, ds in run.datasets.items():
        copy_rows(ds, out[name], dataset_rows(name, run.n_samples, run.n_frames, n_contacts))
    phases = np.array([(p["name"].encode(), p["first_step"], p["last_step"])
                       for p in run.phases], PHASE_DTYPE)  # fmt: skip
    append_rows(h5["parameters/phases"], 0, phases)
    n = run.n_snapshots
    if n:
        snaps, out = run.snapshot_datasets, h5["snapshots"]
        copy_rows(snaps["sample"], out["sample"], n)
        copy_rows(snaps["offsets"], out["offsets"], n + 1)
        copy_rows(snaps["bytes"], out["bytes"], int(snaps["offsets"][n]))

