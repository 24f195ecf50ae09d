"""Frames that a run did not store, recomputed exactly from its snapshots.

The engine is deterministic, and every checkpoint of the production phase is also stored
in the run file as a snapshot (the complete restart state after a given number of
samples). Replaying from the nearest snapshot before a sample gives that sample's frame
bit for bit as the run computed it, so a long run can store few frames and still show
any slip in full detail.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator

import numpy as np

from stickslip.config import from_dict
from stickslip.dem.system import System
from stickslip.errors import StickslipError
from stickslip.frame import Frame
from stickslip.store import open_run


def replay(path, start: int, stop: int) -> Iterator[Frame]:
    """Frames of the production samples start <= s < stop (0-based sample numbers)."""
    with open_run(path) as run:
        if not 0 <= start <= stop <= run.n_samples:
            raise StickslipError(f"{path}: samples {start}..{stop} outside 0..{run.n_samples}")
        cfg = from_dict(tomllib.loads(run.config_toml), source=str(path))
        samples = run.snapshot_samples
        k = int(np.searchsorted(samples, start, side="right")) - 1
        if k < 0:
            raise StickslipError(f"{path}: no snapshot at or before sample {start}")
        state, first = run.snapshot(k), int(samples[k])
    system = System.from_config(cfg)
    system.restore(state)
    for sample in range(first, stop):
        system.advance(cfg.sample_every)
        if sample >= start:
            yield system.frame()
