"""Persistent homology of force networks and exact 2-Wasserstein distances (paper Sec. 3.3).

Conventions (see docs/topology.md):

- Superlevel filtration of a weighted graph: as the threshold T falls, an edge is present
  when its weight >= T; a vertex enters with its strongest edge (isolated vertices never
  appear). Default complex: the flag (clique) complex, a triangle is filled when its
  weakest edge enters; `triangles=False` is the plain graph.
- PD0 by the elder rule; components that never die get death 0. Points of zero length are
  dropped; then every PD1 death is set to 0 (so a loop's lifespan is its birth). Every
  point is (birth, death) with birth > death >= 0, in the units of the weights.
- W2: the exact 2-Wasserstein distance, L-infinity ground metric, a point may go to the
  diagonal at cost (b - d) / 2.
"""

from __future__ import annotations

import numpy as np

from stickslip.measures._topology_kernels import (
    persistence_kernel,
    w2_squared_1d_kernel,
    w2_squared_kernel,
)

_NEAREST = 12  # first candidate partners of each point (L-inf); any value gives the same result
_MAX_ROUNDS = 1000
# rounding allowed in the certificate's sums, per point, relative to the cost scale: a
# wrong matching leaves a gap of the order of a cost, about 1e-3 and up
_SLACK_PER_POINT = 1e-9


def persistence(n_vertices: int, edges, weights, *, triangles: bool = True):
    """(pd0, pd1) of the superlevel filtration of a weighted network.

    n_vertices: number of vertices (indices 0 .. n_vertices-1); edges: (E, 2) int vertex
    indices, no self-loops, each undirected pair at most once; weights: (E,) float >= 0.
    triangles: fill 3-cliques (flag complex, default) or not (plain graph).
    Returns two (k, 2) float64 arrays of (birth, death), birth > death; PD1 deaths are 0.
    Order of points: PD0 by death (strongest first), then the essential classes; PD1 by
    birth, strongest first.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    weights = np.asarray(weights, dtype=np.float64).reshape(-1)
    if len(weights) != len(edges):
        raise ValueError("edges and weights differ in length")
    if len(edges) and (edges.min() < 0 or edges.max() >= n_vertices):
        raise ValueError("edge index out of range")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError("weights must be finite and >= 0")
    order = np.argsort(-weights, kind="stable")
    src = np.ascontiguousarray(edges[order, 0])
    dst = np.ascontiguousarray(edges[order, 1])
    pd0, pd1, status = persistence_kernel(
        int(n_vertices), src, dst, np.ascontiguousarray(weights[order]), bool(triangles)
    )
    if status == 1:
        raise ValueError("self-loop in edges")
    if status == 2:
        raise ValueError("duplicate edge in edges")
    return pd0, pd1


def total_persistence(pd) -> float:
    """Sum of lifespans (birth - death) of a (k, 2) diagram, in the units of the weights."""
    pd = np.asarray(pd, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(pd[:, 0] - pd[:, 1]))


def _as_diagram(pd) -> np.ndarray:
    pd = np.asarray(pd, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(pd)):
        raise ValueError("diagram points must be finite (essential classes: death 0)")
    return pd


def wasserstein(pd_a, pd_b, *, nearest: int = _NEAREST) -> float:
    """Exact 2-Wasserstein distance between two (k, 2) diagrams, L-infinity ground metric.

    sqrt(min over partial matchings of sum of squared costs): a matched pair costs
    max(|b1 - b2|, |d1 - d2|), an unmatched point |b - d| / 2. The optimal matching comes
    with an LP-duality certificate checked against every pair of points, so the result is
    the optimum (to floating-point rounding), not an approximation. Units of the diagrams.
    nearest (>= 1): the first round's candidate partners of each point (docs/topology.md);
    it changes the work only, never the result (diagrams with every death 0 do not use it).
    """
    if nearest < 1:
        raise ValueError(f"nearest must be >= 1, got {nearest}")
    a = _as_diagram(pd_a)
    b = _as_diagram(pd_b)
    if len(a) == 0 or len(b) == 0:
        c = np.concatenate([a, b])
        return float(np.sqrt(np.sum((0.5 * (c[:, 0] - c[:, 1])) ** 2)))
    if not (np.any(a[:, 1]) or np.any(b[:, 1])):  # all deaths 0 (PD1): 1D alignment DP
        w2sq = w2_squared_1d_kernel(a[:, 0].copy(), b[:, 0].copy())
        return float(np.sqrt(max(w2sq, 0.0)))
    w2sq, rounds, slack = w2_squared_kernel(
        np.ascontiguousarray(a[:, 0]),
        np.ascontiguousarray(a[:, 1]),
        np.ascontiguousarray(b[:, 0]),
        np.ascontiguousarray(b[:, 1]),
        int(nearest),
        _MAX_ROUNDS,
    )
    if rounds < 0:
        raise RuntimeError("W2 certificate did not converge")
    if slack > _SLACK_PER_POINT * (len(a) + len(b)):
        raise RuntimeError(f"W2 certificate failed: a duality gap of {slack:.3g} of the "
                           "cost scale (the matching is not optimal)")  # fmt: skip
    return float(np.sqrt(max(w2sq, 0.0)))
