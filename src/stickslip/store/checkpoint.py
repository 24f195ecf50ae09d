"""Kill-safe restart checkpoints: a dict of arrays plus a small JSON-able meta dict.

A checkpoint is one uncompressed NumPy ``.npz`` file. It is written to a temporary file in
the same directory, fsynced, and renamed over the previous checkpoint (``os.replace`` is
atomic on POSIX and Windows), so a crash at any moment leaves either the old or the new
checkpoint, never a mix. Leftover temporary files of an interrupted save are removed by
the next save or load.

Arrays keep their dtype and bytes exactly; ``meta`` holds ints, floats, strings, bools
(and lists of them), stored as JSON (floats round-trip exactly).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from stickslip.model.errors import StickslipError

META_KEY = "__meta__"
_TMP_SUFFIX = ".tmp"


class CheckpointError(StickslipError, ValueError):
    """A checkpoint file is missing, unreadable or not a stickslip checkpoint."""


def save_checkpoint(path, arrays: Mapping[str, np.ndarray], meta: Mapping) -> None:
    """Write ``arrays`` and ``meta`` to ``path`` atomically (temp file, fsync, rename).

    If anything fails before the rename, the previous checkpoint at ``path`` is untouched
    and the temporary file is removed.
    """
    path = Path(path)
    if META_KEY in arrays:
        raise ValueError(f"array name {META_KEY!r} is reserved")
    payload = {name: np.asarray(a) for name, a in arrays.items()}
    payload[META_KEY] = np.array(json.dumps(dict(meta), sort_keys=True))
    _remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path), suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, allow_pickle=False, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        atomic_replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a checkpoint written by `save_checkpoint`; returns ``(arrays, meta)``.

    Raises `CheckpointError` (one-line message naming the file) if it is missing or bad.
    """
    path = Path(path)
    _remove_stale_temps(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except Exception as exc:  # a damaged zip or .npy header fails in many ways
        raise CheckpointError(f"{path}: not a readable checkpoint ({error_reason(exc)})") from exc
    if META_KEY not in arrays:
        raise CheckpointError(f"{path}: not a stickslip checkpoint (no {META_KEY!r} entry)")
    try:
        meta = json.loads(str(arrays.pop(META_KEY)))
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: damaged checkpoint (its {META_KEY!r} entry is not a "
                              "JSON object)")  # fmt: skip
    return arrays, meta


def error_reason(exc: Exception) -> str:
    """The first line of an error's message, or its type."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def atomic_replace(tmp, path) -> None:
    """Rename ``tmp`` over ``path`` and fsync the directory so the rename is durable."""
    os.replace(tmp, path)
    try:
        dir_fd = os.open(Path(path).parent, os.O_RDONLY)
    except OSError:  # platforms without directory handles (Windows)
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _tmp_prefix(path: Path) -> str:
    return f".{path.name}."


def _remove_stale_temps(path: Path) -> None:
    """Delete temporary files left by a save that was killed before its rename."""
    if not path.parent.is_dir():
        return
    for stale in path.parent.glob(f"{_tmp_prefix(path)}*{_TMP_SUFFIX}"):
        stale.unlink(missing_ok=True)
