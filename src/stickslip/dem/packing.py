"""The initial cell: bidisperse disks placed at random without overlap between particle walls.

Geometry (units d): the bottom wall is a row of floor(Lx) small disks centred at y = 0,
touching (spacing Lx/floor(Lx) >= 1). System disks are placed by random sequential
addition at an area fraction of 0.4 in the band above it; the top wall is a row of small
disks spaced Lx/n_top apart, one diameter above the highest system disk. The pressure then
compresses the bed (see stickslip.simulate.run).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stickslip.dem.space import min_image
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

PLACEMENT_FRACTION = 0.4


def bidisperse_radii(n, large_fraction, large_diameter, rng):
    """Radii of n disks, exactly round(n * large_fraction) of them large, in random order."""
    n_large = round(n * large_fraction)
    radii = np.full(n, 0.5)
    radii[:n_large] = 0.5 * large_diameter
    return rng.permutation(radii)


@njit(cache=True, nogil=True)
def _sequential_addition(radii, lx, y0, height, candidates):
    """Place disks (largest first is the caller's choice) at the first non-overlapping
    candidate (x, y) fractions; returns positions and how many candidates were used."""
    n = radii.shape[0]
    pos = np.empty((n, 2))
    cell = 2 * radii.max()
    ncx = max(int(lx // cell), 1)
    ncy = int(height // cell) + 1
    head = -np.ones(ncx * ncy, np.int64)
    nxt = -np.ones(n, np.int64)
    used = 0
    for p in range(n):
        while True:
            if used >= candidates.shape[0]:
                return pos, -1
            x = candidates[used, 0] * lx
            y = y0 + radii[p] + candidates[used, 1] * (height - 2 * radii[p])
            used += 1
            cx = min(int(x / (lx / ncx)), ncx - 1)
            cy = min(int((y - y0) / cell), ncy - 1)
            free = True
            for oy in range(-1, 2):
                for ox in range(-1, 2):
                    c = (cy + oy) * ncx + (cx + ox) % ncx
                    if cy + oy < 0 or cy + oy >= ncy:
                        continue
                    q = head[c]
                    while q >= 0 and free:
                        dx = min_image(x - pos[q, 0], lx)
                        dy = y - pos[q, 1]
                        if dx * dx + dy * dy < (radii[p] + radii[q]) ** 2:
                            free = False
                        q = nxt[q]
            if free:
                break
        pos[p, 0] = x
        pos[p, 1] = y
        c = cy * ncx + cx
        nxt[p] = head[c]
        head[c] = p
    return pos, used


def random_placement(radii, lx, y0, rng):
    """Non-overlapping random positions (n, 2) of disks in a band [y0, y0 + h] of width lx."""
    height = math.pi * np.sum(radii**2) / (PLACEMENT_FRACTION * lx)
    for _ in range(20):
        pos, used = _sequential_addition(radii, lx, y0, height, rng.random((200 * len(radii), 2)))
        if used >= 0:
            return pos
        height *= 1.1
    raise RuntimeError("random placement failed")


def spatial_order(positions, band: float = 4.0):
    """Indices that sort disks row by row (rows `band` d high, by x within a row), so that
    neighbours sit close in memory: the pair loop then reads from cache (about 9 % faster
    at N = 10000, far more on several threads)."""
    return np.lexsort((positions[:, 0], np.floor(positions[:, 1] / band)))


def build_cell(n, large_fraction, large_diameter, lx, n_top, seed):
    """Radii, kinds and positions of a fresh cell, ordered system, bottom, top.

    Returns (positions (n_all, 2), radii (n_all,), kind (n_all,) int8).
    """
    rng = np.random.default_rng(seed)
    radii = bidisperse_radii(n, large_fraction, large_diameter, rng)
    system = random_placement(radii, lx, 0.5, rng)
    order = spatial_order(system)
    system, radii = system[order], radii[order]
    n_bottom = math.floor(lx)
    bottom = np.column_stack([(np.arange(n_bottom) + 0.5) * lx / n_bottom, np.zeros(n_bottom)])
    y_top = system[:, 1].max() + radii.max() + 1.0
    top = np.column_stack([(np.arange(n_top) + 0.5) * lx / n_top, np.full(n_top, y_top)])
    positions = np.concatenate([system, bottom, top])
    all_radii = np.concatenate([radii, np.full(n_bottom + n_top, 0.5)])
    kind = np.concatenate(
        [np.full(n, SYSTEM), np.full(n_bottom, BOTTOM), np.full(n_top, TOP)]
    ).astype(np.int8)
    return positions, all_radii, kind
