"""The forecast's measure rows (every `stride`-th production sample), measured while the
run is produced, so that the forecast needs no second pass over the trajectory.

Row s (s = 0, stride, 2 stride, ...; only where sample s + 1 exists) holds every measure
of frame s (`pipeline.COLUMNS`), its pair measures against frame s + 1 included, exactly
as `stickslip.forecast.strided_measures` computes them from replayed frames: the engine
is deterministic, so the frames are the same bit for bit, and so are the rows.

The rows are kept in a sidecar file beside the run, RUN.h5.rows.npz, rewritten whole and
atomically at every checkpoint. A resumed run keeps the rows whose two frames came before
its checkpoint and measures the rest again, so a killed and resumed run ends with the
rows of an uninterrupted one. A sidecar that does not match the run (another config or
stride, rows missing) is ignored, and the forecast replays the run instead.

With `aside`, the rows are measured in a second process beside the engine (for a spare
core: the engine keeps its own), with the same code and so the same bits; at most
`MAX_PENDING` rows wait for it, so memory stays bounded if it falls behind.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..aside import Aside
from ..checkpoint import atomic_replace
from ..config import ADDED_KEYS, RUN_OPTIONS
from ..frame import Cell, Frame
from .networks import system_contacts
from .pipeline import COLUMNS, frame_diagrams, frame_measures, pair_measures, warm_up

MAX_PENDING = 64  # rows measured aside that may wait for their measuring process


def rows_path(run_path) -> Path:
    """The sidecar of a run file: RUN.h5.rows.npz."""
    run_path = Path(run_path)
    return run_path.with_name(run_path.name + ".rows.npz")


def wanted(sample: int, stride: int, n_samples: int) -> bool:
    """True if production sample `sample` (0-based) starts a row of a run of n_samples."""
    return sample % stride == 0 and sample + 1 < n_samples


def expected_samples(stride: int, n_samples: int) -> np.ndarray:
    """The samples with a row in a run of n_samples samples."""
    return np.arange(0, max(n_samples - 1, 0), stride, dtype=np.int64)


# ----------------------------------------------------------------------------- measuring


def measured(cell: Cell, frame: Frame):
    """What a frame's row and its pair measures need: (frame, contacts, diagrams)."""
    sc = system_contacts(cell, frame)
    return frame, sc, frame_diagrams(cell, frame, sc=sc)


def pair_row(cell: Cell, a, b) -> np.ndarray:
    """The COLUMNS row of frame a, pair measures against frame b (both from `measured`)."""
    (fa, sa, da), (fb, sb, db) = a, b
    row = frame_measures(cell, fa, sc=sa, diagrams=da)
    row.update(pair_measures(cell, fa, fb, sc_a=sa, sc_b=sb, diagrams_a=da, diagrams_b=db))
    return np.array([row.get(c, np.nan) for c in COLUMNS], dtype=np.float64)


def as_table(samples, values) -> pd.DataFrame:
    """The strided measure table: a `sample` column (int64), then COLUMNS."""
    values = np.asarray(values, dtype=np.float64).reshape(len(samples), len(COLUMNS))
    table = pd.DataFrame(values, columns=list(COLUMNS))
    table.insert(0, "sample", np.asarray(samples, dtype=np.int64))
    return table


# ----------------------------------------------------------------------------- recording


class RowRecorder:
    """Measures the rows while a run is produced and keeps them in the run's sidecar.

    Call `after_sample(done, frame_of)` whenever the engine has completed `done`
    production samples (frame_of() gives the current frame), `save()` before every
    checkpoint, `stop()` at the end. identity: `identity(cfg.to_dict())` of the run;
    aside: measure in a second process (see the module).
    """

    def __init__(self, path, cell: Cell, stride: int, n_samples: int, identity: dict,
                 aside: bool = False):  # fmt: skip
        if int(stride) != stride or stride < 1:
            raise ValueError(f"the measure stride must be a positive integer, got {stride}")
        self.path = rows_path(path)
        self.cell, self.stride, self.n_samples = cell, int(stride), int(n_samples)
        self.identity = identity
        self.samples: list[int] = []
        self.values: list[np.ndarray | None] = []  # None: measured aside, not collected yet
        self._open = None  # (sample, measured or frame) of a row waiting for its next frame
        self._saved = -1
        self._aside, self._started = None, False
        if aside:
            self._aside = Aside()
            self._aside.submit(f"{__name__}:start_aside", cell)

    @classmethod
    def fresh(cls, path, cell, stride, n_samples, identity, aside=False) -> RowRecorder:
        """A new run: any old sidecar is removed."""
        rows_path(path).unlink(missing_ok=True)
        return cls(path, cell, stride, n_samples, identity, aside)

    @classmethod
    def resumed(cls, path, cell, stride, n_samples, identity, done: int, aside=False):
        """A run resumed after `done` production samples: the sidecar's rows whose two
        frames both came before (the rest are measured again). None if the sidecar
        lacks some of them or belongs to another run: the run then records no rows."""
        loaded = _load(rows_path(path))
        keep = expected_samples(int(stride), done)  # rows with s + 1 < done
        if keep.size and (loaded is None or loaded[2] != identity or loaded[3] != int(stride)
                          or loaded[0].size < keep.size
                          or not np.array_equal(loaded[0][: keep.size], keep)):  # fmt: skip
            rows_path(path).unlink(missing_ok=True)
            return None
        rec = cls(path, cell, stride, n_samples, identity, aside)
        if keep.size:
            rec.samples = loaded[0][: keep.size].tolist()
            rec.values = list(loaded[1][: keep.size])
        return rec

    def next_stop(self, done: int) -> int:
        """After how many production samples (> done) the recorder next needs a frame;
        n_samples if none."""
        if self._open is not None:
            return self._open[0] + 2
        s = -(-done // self.stride) * self.stride
        return s + 1 if wanted(s, self.stride, self.n_samples) else self.n_samples

    def after_sample(self, done: int, frame_of) -> None:
        """The engine has completed `done` production samples: measure if a row needs it."""
        s = done - 1
        if self._open is not None and self._open[0] == s - 1:
            self.samples.append(s - 1)
            self.values.append(self._row(self._open[1], frame_of()))
            self._open = None
        if wanted(s, self.stride, self.n_samples):
            frame = frame_of()
            self._open = (s, frame if self._aside else measured(self.cell, frame))

    def _row(self, first, frame: Frame) -> np.ndarray | None:
        """The row of `first` (measured, or a frame if aside) against `frame`; None if it
        is measured aside (collected by `_collect`)."""
        if self._aside is None:
            return pair_row(self.cell, first, measured(self.cell, frame))
        if self._aside.pending >= MAX_PENDING:
            self._collect(MAX_PENDING // 2)
        self._aside.submit(f"{__name__}:row_aside", first, frame)
        return None

    def _collect(self, keep: int = 0) -> None:
        """Collect the rows measured aside, all but the newest `keep`."""
        if self._aside is None:
            return
        if not self._started:  # the start call's (None) result comes first
            self._aside.result()
            self._started = True
        n = len(self.values)
        for k in range(n - self._aside.pending, n - keep):
            self.values[k] = self._aside.result()

    def stop(self) -> None:
        """Stop the measuring process, if any (rows not collected yet are dropped)."""
        if self._aside is not None:
            self._aside.stop()
            self._aside = None

    def save(self) -> None:
        """Write the rows so far (whole file, atomic replace), if any were added."""
        self._collect()
        if len(self.samples) == self._saved:
            return
        values = np.array(self.values, dtype=np.float64).reshape(-1, len(COLUMNS))
        buf = io.BytesIO()
        np.savez(buf, allow_pickle=False, sample=np.array(self.samples, dtype=np.int64),
                 values=values, stride=np.int64(self.stride),
                 columns=np.array(COLUMNS), identity=np.array(self.identity))  # fmt: skip
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_bytes(buf.getvalue())
        atomic_replace(tmp, self.path)
        self._saved = len(self.samples)


_ASIDE: dict[str, Cell] = {}


def start_aside(cell: Cell) -> None:
    """In the second process: the cell of the rows to come; compile the measures."""
    _ASIDE["cell"] = cell
    warm_up()


def row_aside(first: Frame, frame: Frame) -> np.ndarray:
    """In the second process: the row of frame `first` against `frame`."""
    cell = _ASIDE["cell"]
    return pair_row(cell, measured(cell, first), measured(cell, frame))


def identity(config: dict) -> str:
    """The config values that make a trajectory, all but its length and the run options, as
    JSON (config: a Config's to_dict(); ADDED_KEYS at their old value left out)."""
    kept = {k: v for k, v in config.items() if k not in ("samples", *RUN_OPTIONS)
            and not (k in ADDED_KEYS and v == ADDED_KEYS[k])}  # fmt: skip
    return json.dumps(kept, sort_keys=True)


def _load(path: Path):
    """(samples, values, identity, stride) of a sidecar, or None if absent or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if tuple(z["columns"].tolist()) != tuple(COLUMNS):
                return None
            # a key that became a run option since (the skin) drops out of it here too
            stored = identity(json.loads(str(z["identity"])))
            return (z["sample"], z["values"], stored, int(z["stride"]))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


# ----------------------------------------------------------------------------- reading


def recorded_rows(run_path, stride: int, config: dict, n_samples: int) -> pd.DataFrame | None:
    """The rows recorded for a run (its Config's to_dict(), its sample count), or None
    if its sidecar is absent, of another stride or run, or lacks a row."""
    loaded = _load(rows_path(run_path))
    if loaded is None:
        return None
    samples, values, ident, got_stride = loaded
    if got_stride != stride or ident != identity(config):
        return None
    if not np.array_equal(samples, expected_samples(stride, n_samples)):
        return None
    return as_table(samples, values)
