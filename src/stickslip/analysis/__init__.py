"""What a run's series and tables say: slips, epochs, effects, windows, the verdict."""

from stickslip._moved import forwarder

__getattr__ = forwarder(__name__)  # the names of the module this package replaced (deprecated)
