"""The writer of a run file: in-memory blocks, a background I/O thread, SWMR flushes.

The writer buffers samples and frames in memory blocks, hands each full block to a
background thread that appends it and flushes, and runs the file in HDF5 SWMR mode, so a
second process can read everything flushed so far while the run goes on, and a killed
writer leaves a file that is readable up to its last flush.
"""

from __future__ import annotations

import io
import time
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from stickslip.dem import record
from stickslip.model.frame import Cell, Frame, Wall
from stickslip.store.integrity import damage_as_error, error_reason, stored_counts
from stickslip.store.layout import (
    COMPRESSIONS,
    CONTACT_DTYPES,
    LIBVER,
    PHASE_DTYPE,
    WALL_COLUMNS,
    WALL_FIELDS,
    WRITE_CACHE,
    RunFileError,
    append_rows,
    check_format,
    create_series,
    datasets_of,
    write_header,
)
from stickslip.store.repair import chunk_tail, open_for_append, restore_tail, truncate_to

# ----------------------------------------------------------------------------- writer


class _Block:
    """In-memory buffer of up to ``n_frames`` frames and ``n_samples`` wall samples, in
    the arrays that the engine's production kernel writes into (dem.record.Buffers)."""

    def __init__(self, n: int, n_frames: int, n_samples: int, n_contacts: int | None = None):
        self.wall_step = np.empty(n_samples, np.int64)
        self.wall = np.empty((len(WALL_COLUMNS) - 1, n_samples))  # rows: time, x, ...
        self.step = np.empty(n_frames, np.int64)
        self.time = np.empty(n_frames, np.float64)
        self.sample = np.empty(n_frames, np.int64)
        self.position = np.empty((n_frames, n, 2), np.float64)
        self.velocity = np.empty((n_frames, n, 2), np.float32)
        self.omega = np.empty((n_frames, n), np.float32)
        self.n_contacts = np.empty(n_frames, np.int64)
        room = 3 * n * n_frames if n_contacts is None else n_contacts  # grown on demand
        self.contacts = {c: np.empty(room, d) for c, d in CONTACT_DTYPES.items()}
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


class RunWriter:
    """Append samples and frames of one run to its HDF5 file (see module docstring).

    Contract: call `append_sample` for every sample, and `append_frame` right after it
    for the samples that are frames (same step). Data reaches the file block by block;
    `flush` forces it (do so before saving a checkpoint, whose counters are then
    `n_samples` and `n_frames`). Use as a context manager or call `close`.

    Options (for `create` and `reopen`): ``block_frames`` frames (default 128) or
    ``block_samples`` samples (default 8192) per block, ``block_contacts`` contacts a
    block holds before it grows (default 3 N per frame), ``flush_interval`` seconds
    between flushes at most (default 10), ``background`` writes blocks in a thread
    (default True). Memory is two blocks: about 70 MB at N = 2500 with the defaults.
    """

    def __init__(
        self,
        h5: h5py.File,
        *,
        block_frames: int = 128,
        block_samples: int = 8192,
        block_contacts: int | None = None,
        flush_interval: float = 10.0,
        background: bool = True,
    ):
        if block_frames < 1 or block_samples < 1:
            raise ValueError("block_frames and block_samples must be at least 1")
        self._h5 = h5
        self._ds = datasets_of(h5)
        self._phases_ds = h5["parameters/phases"]
        self._n = h5["cell/radii"].shape[0]
        self.frame_every = int(h5["parameters"].attrs["frame_every"])
        self._phases = [tuple(row) for row in self._phases_ds[()].tolist()]
        self._file_samples, self._file_frames = stored_counts(self._ds)
        self._file_contacts = int(self._ds["contacts/offsets"][self._file_frames])
        self.n_samples, self.n_frames = self._file_samples, self._file_frames
        self._last_step = int(self._ds["wall/step"][-1]) if self.n_samples else None
        self._blocks = [_Block(self._n, block_frames, block_samples, block_contacts)
                        for _ in range(2)]  # fmt: skip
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
            h5 = h5py.File(path, "w", libver=LIBVER, **WRITE_CACHE)
        except OSError as exc:
            raise RunFileError(f"{path}: cannot create ({error_reason(exc)})") from exc
        try:
            write_header(h5, cell, config_toml, config_flat, seed, frame_every, engine)
            create_series(h5, len(cell.radii), compression, checksums)
            return cls(h5, **options)
        except BaseException:
            h5.close()
            path.unlink(missing_ok=True)
            raise

    @classmethod
    def reopen(
        cls,
        path,
        n_samples: int,
        n_frames: int,
        *,
        n_phases: int | None = None,
        tail: Mapping[str, np.ndarray] | None = None,
        **options,
    ) -> RunWriter:
        """Open an existing run to continue it, truncated to exactly the given counts.

        The wall series is cut to ``n_samples``, frames and their contacts to
        ``n_frames``, and (if given) the phases table to ``n_phases`` rows. ``tail``: the
        checkpoint's arrays, whose ``file:`` entries (`tail`) are written back first (what a killed
        writer left of those chunks is dropped). A file left by a killed writer is first
        rebuilt by a copy (HDF5 refuses to reopen it in place).
        """
        path = Path(path)
        h5 = open_for_append(path)
        try:
            with damage_as_error(path, "cannot resume"):
                check_format(h5, path)
                if tail is not None:
                    restore_tail(h5, path, tail)
                truncate_to(h5, path, n_samples, n_frames, n_phases)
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

    def tail(self) -> dict[str, np.ndarray]:
        """Flush, then copy the file's last, partly filled chunks, to keep with a
        checkpoint (keys ``file:...``) and hand to `reopen`: appending rewrites them in
        place, so a writer killed in mid-write can leave one failing its checksum."""
        self.flush()
        return chunk_tail(self._h5)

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
            append_rows(ds["wall/step"], self._file_samples, block.wall_step[: block.ns])
            for row, name in enumerate(WALL_COLUMNS[1:]):
                append_rows(ds[f"wall/{name}"], self._file_samples, block.wall[row, : block.ns])
            self._file_samples += block.ns
        if block.nf:
            self._write_frames(block)
        self._h5.flush()
        block.clear()

    def _write_frames(self, block: _Block) -> None:
        """Append frames: contacts first, the offsets and steps that index them last."""
        ds, nf, f0 = self._ds, block.nf, self._file_frames
        for name, buf in block.contacts.items():
            append_rows(ds[f"contacts/{name}"], self._file_contacts, buf[: block.nc])
        for name in ("position", "velocity", "omega", "time", "sample"):
            append_rows(ds[f"frames/{name}"], f0, getattr(block, name)[:nf])
        offsets = self._file_contacts + np.cumsum(block.n_contacts[:nf])
        append_rows(ds["contacts/offsets"], f0 + 1, offsets)
        append_rows(ds["frames/step"], f0, block.step[:nf])
        self._file_frames += nf
        self._file_contacts += block.nc

    def _write_snapshot(self, sample: int, blob: np.ndarray) -> None:
        """Append one snapshot: bytes first, then the sample and offset that index them."""
        snaps = self._h5["snapshots"]
        n = snaps["sample"].shape[0]
        end = int(snaps["offsets"][n])
        append_rows(snaps["bytes"], end, blob)
        append_rows(snaps["offsets"], n + 1, np.array([end + len(blob)], np.int64))
        append_rows(snaps["sample"], n, np.array([sample], np.int64))
        self._h5.flush()

    def _write_phases(self, rows: np.ndarray) -> None:
        self._phases_ds.resize(len(rows), axis=0)
        self._phases_ds[:] = rows
        self._h5.flush()
