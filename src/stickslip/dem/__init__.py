"""The DEM engine: numba kernels (contact, integrate, neighbors, step, space) and the
System object that orchestrates them."""

import hashlib
from functools import cache
from importlib import resources


@cache
def engine_fingerprint() -> str:
    """A hash of the engine's source: runs made by the same engine build replay bit for
    bit; a different build gives (chaotically) different trajectories."""
    digest = hashlib.sha256()
    for name in sorted(resources.files(__name__).iterdir(), key=lambda f: f.name):
        if name.name.endswith(".py"):
            digest.update(name.read_bytes())
    return digest.hexdigest()[:16]
