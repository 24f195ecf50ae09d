"""Work in a second process, beside this one: `python -m stickslip.simulate.aside`.

The parent sends calls (a module-level function by name, and its arguments); the child
answers each with the function's result, in order. A plain child process with pipes, not
multiprocessing: it never imports the caller's main module, so a script without a main
guard works too. Messages are pickles, each after its length (8 bytes, little-endian).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from typing import BinaryIO

from stickslip.model.errors import StickslipError

_LENGTH = struct.Struct("<Q")
PROGRESS_INTERVAL = 0.5  # seconds between progress messages of a call


class Aside:
    """A child process running calls in submission order; `result` returns the oldest.

    on_progress(n): called with the work a call reports done (see `submit`), from `poll`
    and while `result` waits.
    """

    def __init__(self, on_progress=None):
        self._child = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE, bufsize=0)  # fmt: skip
        self.pending = 0
        self._on_progress = on_progress
        self._results: list = []  # (ok, value) read while polling

    def submit(self, function: str, *args, progress: bool = False) -> None:
        """Call `function` ('package.module:name') with args in the child; with progress,
        also with done=callable, which the function calls with the work it has done."""
        try:
            _write(self._child.stdin, (function, args, progress))
        except BrokenPipeError:
            raise self._ended() from None
        self.pending += 1

    def poll(self) -> None:
        """Pass on the progress reported so far, without waiting."""
        while select.select([self._child.stdout], [], [], 0)[0]:
            if not self._take():
                return

    def result(self):
        """The oldest pending call's result (waits for it); raises what the call raised."""
        if not self.pending:
            raise RuntimeError("no call is pending")
        while not self._results:
            if not self._take():
                raise self._ended()
        self.pending -= 1
        ok, value = self._results.pop(0)
        if not ok:
            raise value
        return value

    def _take(self) -> bool:
        """Read one message (False at the end of the stream)."""
        message = _read(self._child.stdout)
        if message is None:
            return False
        if message[0] == "progress":
            if self._on_progress is not None:
                self._on_progress(message[1])
        else:
            self._results.append(message[1:])
        return True

    def stop(self) -> None:
        """End the child (pending calls are dropped)."""
        if self._child.poll() is None:
            self._child.stdin.close()
            try:
                self._child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._child.kill()
                self._child.wait()
        self._child.stdout.close()

    def _ended(self) -> StickslipError:
        return StickslipError(f"the second process ended (exit status {self._child.wait()})")


@contextlib.contextmanager
def call_aside(function: str, *args):
    """Run `function(*args)` in a second process while the body runs; yields `wait()`,
    which gives its result (waiting once). Leaving the body waits for the result (unless
    the body raised), then ends the process."""
    aside = Aside()
    try:
        aside.submit(function, *args)
        wait = functools.cache(aside.result)
        yield wait
        wait()
    finally:
        aside.stop()


def _write(stream: BinaryIO, value) -> None:
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def _read(stream: BinaryIO):
    """The next message, or None at the end of the stream."""
    head = _exactly(stream, _LENGTH.size)
    if head is None:
        return None
    data = _exactly(stream, _LENGTH.unpack(head)[0])
    return None if data is None else pickle.loads(data)


def _exactly(stream: BinaryIO, n: int) -> bytes | None:
    """n bytes from the stream (an unbuffered pipe may give fewer per read); None at its
    end."""
    parts, left = [], n
    while left:
        part = stream.read(left)
        if not part:
            return None
        parts.append(part)
        left -= len(part)
    return b"".join(parts)


class _Reporter:
    """The `done` callable of a call run with progress: sends the work done, at most every
    PROGRESS_INTERVAL seconds (and the rest when the call ends)."""

    def __init__(self, stdout: BinaryIO):
        self.stdout, self.count, self.sent = stdout, 0, time.monotonic()

    def __call__(self, n: int = 1) -> None:
        self.count += n
        if time.monotonic() - self.sent >= PROGRESS_INTERVAL:
            self.flush()

    def flush(self) -> None:
        if self.count:
            _write(self.stdout, ("progress", self.count))
        self.count, self.sent = 0, time.monotonic()


def _serve(stdin: BinaryIO, stdout: BinaryIO) -> None:
    while (call := _read(stdin)) is not None:
        function, args, progress = call
        module, name = function.split(":")
        reporter = _Reporter(stdout) if progress else None
        kwargs = {"done": reporter} if progress else {}
        try:
            value = getattr(importlib.import_module(module), name)(*args, **kwargs)
            message = ("result", True, value)
        except Exception as exc:  # noqa: BLE001 (sent to the parent, which raises it)
            message = ("result", False, exc)
        if reporter is not None:
            reporter.flush()
        try:
            _write(stdout, message)
        except (pickle.PicklingError, TypeError, AttributeError):
            exc = message[2]
            _write(stdout, ("result", False, StickslipError(f"{type(exc).__name__}: {exc}")))


if __name__ == "__main__":
    protocol = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything else written to stdout goes to stderr, not into the protocol
    _serve(sys.stdin.buffer, protocol)
