"""Frames that a run did not store, recomputed exactly from its snapshots.

The engine is deterministic, and every checkpoint of the production phase is also stored
in the run file as a snapshot (the complete restart state after a given number of
samples). Replaying from the nearest snapshot before a sample gives that sample's frame
bit for bit as the run computed it, so a long run can store few frames and still be
measured in full detail wherever it matters (e.g. before every slip).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Iterator

import numpy as np

from stickslip.dem import engine_fingerprint, replays
from stickslip.dem.system import System
from stickslip.model.config import from_dict
from stickslip.model.errors import StickslipError
from stickslip.model.frame import Frame
from stickslip.store import open_run


class Replayer:
    """Recompute production frames of a run; consecutive requests reuse the engine.

    Every recomputed frame is checked against the run's stored wall series, so a replay
    that does not reproduce the run (a run made by another engine build) fails loudly.
    """

    def __init__(self, path):
        self.path = path
        with open_run(path) as run:
            self.cfg = from_dict(tomllib.loads(run.config_toml), source=str(path))
            self.n_samples = run.n_samples
            self.snapshot_samples = run.snapshot_samples
            self.wall_x = np.asarray(run.wall["x"])
            built_by = run.versions.get("engine")
        if built_by is not None and not replays(built_by):
            raise StickslipError(
                f"{path}: made by another engine build ({built_by}, this is "
                f"{engine_fingerprint()}); its unstored frames cannot be "
                "recomputed exactly"
            )
        self._system: System | None = None
        self._at = -1  # samples the engine has completed

    def frames(self, start: int, stop: int) -> Iterator[Frame]:
        """Frames of the samples start <= s < stop (0-based production sample numbers)."""
        if not 0 <= start <= stop <= self.n_samples:
            raise StickslipError(
                f"{self.path}: samples {start}..{stop} outside 0..{self.n_samples}"
            )
        k = int(np.searchsorted(self.snapshot_samples, start, side="right")) - 1
        if k < 0:
            raise StickslipError(f"{self.path}: no snapshot at or before sample {start}")
        if not self.snapshot_samples[k] <= self._at <= start:
            self._restore(k)
        for sample in range(self._at, stop):
            self._system.advance(self.cfg.sample_every)
            self._at = sample + 1
            if self._system.wall.x != self.wall_x[sample]:
                raise StickslipError(
                    f"{self.path}: replay differs from the stored run at "
                    f"sample {sample}; its frames cannot be recomputed"
                )
            if sample >= start:
                yield self._system.frame()

    def _restore(self, k: int) -> None:
        with open_run(self.path) as run:
            state = run.snapshot(k)
        if self._system is None:
            self._system = System.from_config(self.cfg)
        self._system.restore(state, source=f"{self.path}: snapshot {k}")
        self._at = int(self.snapshot_samples[k])


def frame_source(path) -> Callable[[int, int], Iterator[Frame]]:
    """frames(a, b) -> the frames of production samples a..b-1 of the run file `path`:
    the stored ones if the run stored every sample's frame (a LAMMPS or imported run
    must have), else recomputed exactly by replay."""
    with open_run(path) as run:
        every_sample = run.frame_every == 1 and run.n_frames == run.n_samples
    if not every_sample:
        return Replayer(path).frames

    def stored(a: int, b: int) -> Iterator[Frame]:
        with open_run(path) as run:
            yield from run.frames(a, b)

    return stored


def replay(path, start: int, stop: int) -> Iterator[Frame]:
    """Frames of the production samples start <= s < stop of the run file `path`."""
    return Replayer(path).frames(start, stop)
