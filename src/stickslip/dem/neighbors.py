"""Verlet pair lists built from a cell grid, periodic in x (numba kernels, O(N)).

A pair (i, j) always has i a system particle and i < j; wall-wall pairs never occur.
The list is sorted by (i, j), so the pairs of particle i are pi[start[i]:start[i+1]], and
tangential histories move from an old list to a new one by merging sorted keys.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from stickslip.dem.space import min_image

MAX_HALF_NEIGHBORS = 48  # per particle, within the cutoff and with a larger index


@njit(cache=True, nogil=True)
def _cell_grid(pos, lx, cell_size):
    """Counting sort of particles into cells; returns grid shape, cell of each, CSR."""
    n = pos.shape[0]
    ncx = max(int(lx // cell_size), 1)
    width = lx / ncx
    ymin = pos[:, 1].min()
    ncy = int((pos[:, 1].max() - ymin) // cell_size) + 1
    cell = np.empty(n, np.int64)
    for p in range(n):
        cx = min(int(pos[p, 0] / width), ncx - 1)
        cx = max(cx, 0)
        cy = int((pos[p, 1] - ymin) / cell_size)
        cell[p] = cy * ncx + cx
    counts = np.zeros(ncx * ncy + 1, np.int64)
    for p in range(n):
        counts[cell[p] + 1] += 1
    cstart = np.cumsum(counts)
    fill = cstart[:-1].copy()
    members = np.empty(n, np.int64)
    for p in range(n):
        members[fill[cell[p]]] = p
        fill[cell[p]] += 1
    return ncx, ncy, cell, cstart, members


@njit(cache=True, nogil=True)
def _insertion_sort(a, m):
    for s in range(1, m):
        v = a[s]
        t = s - 1
        while t >= 0 and a[t] > v:
            a[t + 1] = a[t]
            t -= 1
        a[t + 1] = v


@njit(parallel=True, cache=True, nogil=True)
def build_pairs(pos, radius, n_sys, lx, skin):
    """Pairs (i < j, i a system particle) closer than R_i + R_j + skin.

    pos: (n, 2) positions with x in [0, lx); radius: (n,). Returns (pi, pj, start, overflow)
    with start (n_sys+1,) the CSR offsets of each i; overflow > 0 when a particle has more
    than MAX_HALF_NEIGHBORS candidates (the list is then unusable).
    """
    rmax = radius.max()
    cell_size = 2 * rmax + skin
    ncx, ncy, cell, cstart, members = _cell_grid(pos, lx, cell_size)
    nbx = 3 if ncx >= 3 else ncx  # fewer than 3 columns: visit each column once
    buf = np.empty((n_sys, MAX_HALF_NEIGHBORS), np.int32)
    count = np.zeros(n_sys, np.int64)
    overflow = 0
    for i in prange(n_sys):
        cy0 = cell[i] // ncx
        cx0 = cell[i] % ncx
        m = 0
        for oy in range(-1, 2):
            cy = cy0 + oy
            if cy < 0 or cy >= ncy:
                continue
            for ox in range(nbx):
                cx = (cx0 + ox - 1) % ncx if nbx == 3 else ox
                c = cy * ncx + cx
                for s in range(cstart[c], cstart[c + 1]):
                    j = members[s]
                    if j <= i:
                        continue
                    dx = min_image(pos[i, 0] - pos[j, 0], lx)
                    dy = pos[i, 1] - pos[j, 1]
                    cut = radius[i] + radius[j] + skin
                    if dx * dx + dy * dy < cut * cut:
                        if m < MAX_HALF_NEIGHBORS:
                            buf[i, m] = j
                        m += 1
        count[i] = m
        if m > MAX_HALF_NEIGHBORS:
            overflow += 1
    start = np.zeros(n_sys + 1, np.int64)
    if overflow > 0:
        return np.empty(0, np.int32), np.empty(0, np.int32), start, overflow
    for i in range(n_sys):
        start[i + 1] = start[i] + count[i]
    pi = np.empty(start[n_sys], np.int32)
    pj = np.empty(start[n_sys], np.int32)
    for i in prange(n_sys):
        m = count[i]
        _insertion_sort(buf[i], m)
        for s in range(m):
            pi[start[i] + s] = i
            pj[start[i] + s] = buf[i, s]
    return pi, pj, start, overflow


@njit(cache=True, nogil=True)
def transpose_pairs(pj, n):
    """For each particle q, the pair indices k with pj[k] == q, in increasing k (CSR)."""
    tstart = np.zeros(n + 1, np.int64)
    for k in range(pj.shape[0]):
        tstart[pj[k] + 1] += 1
    for q in range(n):
        tstart[q + 1] += tstart[q]
    fill = tstart[:-1].copy()
    tlist = np.empty(pj.shape[0], np.int64)
    for k in range(pj.shape[0]):
        tlist[fill[pj[k]]] = k
        fill[pj[k]] += 1
    return tstart, tlist


@njit(cache=True, nogil=True)
def carry_history(old_pi, old_pj, old_hist, new_pi, new_pj, n):
    """Tangential histories of the new list: the old value of the same pair, else 0."""
    new_hist = np.zeros(new_pi.shape[0])
    a = 0
    for b in range(new_pi.shape[0]):
        key = np.int64(new_pi[b]) * n + new_pj[b]
        while a < old_pi.shape[0] and np.int64(old_pi[a]) * n + old_pj[a] < key:
            a += 1
        if a < old_pi.shape[0] and np.int64(old_pi[a]) * n + old_pj[a] == key:
            new_hist[b] = old_hist[a]
    return new_hist
