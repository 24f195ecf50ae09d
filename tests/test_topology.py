"""Persistence diagrams and W2 of weighted networks: hand-computed cases and cross-checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from stickslip.measures._topology_kernels import w2_squared_kernel
from stickslip.measures.topology import persistence, total_persistence, wasserstein


@pytest.fixture(scope="module")
def gudhi():
    """GUDHI, for the cross-checks only (the hand-computed cases run without it)."""
    return pytest.importorskip("gudhi")


def _sorted(pd):
    pd = np.asarray(pd, dtype=np.float64).reshape(-1, 2)
    return pd[np.lexsort((pd[:, 1], pd[:, 0]))]


def _assert_pd(got, expected):
    np.testing.assert_array_equal(_sorted(got), _sorted(expected))


# ---------------------------------------------------------------- hand-computed diagrams


def test_path_elder_rule():
    # 0 -3- 1 -1- 2 -2- 3: components born at 3 and 2 merge at 1, the younger dies
    pd0, pd1 = persistence(4, [[0, 1], [1, 2], [2, 3]], [3.0, 1.0, 2.0])
    _assert_pd(pd0, [[3, 0], [2, 1]])
    _assert_pd(pd1, [])


def test_triangle_with_tail_flag_vs_plain():
    edges = [[0, 1], [1, 2], [0, 2], [2, 3]]
    w = [5.0, 4.0, 3.0, 2.0]
    pd0, pd1 = persistence(4, edges, w)
    _assert_pd(pd0, [[5, 0]])
    _assert_pd(pd1, [])  # the 3-loop is filled when its weakest edge enters
    pd0, pd1 = persistence(4, edges, w, triangles=False)
    _assert_pd(pd0, [[5, 0]])
    _assert_pd(pd1, [[3, 0]])


def test_square_with_diagonal_flag_vs_plain():
    edges = [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]]
    w = [4.0, 3.0, 2.0, 1.0, 5.0]
    pd0, pd1 = persistence(4, edges, w)
    _assert_pd(pd0, [[5, 0]])
    _assert_pd(pd1, [])  # both loops are 3-cycles, filled at once
    _, pd1 = persistence(4, edges, w, triangles=False)
    _assert_pd(pd1, [[3, 0], [1, 0]])


def test_two_components_and_isolated_vertex():
    pd0, pd1 = persistence(5, [[0, 1], [2, 3]], [2.0, 1.0])
    _assert_pd(pd0, [[2, 0], [1, 0]])  # vertex 4 never appears
    _assert_pd(pd1, [])


@pytest.mark.parametrize("flag", [True, False])
def test_square_loop_survives(flag):
    # components born at 4 and 3 merge at 2; the 4-cycle closes at 1 and is never filled
    edges = [[0, 1], [2, 3], [1, 2], [3, 0]]
    pd0, pd1 = persistence(4, edges, [4.0, 3.0, 2.0, 1.0], triangles=flag)
    _assert_pd(pd0, [[4, 0], [3, 2]])
    _assert_pd(pd1, [[1, 0]])


def test_ring_wrapping_around():
    # triangulated band of 8 vertices closed into a ring: ring edges (i, i+1) weigh 10 + i,
    # chords (i, i+2) 1 + i/10. The wrapping loop (born at 10) survives in the flag complex;
    # every chord loop is a filled triangle.
    ring = [[i, (i + 1) % 8] for i in range(8)]
    chords = [[i, (i + 2) % 8] for i in range(8)]
    w = [10.0 + i for i in range(8)] + [1.0 + 0.1 * i for i in range(8)]
    pd0, pd1 = persistence(8, ring + chords, w)
    _assert_pd(pd0, [[17, 0]])
    _assert_pd(pd1, [[10, 0]])
    _, pd1 = persistence(8, ring + chords, w, triangles=False)
    _assert_pd(pd1, [[10, 0]] + [[1.0 + 0.1 * i, 0] for i in range(8)])


def test_zero_weights_and_ties():
    # all weights equal: one component, the 4-cycle survives, both 3-cycles die at once
    edges = [[0, 1], [1, 2], [2, 0], [2, 3], [3, 4], [4, 5], [5, 2], [6, 7]]
    pd0, pd1 = persistence(8, edges, [1.0] * 7 + [0.0])
    _assert_pd(pd0, [[1, 0]])  # the edge of weight 0 gives a zero-length component
    _assert_pd(pd1, [[1, 0]])


def test_invalid_edges():
    with pytest.raises(ValueError):
        persistence(3, [[0, 1], [1, 0]], [1.0, 2.0])
    with pytest.raises(ValueError):
        persistence(3, [[1, 1]], [1.0])
    with pytest.raises(ValueError):
        persistence(2, [[0, 2]], [1.0])
    with pytest.raises(ValueError):
        persistence(2, [[0, 1]], [-1.0])


def test_total_persistence():
    assert total_persistence([[3.0, 1.0], [2.0, 0.0]]) == 4.0
    assert total_persistence(np.empty((0, 2))) == 0.0


# -------------------------------------------------------------------- GUDHI cross-check


def _gudhi_persistence(gudhi, n, edges, w, flag):
    st = gudhi.SimplexTree()
    for (u, v), x in zip(np.asarray(edges).tolist(), np.asarray(w).tolist(), strict=True):
        st.insert([u, v], -x)
    st.make_filtration_non_decreasing()  # a vertex enters with its strongest edge
    if flag:
        st.expansion(2)  # a triangle enters with its weakest edge
    st.persistence(homology_coeff_field=2, min_persistence=-1, persistence_dim_max=True)
    out = []
    for dim in (0, 1):
        pts = []
        for b, d in st.persistence_intervals_in_dimension(dim):
            if b == d:
                continue  # zero length
            birth = -b
            death = 0.0 if (dim == 1 or np.isinf(d)) else -d
            if birth != death:
                pts.append((birth, death))
        out.append(np.array(pts).reshape(-1, 2))
    return out


def _random_graph(rng, n, p, integer_weights):
    iu, ju = np.triu_indices(n, 1)
    keep = rng.random(len(iu)) < p
    edges = np.stack([iu[keep], ju[keep]], 1)
    if integer_weights:
        w = rng.integers(0, 4, len(edges)).astype(np.float64)
    else:
        w = rng.exponential(1.0, len(edges))
    return edges, w


def _contact_graph(rng, nx=12, ny=12, jitter=0.12, cut=1.1):
    """Jittered triangular packing, periodic in x (not planar), contacts below `cut`."""
    j, i = np.mgrid[0:ny, 0:nx]
    x = (i + 0.5 * (j % 2)).ravel() + rng.normal(0, jitter, nx * ny)
    y = (j * np.sqrt(3) / 2).ravel() + rng.normal(0, jitter, nx * ny)
    tree = cKDTree(np.stack([x % nx, y - y.min()], 1), boxsize=[nx, 1e9])
    edges = np.array(sorted(tree.query_pairs(cut)))
    return nx * ny, edges, rng.exponential(1.0, len(edges))


@pytest.mark.parametrize("flag", [True, False])
def test_equals_gudhi_on_random_graphs(gudhi, flag):
    rng = np.random.default_rng(1)
    for t in range(120):
        n = int(rng.integers(2, 22))
        edges, w = _random_graph(rng, n, rng.uniform(0.1, 0.8), integer_weights=t % 2 == 0)
        got = persistence(n, edges, w, triangles=flag)
        ref = _gudhi_persistence(gudhi, n, edges, w, flag)
        for k in (0, 1):
            _assert_pd(got[k], ref[k])


@pytest.mark.parametrize("flag", [True, False])
def test_equals_gudhi_on_contact_like_graphs(gudhi, flag):
    rng = np.random.default_rng(2)
    for _ in range(4):
        n, edges, w = _contact_graph(rng)
        got = persistence(n, edges, w, triangles=flag)
        ref = _gudhi_persistence(gudhi, n, edges, w, flag)
        assert len(ref[1]) > 0
        for k in (0, 1):
            _assert_pd(got[k], ref[k])


# ------------------------------------------------------------------------------------ W2


def _w2_reference(a, b):
    """Exact W2 by scipy's assignment on the diagonal-augmented squared-cost matrix."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    n, m = len(a), len(b)
    if n + m == 0:
        return 0.0
    da = (0.5 * (a[:, 0] - a[:, 1])) ** 2
    db = (0.5 * (b[:, 0] - b[:, 1])) ** 2
    big = 1e6 * (1.0 + da.sum() + db.sum())
    cost = np.full((n + m, n + m), big)
    cost[:n, :m] = (
        np.maximum(np.abs(a[:, None, 0] - b[None, :, 0]), np.abs(a[:, None, 1] - b[None, :, 1]))
        ** 2
    )
    cost[np.arange(n), m + np.arange(n)] = da
    cost[n + np.arange(m), np.arange(m)] = db
    cost[n:, m:] = 0.0
    r, c = linear_sum_assignment(cost)
    return float(np.sqrt(cost[r, c].sum()))


def _random_diagram(rng, k, deaths_zero):
    b = rng.exponential(1.0, k)
    d = np.zeros(k) if deaths_zero else b * rng.random(k)
    return np.stack([b, d], 1)


def _perturbed(rng, pd, deaths_zero):
    q = pd * (1.0 + 0.02 * rng.standard_normal(pd.shape))
    if deaths_zero:
        q[:, 1] = 0.0
    q[:, 1] = np.minimum(q[:, 1], q[:, 0])
    return q[rng.random(len(q)) < 0.9]


@pytest.mark.parametrize("deaths_zero", [True, False])
def test_w2_equals_assignment_reference(deaths_zero):
    rng = np.random.default_rng(3)
    for t in range(150):
        a = _random_diagram(rng, int(rng.integers(0, 30)), deaths_zero)
        if t % 2 and len(a):
            b = _perturbed(rng, a, deaths_zero)
        else:
            b = _random_diagram(rng, int(rng.integers(0, 30)), deaths_zero)
        ref = _w2_reference(a, b)
        assert wasserstein(a, b) == pytest.approx(ref, rel=1e-12, abs=1e-300)


def test_w2_larger_close_diagrams():
    rng = np.random.default_rng(4)
    for deaths_zero in (True, False):
        a = _random_diagram(rng, 250, deaths_zero)
        b = _perturbed(rng, a, deaths_zero)
        assert wasserstein(a, b) == pytest.approx(_w2_reference(a, b), rel=1e-12)


def test_w2_general_solver_on_flat_diagrams():
    # a diagram with one nonzero death goes through the general solver; compare with DP
    rng = np.random.default_rng(5)
    a = _random_diagram(rng, 60, True)
    b = _perturbed(rng, a, True)
    tiny = np.array([[1e-9, 5e-10]])
    assert wasserstein(np.vstack([a, tiny]), np.vstack([b, tiny])) == pytest.approx(
        wasserstein(a, b), rel=1e-12
    )


def test_w2_special_cases():
    a = np.array([[3.0, 1.0], [2.0, 0.0]])
    assert wasserstein(a, a) == 0.0
    assert wasserstein(np.empty((0, 2)), np.empty((0, 2))) == 0.0
    assert wasserstein(a, np.empty((0, 2))) == pytest.approx(np.sqrt(1.0 + 1.0))
    assert wasserstein([[3.0, 1.0]], [[3.5, 1.0]]) == pytest.approx(0.5)
    # far apart: both to the diagonal, sqrt(0.5^2 + 0.5^2)
    assert wasserstein([[1.0, 0.0]], [[9.0, 8.0]]) == pytest.approx(np.sqrt(0.5))
    assert wasserstein([[2.0, 0.0]], [[2.5, 0.0]]) == pytest.approx(0.5)


def test_w2_metric_properties():
    rng = np.random.default_rng(6)
    for deaths_zero in (True, False):
        for _ in range(30):
            a, b, c = (_random_diagram(rng, int(rng.integers(0, 20)), deaths_zero) for _ in "abc")
            ab, ba = wasserstein(a, b), wasserstein(b, a)
            assert ab == pytest.approx(ba, rel=1e-12, abs=1e-300)
            assert ab <= wasserstein(a, c) + wasserstein(c, b) + 1e-12


def test_w2_of_network_diagrams():
    rng = np.random.default_rng(7)
    n, edges, w = _contact_graph(rng, nx=16, ny=16)
    w2 = np.clip(w * (1 + 0.01 * rng.standard_normal(len(w))), 0, None)
    pa, pb = persistence(n, edges, w), persistence(n, edges[5:], w2[5:])
    for k in (0, 1):
        assert wasserstein(pa[k], pb[k]) == pytest.approx(_w2_reference(pa[k], pb[k]), rel=1e-12)


def test_w2_of_decorrelated_network_diagrams():
    # the hard case: the forces of the second frame are unrelated to the first (inside a
    # slip), so optimal partners are far apart and the certificate needs several rounds
    rng = np.random.default_rng(8)
    n, edges, w = _contact_graph(rng, nx=18, ny=18)
    other = edges[rng.random(len(edges)) < 0.9]
    for wb in (rng.exponential(1.0, len(edges)), rng.exponential(1.0, len(other))):
        eb = edges if len(wb) == len(edges) else other
        pa, pb = persistence(n, edges, w), persistence(n, eb, wb)
        ref = _w2_reference(pa[0], pb[0])
        assert wasserstein(pa[0], pb[0]) == pytest.approx(ref, rel=1e-12)
        assert np.any(pa[0][:, 1]) and np.any(pb[0][:, 1])  # the general (certified) solver
        for nearest in (1, 3, 40):  # any candidate set: the same optimum, warm-started rounds
            assert wasserstein(pa[0], pb[0], nearest=nearest) == pytest.approx(ref, rel=1e-12)


def test_w2_uncorrelated_and_degenerate_diagrams():
    rng = np.random.default_rng(9)
    big_a, big_b = _random_diagram(rng, 300, False), _random_diagram(rng, 280, False)
    ties_a = rng.integers(1, 5, (80, 2)).astype(float)  # many equal points and coordinates
    ties_a = np.stack([ties_a.max(1) + 1, ties_a.min(1)], 1)
    ties_b = ties_a[rng.permutation(80)][:70] + rng.integers(0, 2, (70, 1))
    same = np.tile([[2.0, 1.0]], (20, 1))
    cases = [(big_a, big_b), (ties_a, ties_b), (same, same[:7]), (same[:1], big_a)]
    for a, b in cases:
        ref = _w2_reference(a, b)
        assert np.any(a[:, 1]) or np.any(b[:, 1])  # the general (certified) solver
        assert wasserstein(a, b) == pytest.approx(ref, rel=1e-12, abs=1e-300)
        w2 = wasserstein(a, b, nearest=1)  # one candidate each: the certificate adds the rest
        assert w2 == pytest.approx(ref, rel=1e-12, abs=1e-300)


def test_w2_of_independent_realistic_diagrams():
    # two independent force networks of realistic size (hundreds of PD0 points each), as
    # inside a slip: every optimal partner may be far, both orders of the two diagrams
    # (the solver puts the larger first), repeated points, one candidate per point or more
    rng = np.random.default_rng(10)
    pa = persistence(*_contact_graph(rng, nx=40, ny=40))[0]
    pb = persistence(*_contact_graph(rng, nx=44, ny=36))[0]
    big_a, big_b = _random_diagram(rng, 700, False), _random_diagram(rng, 640, False)
    doubled = np.vstack([pb, pb[:60]])  # points on top of each other
    for a, b in [(pa, pb), (pb, pa), (big_a, big_b), (pa, doubled)]:
        assert 300 <= min(len(a), len(b)) and len(a) != len(b)
        ref = _w2_reference(a, b)
        for nearest in (1, 12):
            assert wasserstein(a, b, nearest=nearest) == pytest.approx(ref, rel=1e-12)
        # the certificate: feasible duals and no duality gap, to rounding
        _, rounds, slack = w2_squared_kernel(*(np.ascontiguousarray(c) for c in (*a.T, *b.T)),
                                             12, 1000)  # fmt: skip
        assert rounds > 0 and slack < 1e-13
