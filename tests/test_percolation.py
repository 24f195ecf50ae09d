import numpy as np
import pytest

from measure_fixtures import brute_force_percolation, make_cell, make_frame
from stickslip.measures import dfn_percolation, percolation_thresholds
from stickslip.model.frame import BOTTOM, SYSTEM, TOP


def test_ring_wrapping_periodic_box_percolates_left_right():
    # five vertices on a line, ring closed across x = 0 / x = 10: net displacement 10
    x = np.array([0.5, 2.5, 4.5, 6.5, 8.5])
    edges = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)]
    weights = [5.0, 1.0, 3.0, 4.0, 2.0]
    # the ring closes when its weakest edge enters
    assert percolation_thresholds(edges, weights, x, 10.0, [], []) == (1.0, 0.0)


def test_ring_touching_both_ends_without_wrapping_does_not():
    # a closed rectangle spanning x = 0.5 .. 9.5 that never crosses the boundary
    x = np.array([0.5, 3.0, 5.5, 8.0, 9.5, 9.5, 8.0, 5.5, 3.0, 0.5])
    ring = [(k, k + 1) for k in range(9)] + [(0, 9)]
    weights = np.arange(10, 20, dtype=float)
    assert percolation_thresholds(ring, weights, x, 10.0, [], [])[0] == 0.0
    # one edge across the boundary (dx = +1) closes a wrapping cycle
    edges = ring + [(4, 0)]
    weights = np.append(weights, 0.7)
    assert percolation_thresholds(edges, weights, x, 10.0, [], [])[0] == 0.7


def test_top_bottom_path():
    x = np.array([1.0, 1.5, 2.0, 2.5, 7.0])
    edges = [(0, 1), (1, 2), (2, 3), (3, 4)]
    weights = [3.0, 1.0, 2.0, 9.0]
    assert percolation_thresholds(edges, weights, x, 10.0, [0], [3]) == (0.0, 1.0)
    # several wall vertices: the strongest route wins
    edges = edges + [(0, 4)]
    weights = weights + [4.0]
    assert percolation_thresholds(edges, weights, x, 10.0, [0], [3])[1] == 4.0
    assert percolation_thresholds(edges, weights, x, 10.0, [0], [])[1] == 0.0


def test_order_of_edges_does_not_matter():
    rng = np.random.default_rng(3)
    x, edges, w = _random_network(rng)
    bottom, top = np.arange(5), np.arange(35, 40)
    ref = percolation_thresholds(edges, w, x, 6.0, bottom, top)
    perm = rng.permutation(len(w))
    assert percolation_thresholds(edges[perm], w[perm], x, 6.0, bottom, top) == ref
    assert percolation_thresholds(edges[:, ::-1], w, x, 6.0, bottom, top) == ref


def test_empty_network():
    assert percolation_thresholds(np.zeros((0, 2), int), [], [0.0, 1.0], 10.0, [0], [1]) == (
        0.0,
        0.0,
    )


def _random_network(rng, n=40, width=6.0, height=6.0, cutoff=1.6):
    """Random points in a periodic-x box, edges between points closer than `cutoff`."""
    x = rng.uniform(0, width, n)
    y = np.sort(rng.uniform(0, height, n))
    dx = x[:, None] - x[None, :]
    dx -= width * np.round(dx / width)
    close = np.hypot(dx, y[:, None] - y[None, :]) < cutoff
    i, j = np.nonzero(np.triu(close, k=1))
    w = np.round(rng.exponential(1.0, len(i)), 1)  # ties on purpose
    return x, np.stack([i, j], 1), w


@pytest.mark.parametrize("seed", range(40))
def test_equals_brute_force_on_random_networks(seed):
    rng = np.random.default_rng(seed)
    cutoff = 0.9 + 0.8 * rng.random()  # some networks percolate, some do not
    x, edges, w = _random_network(rng, cutoff=cutoff)
    bottom, top = np.arange(6), np.arange(34, 40)  # y sorted: low and high vertices
    got = percolation_thresholds(edges, w, x, 6.0, bottom, top)
    assert got == brute_force_percolation(x, edges, w, 6.0, bottom, top)


def test_brute_force_cases_cover_both_outcomes():
    outcomes = set()
    for seed in range(40):
        rng = np.random.default_rng(seed)
        cutoff = 0.9 + 0.8 * rng.random()
        x, edges, w = _random_network(rng, cutoff=cutoff)
        f_lr, f_tb = percolation_thresholds(edges, w, x, 6.0, np.arange(6), np.arange(34, 40))
        outcomes.add((f_lr > 0, f_tb > 0))
    assert len(outcomes) == 4


def test_dfn_wall_contact_at_either_time_counts():
    # 0 touches the bottom only at t, 2 touches the top only at t+1: a chain 0-1-2 joins them
    cell = make_cell([0.5] * 5, [SYSTEM] * 3 + [BOTTOM, TOP])
    pos = [(1.0, 1.0), (1.0, 2.0), (1.0, 3.0), (1.0, 0.0), (1.0, 4.0)]
    a = make_frame(cell, pos, [(0, 1, 1.0, 0.0), (1, 2, 2.0, 0.0), (0, 3, 1.0, 0.0)])
    b = make_frame(cell, pos, [(0, 1, 1.5, 0.0), (1, 2, 2.75, 0.0), (2, 4, 1.0, 0.0)])
    # DFN weights: (0,1) 0.5, (1,2) 0.75; the path closes at 0.5
    assert dfn_percolation(cell, a, b) == (0.0, 0.5)
    only_a = make_frame(cell, pos, [(0, 1, 1.5, 0.0), (1, 2, 2.75, 0.0)])
    assert dfn_percolation(cell, a, only_a) == (0.0, 0.0)
