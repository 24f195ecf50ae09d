"""The HDF5 trajectory file of a run: writer (`RunWriter`) and reader (`open_run`).

One module per concept: `schema` (layout, units, errors, integrity checks), `writer`
(blocks and the I/O thread), `repair` (cutting back on reopen, salvage) and `reader`.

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

How the writer buffers and flushes, and what a reader sees while it writes: `writer`.
"""

from stickslip.store.layout import (
    COMPRESSIONS,
    CONTACT_DTYPES,
    FORMAT,
    FORMAT_VERSION,
    LIBVER,
    PHASE_DTYPE,
    UNITS,
    WALL_COLUMNS,
    WALL_DTYPE,
    WALL_FIELDS,
    DamagedRunError,
    RunFileError,
    UnreadableRunError,
)
from stickslip.store.reader import Run, WallSeries, open_run
from stickslip.store.repair import salvage
from stickslip.store.writer import RunWriter

__all__ = [
    "COMPRESSIONS",
    "CONTACT_DTYPES",
    "FORMAT",
    "FORMAT_VERSION",
    "LIBVER",
    "PHASE_DTYPE",
    "UNITS",
    "WALL_COLUMNS",
    "WALL_DTYPE",
    "WALL_FIELDS",
    "DamagedRunError",
    "Run",
    "RunFileError",
    "RunWriter",
    "UnreadableRunError",
    "WallSeries",
    "open_run",
    "salvage",
]
