"""Recording the forecast's measure rows while a run is produced (stickslip.measures.strided
holds the rows' definition, their sidecar file and its reading).

With `aside`, the rows are measured in a second process beside the engine (for a spare
core: the engine keeps its own), with the same code and so the same bits; at most
`MAX_PENDING` rows wait for it, so memory stays bounded if it falls behind.
"""

from __future__ import annotations

import io

import numpy as np

from stickslip.measures.pipeline import COLUMNS, measured, warm_up
from stickslip.measures.strided import expected_samples, load_rows, pair_row, rows_path, wanted
from stickslip.model.frame import Cell, Frame
from stickslip.simulate.aside import Aside
from stickslip.store.checkpoint import atomic_replace

MAX_PENDING = 64  # rows measured aside that may wait for their measuring process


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
        loaded = load_rows(rows_path(path))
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


