"""Errors that the command line reports as one line, without a traceback, and warnings
it prints as one line."""

import contextlib
import sys
import warnings


class StickslipError(Exception):
    """Base of every error a user can cause (bad config, bad file, unstable run)."""


class ConfigError(StickslipError, ValueError):
    """An invalid configuration: the message names the key and what is wrong."""


class InstabilityError(StickslipError, RuntimeError):
    """The simulation blew up: the message names the step and the particle."""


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
