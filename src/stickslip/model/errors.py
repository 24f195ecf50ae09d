"""Errors that the command line reports as one line, without a traceback, and warnings
it prints as one line."""

from __future__ import annotations

import contextlib
import errno
import sys
import warnings


class StickslipError(Exception):
    """Base of every error a user can cause (bad config, bad file, unstable run)."""


class ConfigError(StickslipError, ValueError):
    """An invalid configuration: the message names the key and what is wrong."""


class InstabilityError(StickslipError, RuntimeError):
    """The simulation blew up: the message names the step and the particle."""


class DiskFullError(StickslipError):
    """The disk filled while a run was being written. The run file stays intact up to its
    last checkpoint, which held `samples` production samples (0: the run was still in
    `phase`, before production); `action` says how to go on once there is space again.
    """

    RESUME = "resume the run"  # the library's advice; the command line names its command

    def __init__(self, path, samples: int, phase: str, action: str = RESUME):
        self.path, self.samples, self.phase, self.action = str(path), samples, phase, action
        if samples:
            where = f"after {samples:,} samples (the file is intact up to them)"
        else:
            where = (f"in the {phase} phase, before the first sample (the file is intact "
                     "up to its last checkpoint)")  # fmt: skip
        super().__init__(f"{self.path}: the disk is full {where}; free space and {action}")

    def advising(self, action: str) -> DiskFullError:
        """The same error with another way to go on (the command line names its own)."""
        return DiskFullError(self.path, self.samples, self.phase, action)

    def __reduce__(self):  # a Dask task's error travels as a pickle
        return DiskFullError, (self.path, self.samples, self.phase, self.action)


def disk_full(exc: BaseException | None) -> bool:
    """Whether `exc`, or an error it was raised from or while handling, is a full disk
    (an OSError with errno ENOSPC, as h5py and the standard library raise it)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class StickslipWarning(UserWarning):
    """A result that holds but not as asked (a relaxation cut at its step limit, say)."""


@contextlib.contextmanager
def one_line_warnings():
    """Within: every StickslipWarning printed to stderr as "stickslip: warning: ...", each
    time it is raised (others as Python prints them). The command line runs under it, and
    so do the Dask tasks that simulate, whose output a worker passes on."""
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, StickslipWarning):
            print(f"stickslip: warning: {message}", file=sys.stderr)
        else:
            shown(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():  # restores the filters and showwarning on exit
        warnings.simplefilter("always", StickslipWarning)
        warnings.showwarning = show
        yield
