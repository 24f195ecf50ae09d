"""Throughput of persistence and W2 on a synthetic N = 2500 frame pair (JSON lines).

The frame is contact-network-like: a triangular lattice of 50 x 50 disks, periodic in x
(so not planar), each lattice bond kept with probability 0.75 (about 5,600 contacts, 2,000
triangles), normal forces exponential with mean 1. The next frame perturbs every force by
1 %, breaks 20 contacts and makes 20 weak new ones. Reference routes (GUDHI SimplexTree,
hera, POT) are timed on the same pair when installed.

    python benchmarks/topology.py [--repeat 200] [--no-reference]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from stickslip.measures.topology import persistence, total_persistence, wasserstein


def lattice_bonds(nx: int, ny: int) -> np.ndarray:
    """(E, 2) bonds of a triangular lattice, nx disks per row, ny rows, periodic in x."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    right = np.stack([idx, np.roll(idx, -1, axis=1)], -1).reshape(-1, 2)
    odd = (np.arange(ny - 1) % 2 == 1)[:, None]
    up_a = idx[1:]
    up_b = np.where(odd, np.roll(idx[1:], -1, axis=1), np.roll(idx[1:], 1, axis=1))
    up1 = np.stack([idx[:-1], up_a], -1).reshape(-1, 2)
    up2 = np.stack([idx[:-1], up_b], -1).reshape(-1, 2)
    bonds = np.concatenate([right, up1, up2])
    return np.sort(bonds, axis=1)


def frame_pair(seed: int = 0, nx: int = 50, ny: int = 50, keep: float = 0.75):
    """(n, edges_t, weights_t, edges_t1, weights_t1) of two consecutive synthetic frames."""
    rng = np.random.default_rng(seed)
    bonds = lattice_bonds(nx, ny)
    present = rng.random(len(bonds)) < keep
    e0 = bonds[present]
    w0 = rng.exponential(1.0, len(e0))
    w1 = np.clip(w0 * (1.0 + 0.01 * rng.standard_normal(len(e0))), 0.0, None)
    alive = np.ones(len(e0), dtype=bool)
    alive[rng.choice(len(e0), 20, replace=False)] = False
    fresh = rng.choice(np.flatnonzero(~present), 20, replace=False)
    e1 = np.concatenate([e0[alive], bonds[fresh]])
    w1 = np.concatenate([w1[alive], rng.exponential(0.05, 20)])
    return nx * ny, e0, w0, e1, w1


def _time(fn, repeat: int) -> float:
    fn()  # warm-up (numba compile / caches)
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return 1e3 * (time.perf_counter() - t0) / repeat


def _gudhi_diagrams(n, edges, weights):
    import gudhi

    st = gudhi.SimplexTree()
    for (u, v), w in zip(edges.tolist(), weights.tolist(), strict=True):
        st.insert([u, v], -w)
    st.make_filtration_non_decreasing()
    st.expansion(2)
    st.persistence(persistence_dim_max=True)
    out = []
    for dim in (0, 1):
        iv = st.persistence_intervals_in_dimension(dim)
        b = -iv[:, 0]
        d = np.where(np.isinf(iv[:, 1]), 0.0, -iv[:, 1]) if dim == 0 else np.zeros(len(iv))
        out.append(np.stack([b, d], 1))
    return out


def _pot_w2(a, b):
    import ot

    n, m = len(a), len(b)
    cost = np.zeros((n + m, n + m))
    cost[:n, :m] = (
        np.maximum(np.abs(a[:, None, 0] - b[None, :, 0]), np.abs(a[:, None, 1] - b[None, :, 1]))
        ** 2
    )
    cost[:n, m:] = np.inf
    cost[n:, :m] = np.inf
    cost[np.arange(n), m + np.arange(n)] = (0.5 * (a[:, 0] - a[:, 1])) ** 2
    cost[n + np.arange(m), np.arange(m)] = (0.5 * (b[:, 0] - b[:, 1])) ** 2
    cost[n:, m:] = 0.0
    big = 10.0 * np.max(cost[np.isfinite(cost)]) + 1.0
    cost[np.isinf(cost)] = big
    u = np.ones(n + m)
    return float(np.sqrt(ot.emd2(u, u, cost, numItermax=10**8)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--no-reference", action="store_true")
    args = ap.parse_args()
    n, e0, w0, e1, w1 = frame_pair()
    pa, pb = persistence(n, e0, w0), persistence(n, e1, w1)
    info = {"n": n, "edges": len(e0), "pd0": len(pa[0]), "pd1": len(pa[1])}
    rep = args.repeat
    cases = {
        "persistence": lambda: persistence(n, e0, w0),
        "w2b0": lambda: wasserstein(pa[0], pb[0]),
        "w2b1": lambda: wasserstein(pa[1], pb[1]),
    }
    total = 0.0
    for name, fn in cases.items():
        ms = _time(fn, rep)
        total += ms
        print(json.dumps({"case": name, **info, "ms_per_frame": round(ms, 4)}))
    tp = total_persistence(pa[0]) + total_persistence(pa[1])
    print(
        json.dumps(
            {"case": "topology_total", **info, "ms_per_frame": round(total, 4), "tp0_plus_tp1": tp}
        )
    )
    if args.no_reference:
        return
    try:
        import gudhi.hera
    except ImportError:
        return
    ms = _time(lambda: _gudhi_diagrams(n, e0, w0), max(1, rep // 20))
    print(json.dumps({"case": "gudhi_persistence", **info, "ms_per_frame": round(ms, 3)}))
    for k, name in ((0, "w2b0"), (1, "w2b1")):
        ga, gb = pa[k], pb[k]
        ms = _time(
            lambda ga=ga, gb=gb: gudhi.hera.wasserstein_distance(
                ga, gb, order=2, internal_p=np.inf, delta=1e-12
            ),
            3,
        )
        print(json.dumps({"case": f"hera_{name}", **info, "ms_per_frame": round(ms, 3)}))
        try:
            ms = _time(lambda ga=ga, gb=gb: _pot_w2(ga, gb), 1)
        except ImportError:
            continue
        print(json.dumps({"case": f"pot_{name}", **info, "ms_per_frame": round(ms, 3)}))


if __name__ == "__main__":
    main()
