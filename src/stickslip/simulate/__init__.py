"""Running the protocol: the run loop, exact replay, the second process."""
