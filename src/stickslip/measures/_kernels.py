"""Numba kernels of the measures: key merging, contact geometry, percolation union-find.

Pure functions of arrays; no cells, frames or configuration objects.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from stickslip.dem.space import min_image


@njit(cache=True)
def _find(parent, offset, u):
    """Root of u and x(u) - x(root) (unwrapped), compressing the path on the way."""
    root = u
    total = 0.0
    while parent[root] != root:
        total += offset[root]
        root = parent[root]
    cur = u
    acc = total
    while cur != root:
        nxt = parent[cur]
        old = offset[cur]
        parent[cur] = root
        offset[cur] = acc
        acc -= old
        cur = nxt
    return root, total


@njit(cache=True)
def percolation_kernel(n, src, dst, dx, weights, at_bottom, at_top, box_width):
    """Add edges in the given order (strongest first); return (f_plr, f_ptb).

    src, dst: (E,) int64 vertex indices; dx: (E,) minimum-image x(dst) - x(src);
    at_bottom, at_top: (n,) bool vertex flags. A value stays 0.0 if it never happens.
    """
    parent = np.arange(n)
    offset = np.zeros(n)
    size = np.ones(n, dtype=np.int64)
    bottom = at_bottom.copy()
    top = at_top.copy()
    f_plr = 0.0
    f_ptb = 0.0
    found_lr = False
    found_tb = False
    half = 0.5 * box_width
    for e in range(len(src)):
        ru, ou = _find(parent, offset, src[e])
        rv, ov = _find(parent, offset, dst[e])
        # x(rv) - x(ru) implied by this edge
        shift = ou + dx[e] - ov
        if ru == rv:
            if not found_lr and abs(shift) > half:
                found_lr = True
                f_plr = weights[e]
        else:
            if size[ru] < size[rv]:
                ru, rv = rv, ru
                shift = -shift
            parent[rv] = ru
            offset[rv] = shift
            size[ru] += size[rv]
            bottom[ru] = bottom[ru] or bottom[rv]
            top[ru] = top[ru] or top[rv]
            if not found_tb and bottom[ru] and top[ru]:
                found_tb = True
                f_ptb = weights[e]
        if found_lr and found_tb:
            break
    return f_plr, f_ptb


@njit(cache=True)
def merge_forces(keys_a, f_a, keys_b, f_b):
    """Union of two sorted unique key arrays and the forces aligned on it (0 where missing).

    Returns (union (U,) int64, fa (U,), fb (U,)).
    """
    na, nb = len(keys_a), len(keys_b)
    union = np.empty(na + nb, dtype=np.int64)
    ua = np.zeros(na + nb)
    ub = np.zeros(na + nb)
    p = q = u = 0
    while p < na or q < nb:
        if q == nb or (p < na and keys_a[p] < keys_b[q]):
            union[u] = keys_a[p]
            ua[u] = f_a[p]
            p += 1
        elif p == na or keys_b[q] < keys_a[p]:
            union[u] = keys_b[q]
            ub[u] = f_b[q]
            q += 1
        else:
            union[u] = keys_a[p]
            ua[u] = f_a[p]
            ub[u] = f_b[q]
            p += 1
            q += 1
        u += 1
    return union[:u], ua[:u], ub[:u]


@njit(cache=True)
def member(keys_a, keys_b):
    """(len(keys_a),) bool: keys_a[k] in keys_b; both sorted and unique."""
    out = np.zeros(len(keys_a), dtype=np.bool_)
    q = 0
    for p in range(len(keys_a)):
        while q < len(keys_b) and keys_b[q] < keys_a[p]:
            q += 1
        out[p] = q < len(keys_b) and keys_b[q] == keys_a[p]
    return out


@njit(cache=True)
def geometry(positions, i, j, box_width):
    """Unit normals (E, 2) from j to i (minimum image in x) and centre distances (E,).

    A pair with coincident centres gets the normal (0, 0).
    """
    m = len(i)
    normal = np.zeros((m, 2))
    dist = np.empty(m)
    for c in range(m):
        dx = min_image(positions[i[c], 0] - positions[j[c], 0], box_width)
        dy = positions[i[c], 1] - positions[j[c], 1]
        r = np.sqrt(dx * dx + dy * dy)
        dist[c] = r
        if r > 0.0:
            normal[c, 0] = dx / r
            normal[c, 1] = dy / r
    return normal, dist
