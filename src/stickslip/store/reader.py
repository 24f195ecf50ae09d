"""Reading a run file (`open_run`): wall series, frames, snapshots, also while a writer
has it open, and what is intact of a damaged one.
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import h5py
import numpy as np

from stickslip.model.frame import Cell, Contacts, Frame, Wall
from stickslip.store.h5check import (
    Superblock,
    header_reads_finish,
)
from stickslip.store.integrity import (
    ENDLESS,
    HDF5_ERRORS,
    RETRY_PAUSES,
    checked_superblock,
    damage_as_error,
    error_reason,
    heap_is_free,
    intact_counts,
    intact_rows,
    open_for_read,
    readable_summary,
    recorded_totals,
    stored_counts,
    stored_within,
)
from stickslip.store.layout import (
    CELL_DATASETS,
    CONTACT_DTYPES,
    WALL_COLUMNS,
    WALL_FIELDS,
    DamagedRunError,
    RunFileError,
    UnreadableRunError,
    check_format,
    check_shapes,
    datasets_of,
    python_value,
    text_crc,
)

# ----------------------------------------------------------------------------- reader


def open_run(path, *, salvage: bool = False) -> Run:
    """Open a run file for reading (also while it is being written). See `Run`.

    The file is checked first (`Run`); ``salvage=True`` opens a cut-short or damaged
    file with only its intact samples and frames instead of refusing it.
    """
    return Run(path, salvage=salvage)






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
        block = checked_superblock(self.path)
        for pause in RETRY_PAUSES if block.open_for_writing else ():
            try:
                return self._open(block)
            except DamagedRunError:  # or caught a live writer's metadata half written
                time.sleep(pause)
                block = checked_superblock(self.path)
        self._open(block)

    def _open(self, block: Superblock) -> None:
        self._h5 = open_for_read(self.path, block)
        try:
            self._check(block)
        except BaseException:
            self._h5.close()
            raise

    def _check(self, block: Superblock) -> None:
        self._size = block.size
        problem = f"cut short at {block.size:,} of {block.eof:,} bytes" if block.cut_short else ""
        try:
            if not heap_is_free(self._h5) and not header_reads_finish(
                self.path, swmr=self._h5.swmr_mode
            ):
                raise OSError(ENDLESS)
            check_format(self._h5, self.path)
            check_shapes(self._h5, self.path)
            self._ds = datasets_of(self._h5)
            self._read_header()
        except (*HDF5_ERRORS, RunFileError) as exc:
            if isinstance(exc, RunFileError) and not problem:
                raise
            problem = problem or f"damaged ({error_reason(exc)})"
            raise UnreadableRunError(f"{self.path}: {problem}; nothing can be read") from exc
        self.wall = WallSeries(self)
        if problem and not self.salvage:
            intact = intact_counts(self._h5, block.size, verify=False)
            kind = DamagedRunError if any(intact) else UnreadableRunError
            summary = readable_summary(self.path, intact, recorded_totals(self._h5))
            raise kind(f"{self.path}: {problem}; {summary}")
        self._count()

    def _read_header(self) -> None:
        par, cell = self._h5["parameters"], self._h5["cell"]
        self.seed = int(python_value(par.attrs["seed"]))
        self.created = python_value(par.attrs["created"])
        self.frame_every = int(par.attrs["frame_every"])
        self.config_toml = par["config_toml"].asstr()[()]
        self.config = {k: python_value(v) for k, v in par["config"].attrs.items()}
        self.versions = {k: python_value(v) for k, v in par["versions"].attrs.items()}
        if "text_crc32" in par.attrs and int(par.attrs["text_crc32"]) != text_crc(self._h5):
            raise OSError("the config and versions text does not match its checksum")
        for name in CELL_DATASETS:
            if not stored_within(self._h5[name], 0, self._size):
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
            self.n_samples, self.n_frames = intact_counts(self._h5, self._size, verify=True)
            self._lost = (self.n_samples, self.n_frames) != recorded_totals(self._h5)
        else:
            counts = self._read("the sample and frame counts", lambda: stored_counts(self._ds))
            self.n_samples, self.n_frames = counts
            self._lost = False
        self._n_snapshots = self._count_snapshots()

    def _read(self, what: str, read):
        """``read()``, its HDF5 errors raised as `DamagedRunError` naming ``what``."""
        with damage_as_error(self.path, f"cannot read {what}; stickslip salvage {self.path} "
                     "-o OUT.h5 copies what is intact"):  # fmt: skip
            return self._retry(read)

    def _retry(self, read):
        """``read()``, tried again a few times in a file a writer has open (a chunk read
        while the writer rewrites it fails its checksum)."""
        for pause in RETRY_PAUSES if self._h5.swmr_mode else ():
            try:
                return read()
            except HDF5_ERRORS:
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
        rows = {n: intact_rows(snaps, n, self._size, True) for n in ("sample", "offsets", "bytes")}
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
            except HDF5_ERRORS:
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

    @property
    def datasets(self) -> dict[str, h5py.Dataset]:
        """The time series' datasets, keyed by layout.dataset_key (read within the counts)."""
        return self._ds

    @property
    def snapshot_datasets(self) -> h5py.Group | None:
        """The snapshots' group (`n_snapshots` of them intact), or None without one."""
        return self._h5["snapshots"] if self._n_snapshots else None

    @property
    def n_snapshots(self) -> int:
        return self._n_snapshots

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
