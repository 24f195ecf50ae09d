"""The forecast's measure rows (every `stride`-th production sample), measured while the
run is produced (stickslip.simulate.rows), so that the forecast needs no second pass
over the trajectory.

Row s (s = 0, stride, 2 stride, ...; only where sample s + 1 exists) holds every measure
of frame s (`pipeline.COLUMNS`), its pair measures against frame s + 1 included, exactly
as `stickslip.forecast.driver.strided_measures` computes them from replayed frames: the
engine is deterministic, so the frames are the same bit for bit, and so are the rows.

The rows are kept in a sidecar file beside the run, RUN.h5.rows.npz, rewritten whole and
atomically at every checkpoint. A resumed run keeps the rows whose two frames came before
its checkpoint and measures the rest again, so a killed and resumed run ends with the
rows of an uninterrupted one. A sidecar that does not match the run (another config or
stride, rows missing) is ignored, and the forecast replays the run instead.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.measures.pipeline import COLUMNS, as_row, frame_row, with_pair
from stickslip.model.config import ADDED_KEYS, RUN_OPTIONS
from stickslip.model.frame import Cell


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


def pair_row(cell: Cell, a, b) -> np.ndarray:
    """The COLUMNS row of frame a, pair measures against frame b (both pipeline.measured)."""
    return as_row(with_pair(cell, frame_row(cell, a), a, b))


def as_table(samples, values) -> pd.DataFrame:
    """The strided measure table: a `sample` column (int64), then COLUMNS."""
    values = np.asarray(values, dtype=np.float64).reshape(len(samples), len(COLUMNS))
    table = pd.DataFrame(values, columns=list(COLUMNS))
    table.insert(0, "sample", np.asarray(samples, dtype=np.int64))
    return table


def identity(config: dict) -> str:
    """The config values that make a trajectory, all but its length and the run options, as
    JSON (config: a Config's to_dict(); ADDED_KEYS at their old value left out)."""
    kept = {k: v for k, v in config.items() if k not in ("samples", *RUN_OPTIONS)
            and not (k in ADDED_KEYS and v == ADDED_KEYS[k])}  # fmt: skip
    return json.dumps(kept, sort_keys=True)


def load_rows(path: Path):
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
    loaded = load_rows(rows_path(run_path))
    if loaded is None:
        return None
    samples, values, ident, got_stride = loaded
    if got_stride != stride or ident != identity(config):
        return None
    if not np.array_equal(samples, expected_samples(stride, n_samples)):
        return None
    return as_table(samples, values)
