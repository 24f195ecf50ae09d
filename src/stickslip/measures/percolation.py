"""Left-right and top-bottom percolation thresholds of a weighted network (paper Sec. 3.2).

Edges are added strongest first (union-find). Each vertex keeps its unwrapped x offset to
the root of its cluster, built from minimum-image x differences of the particle positions:
an edge that closes a cycle with a nonzero net x displacement (a multiple of the box width)
makes its cluster wrap around the periodic x direction. Touching x = 0 and x = Lx is not
enough. Top-bottom percolation is a cluster holding a `bottom` and a `top` vertex.

The threshold is the weight of the edge whose addition first percolates, i.e. the largest
f such that the edges with weight >= f percolate (the supremum of the f for which the edges
with weight > f do). It does not depend on the order of equal weights. 0.0 if never.
"""

from __future__ import annotations

import numpy as np

from stickslip.dem.space import min_image_array
from stickslip.measures._kernels import percolation_kernel


def _vertex_flags(n: int, idx) -> np.ndarray:
    flags = np.zeros(n, dtype=np.bool_)
    idx = np.asarray(idx, dtype=np.int64)
    if idx.size:
        flags[idx] = True
    return flags


def percolation_thresholds(edges, weights, x, box_width: float, bottom, top) -> tuple[float, float]:
    """(f_plr, f_ptb) of the network, in the units of `weights`.

    edges: (E, 2) int vertex indices; weights: (E,) float; x: (n,) x positions (units d) of
    the vertices, n > max vertex index; box_width: periodic length Lx (d); bottom, top:
    indices of the vertices touching the bottom / top wall. Percolation is only checked when
    an edge is added (a vertex in both sets percolates with its first edge).
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    weights = np.asarray(weights, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if len(edges) != len(weights):
        raise ValueError("edges and weights differ in length")
    n = len(x)
    order = np.argsort(-weights)  # ties in any order: same result
    src = edges[order, 0]
    dst = edges[order, 1]
    dx = min_image_array(x[dst] - x[src], float(box_width))
    f_plr, f_ptb = percolation_kernel(
        n,
        src,
        dst,
        dx,
        weights[order],
        _vertex_flags(n, bottom),
        _vertex_flags(n, top),
        float(box_width),
    )
    return float(f_plr), float(f_ptb)
