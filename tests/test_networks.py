import numpy as np
import pytest

from measure_fixtures import make_cell, make_frame
from stickslip.measures._kernels import merge_forces
from stickslip.measures.networks import (
    contact_geometry,
    contact_network,
    differential_force_network,
    edge_keys,
    force_network,
    keys_to_edges,
    match_keys,
    wall_touching,
)
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

# 4 system particles, 4 = bottom wall, 5 = top wall
KIND = [SYSTEM] * 4 + [BOTTOM, TOP]
POS = [(1.0, 1.0), (2.0, 1.0), (1.5, 1.8), (2.5, 1.8), (1.0, 0.0), (2.5, 3.0)]


@pytest.fixture
def cell():
    return make_cell([0.5] * 6, KIND)


@pytest.fixture
def frames(cell):
    # rows deliberately unsorted
    a = make_frame(
        cell,
        POS,
        [(2, 3, 0.25, 0.0), (0, 1, 1.0, 0.1), (0, 4, 3.0, 0.0), (1, 2, 2.0, 0.0),
         (0, 2, 0.5, 0.0), (3, 5, 4.0, 0.0)],
    )  # fmt: skip
    b = make_frame(
        cell,
        POS,
        [(1, 3, 0.75, 0.0), (0, 1, 1.5, 0.0), (1, 2, 2.0, 0.3), (1, 4, 1.0, 0.0)],
    )
    return a, b


def test_contact_network_system_only_sorted(cell, frames):
    edges = contact_network(cell, frames[0])
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [2, 3]])
    assert edges.dtype == np.int64


def test_force_network_weights_are_normal_forces(cell, frames):
    edges, w = force_network(cell, frames[0])
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [2, 3]])
    np.testing.assert_array_equal(w, [1.0, 0.5, 2.0, 0.25])


def test_dfn_union_with_missing_as_zero(cell, frames):
    edges, w = differential_force_network(cell, *frames)
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])
    # |1.5-1|, |0-0.5|, |2-2|, |0.75-0|, |0-0.25|
    np.testing.assert_allclose(w, [0.5, 0.5, 0.0, 0.75, 0.25], rtol=0, atol=0)


def test_dfn_is_symmetric_in_time(cell, frames):
    e1, w1 = differential_force_network(cell, *frames)
    e2, w2 = differential_force_network(cell, frames[1], frames[0])
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(w1, w2)


def test_dfn_of_empty_frames(cell):
    a = make_frame(cell, POS, [(0, 4, 1.0, 0.0)])
    edges, w = differential_force_network(cell, a, a)
    assert edges.shape == (0, 2) and w.shape == (0,)


def test_wall_touching(cell, frames):
    np.testing.assert_array_equal(wall_touching(cell, frames[0], BOTTOM), [0])
    np.testing.assert_array_equal(wall_touching(cell, frames[0], TOP), [3])
    np.testing.assert_array_equal(wall_touching(cell, frames[1], BOTTOM), [1])
    assert len(wall_touching(cell, frames[1], TOP)) == 0
    with pytest.raises(ValueError):
        wall_touching(cell, frames[0], SYSTEM)


def test_keys_roundtrip():
    i = np.array([0, 3, 7], dtype=np.int32)
    j = np.array([5, 9, 8], dtype=np.int32)
    keys = edge_keys(i, j, 10)
    np.testing.assert_array_equal(keys, [5, 39, 78])
    np.testing.assert_array_equal(keys_to_edges(keys, 10), np.stack([i, j], 1))


def test_contact_geometry_minimum_image():
    cell = make_cell([0.5, 0.5], [SYSTEM, SYSTEM], box_width=10.0)
    pos = np.array([[0.2, 1.0], [9.9, 1.0]])
    n, dist = contact_geometry(cell, pos, np.array([0]), np.array([1]))
    np.testing.assert_allclose(dist, [0.3])
    np.testing.assert_allclose(n, [[1.0, 0.0]])


def test_merge_kernels_match_numpy_sets():
    rng = np.random.default_rng(7)
    for _ in range(20):
        ka = np.unique(rng.integers(0, 200, rng.integers(0, 60)))
        kb = np.unique(rng.integers(0, 200, rng.integers(0, 60)))
        fa, fb = rng.random(len(ka)) + 1, rng.random(len(kb)) + 1
        union, ua, ub = merge_forces(ka, fa, kb, fb)
        np.testing.assert_array_equal(union, np.union1d(ka, kb))
        np.testing.assert_array_equal(ua[np.isin(union, ka)], fa)
        np.testing.assert_array_equal(ub[np.isin(union, kb)], fb)
        assert np.all(ua[~np.isin(union, ka)] == 0) and np.all(ub[~np.isin(union, kb)] == 0)
        np.testing.assert_array_equal(match_keys(ka, kb), np.isin(ka, kb))
