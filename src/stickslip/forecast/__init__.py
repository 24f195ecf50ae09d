"""Slip forecasts from the precursor measures."""

from stickslip._moved import forwarder

__getattr__ = forwarder(__name__)  # the names of the module this package replaced (deprecated)
