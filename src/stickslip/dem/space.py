"""The cell's geometry: periodic in x with period lx, open in y (numba helpers)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(inline="always")
def min_image(dx, lx):
    """dx (|dx| < 1.5 lx) folded into [-lx/2, lx/2]: the minimum image in x. Every
    periodic x difference of the package, compiled or not, goes through here."""
    if dx > 0.5 * lx:
        return dx - lx
    if dx < -0.5 * lx:
        return dx + lx
    return dx


@njit(cache=True)
def min_image_array(dx, lx):
    """`min_image` of every element of a 1D array (|dx| < 1.5 lx), as a new array."""
    out = np.empty_like(dx)
    for k in range(dx.shape[0]):
        out[k] = min_image(dx[k], lx)
    return out


@njit(inline="always")
def wrap(x, lx):
    """x folded into [0, lx): unchanged inside, exactly 0 where rounding would give lx."""
    if 0.0 <= x < lx:
        return x
    x -= lx * math.floor(x / lx)
    return 0.0 if x >= lx else x
