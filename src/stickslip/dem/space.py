"""The cell's geometry: periodic in x with period lx, open in y (numba helpers)."""

from __future__ import annotations

import math

from numba import njit


@njit(inline="always")
def min_image(dx, lx):
    """dx (|dx| < lx) folded into [-lx/2, lx/2]."""
    if dx > 0.5 * lx:
        return dx - lx
    if dx < -0.5 * lx:
        return dx + lx
    return dx


@njit(inline="always")
def wrap(x, lx):
    """x folded into [0, lx): unchanged inside, exactly 0 where rounding would give lx."""
    if 0.0 <= x < lx:
        return x
    x -= lx * math.floor(x / lx)
    return 0.0 if x >= lx else x
