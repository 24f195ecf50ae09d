"""Errors that the command line reports as one line, without a traceback, and warnings
it prints as one line."""


class StickslipError(Exception):
    """Base of every error a user can cause (bad config, bad file, unstable run)."""


class ConfigError(StickslipError, ValueError):
    """An invalid configuration: the message names the key and what is wrong."""


class InstabilityError(StickslipError, RuntimeError):
    """The simulation blew up: the message names the step and the particle."""


class StickslipWarning(UserWarning):
    """A result that holds but not as asked (a relaxation cut at its step limit, say)."""
