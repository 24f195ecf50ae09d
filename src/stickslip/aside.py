"""Work in a second process, beside this one: `python -m stickslip.aside`.

The parent sends calls (a module-level function by name, and its arguments); the child
answers each with the function's result, in order. A plain child process with pipes, not
multiprocessing: it never imports the caller's main module, so a script without a main
guard works too. Messages are pickles, each after its length (8 bytes, little-endian).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import struct
import subprocess
import sys
from typing import BinaryIO

from stickslip.errors import StickslipError

_LENGTH = struct.Struct("<Q")


class Aside:
    """A child process running calls in submission order; `result` returns the oldest."""

    def __init__(self):
        self._child = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                       stdout=subprocess.PIPE)  # fmt: skip
        self.pending = 0

    def submit(self, function: str, *args) -> None:
        """Call `function` ('package.module:name') with args in the child."""
        try:
            _write(self._child.stdin, (function, args))
        except BrokenPipeError:
            raise self._ended() from None
        self.pending += 1

    def result(self):
        """The oldest pending call's result (waits for it); raises what the call raised."""
        if not self.pending:
            raise RuntimeError("no call is pending")
        self.pending -= 1
        message = _read(self._child.stdout)
        if message is None:
            raise self._ended()
        ok, value = message
        if not ok:
            raise value
        return value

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


class Call:
    """One call running aside (`call_aside`); `wait()` gives its result (once computed)."""

    def __init__(self, aside: Aside):
        self._aside, self._done, self._value = aside, False, None

    def wait(self):
        if not self._done:
            self._value, self._done = self._aside.result(), True
        return self._value


@contextlib.contextmanager
def call_aside(function: str, *args):
    """Run `function(*args)` in a second process while the body runs; yields its `Call`.
    Leaving the body waits for the result (unless the body raised), then ends the process."""
    aside = Aside()
    try:
        aside.submit(function, *args)
        call = Call(aside)
        yield call
        call.wait()
    finally:
        aside.stop()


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
    while (call := _read(stdin)) is not None:
        module, name = call[0].split(":")
        try:
            _write(stdout, (True, getattr(importlib.import_module(module), name)(*call[1])))
        except Exception as exc:  # noqa: BLE001 (sent to the parent, which raises it)
            try:
                _write(stdout, (False, exc))
            except (pickle.PicklingError, TypeError, AttributeError):
                _write(stdout, (False, StickslipError(f"{type(exc).__name__}: {exc}")))


if __name__ == "__main__":
    protocol = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything else written to stdout goes to stderr, not into the protocol
    _serve(sys.stdin.buffer, protocol)
