"""Measure rows in a second process, beside the engine: `python -m stickslip.measures.aside`.

The parent sends the cell, then pairs of frames; the child answers each pair with its row
(`strided.pair_row`), in order. A plain child process with pipes, not multiprocessing:
it never imports the caller's main module, so a script without a main guard works too.
Messages are pickles, each after its length (8 bytes, little-endian).
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from typing import BinaryIO

import numpy as np

from ..errors import StickslipError
from ..frame import Cell, Frame

_LENGTH = struct.Struct("<Q")


class AsideMeasurer:
    """A child process measuring rows of one cell; results come back in submission order."""

    def __init__(self, cell: Cell):
        self._child = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE)  # fmt: skip
        self.pending = 0
        self._send(cell)

    def submit(self, first: Frame, frame: Frame) -> None:
        """Ask for the row of `first` against `frame` (collect it with `result`)."""
        self._send((first, frame))
        self.pending += 1

    def result(self) -> np.ndarray:
        """The oldest pending row (waits for it); raises what measuring it raised."""
        if not self.pending:
            raise RuntimeError("no row is pending")
        self.pending -= 1
        message = _read(self._child.stdout)
        if message is None:
            raise StickslipError(f"the measuring process ended (exit status "
                                 f"{self._child.wait()})")  # fmt: skip
        ok, value = message
        if not ok:
            raise value
        return value

    def stop(self) -> None:
        """End the child (pending rows are dropped)."""
        if self._child.poll() is None:
            self._child.stdin.close()
            try:
                self._child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._child.kill()
                self._child.wait()
        self._child.stdout.close()

    def _send(self, value) -> None:
        try:
            _write(self._child.stdin, value)
        except BrokenPipeError:
            raise StickslipError(f"the measuring process ended (exit status "
                                 f"{self._child.wait()})") from None  # fmt: skip


def _write(stream: BinaryIO, value) -> None:
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def _read(stream: BinaryIO):
    """The next message, or None at the end of the stream."""
    head = stream.read(_LENGTH.size)
    if len(head) < _LENGTH.size:
        return None
    return pickle.loads(stream.read(_LENGTH.unpack(head)[0]))


def _serve(stdin: BinaryIO, stdout: BinaryIO) -> None:
    from .pipeline import warm_up
    from .strided import measured, pair_row

    cell = _read(stdin)
    warm_up()
    while (pair := _read(stdin)) is not None:
        try:
            row = pair_row(cell, measured(cell, pair[0]), measured(cell, pair[1]))
            _write(stdout, (True, row))
        except Exception as exc:  # noqa: BLE001 (sent to the parent, which raises it)
            try:
                _write(stdout, (False, exc))
            except (pickle.PicklingError, TypeError, AttributeError):
                _write(stdout, (False, StickslipError(f"{type(exc).__name__}: {exc}")))


if __name__ == "__main__":
    protocol = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything else written to stdout goes to stderr, not into the protocol
    _serve(sys.stdin.buffer, protocol)
