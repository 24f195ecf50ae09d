"""Throughput of the measures on a synthetic N = 2500 cell: JSON lines of ms per frame.

The cell is a jittered triangular packing of disks of diameters 1 (75 %) and 1.25 (25 %)
in a 50 d wide periodic box between a bottom and a top row of wall disks; contacts are the
overlapping pairs, with random positive normal forces and tangential forces up to mu fn.
Consecutive frames move the disks by STEP, lasting forces drift by DRIFT (relative) and new
contacts start weak. Group cases reuse the frame's SystemContacts; `pipeline` is
`measure_table` per frame. The `_decorrelated` cases pair networks that share little:
W2 between the frames of two independent synthetic packings, and the pipeline over the
engine's frames DECORRELATED steps apart (as inside a slip). (On several processes or a
cluster, from a run file: benchmarks/distributed.py.)

    python benchmarks/measures.py [--frames 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

from stickslip.measures import (
    broken_contacts,
    cauchy_stress,
    coordination,
    dfn_percolation,
    differential_force_network,
    energies,
    force_network,
    frame_diagrams,
    friction_measures,
    measure_table,
    speed_stats,
    system_contacts,
    total_persistence,
    wasserstein,
)
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall

N, WIDTH, COLS, SPACING_Y, JITTER = 2500, 50.0, 50, 0.79, 0.08
DRIFT = 1e-3  # relative change of a lasting contact force per sample
DECORRELATED = 2000  # engine steps between the frames of the decorrelated pipeline case
STEP = 0.004  # random displacement of a disk per sample (d)


def synthetic_cell(rng) -> tuple[Cell, np.ndarray, float]:
    """(cell, initial positions (n, 2), top-wall y) of the jittered bidisperse packing."""
    rows = -(-N // COLS)
    cx, cy = np.meshgrid(np.arange(COLS), np.arange(rows))
    sx = (cx + 0.5 * (cy % 2)).ravel()[:N] * (WIDTH / COLS)
    sy = (cy.ravel()[:N] + 1.0) * SPACING_Y
    system = np.stack([sx, sy], 1) + rng.normal(0, JITTER, (N, 2))
    system[:, 0] %= WIDTH
    top_y = (rows + 1) * SPACING_Y
    wall_x = np.arange(COLS) * (WIDTH / COLS)
    bottom = np.stack([wall_x, np.zeros(COLS)], 1)
    top = np.stack([wall_x + 0.5, np.full(COLS, top_y)], 1)
    radii = np.where(rng.random(N) < 0.25, 0.625, 0.5)
    radii = np.concatenate([radii, np.full(2 * COLS, 0.5)])
    kind = np.array([SYSTEM] * N + [BOTTOM] * COLS + [TOP] * COLS, dtype=np.int8)
    cell = Cell(radii, (2 * radii) ** 2, kind, WIDTH, 0.7, 2.0, 2 * np.pi**2 / 4)
    return cell, np.concatenate([system, bottom, top]), top_y


def overlapping_pairs(cell: Cell, pos: np.ndarray) -> np.ndarray:
    """(P, 2) int32 pairs i < j of overlapping disks, minimum image in x (no wall-wall)."""
    height = pos[:, 1].max() + 10.0
    tree = cKDTree(np.stack([pos[:, 0] % WIDTH, pos[:, 1]], 1), boxsize=[WIDTH, 2 * height])
    pairs = tree.query_pairs(2 * cell.radii.max(), output_type="ndarray")
    d = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    d[:, 0] -= WIDTH * np.round(d[:, 0] / WIDTH)
    touch = np.hypot(d[:, 0], d[:, 1]) < cell.radii[pairs].sum(1)
    pairs = np.sort(pairs[touch], axis=1)
    pairs = pairs[(cell.kind[pairs[:, 0]] == SYSTEM)]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))].astype(np.int32)


def make_frame(cell, pos, old, rng, k, top_y) -> tuple[Frame, dict]:
    """Frame at sample k and its forces by key. A contact also in `old` (key -> fn) keeps
    its force up to a relative drift DRIFT; a new one starts weak (mean 0.01 of a typical
    force), as after a tau_c/5 sample in the stick phase."""
    pairs = overlapping_pairs(cell, pos)
    keys = pairs[:, 0].astype(np.int64) * len(cell.radii) + pairs[:, 1]
    prev = np.array([old.get(key, np.nan) for key in keys.tolist()])
    has = ~np.isnan(prev)
    fn = rng.exponential(0.01 if old else 1.0, len(pairs))
    fn[has] = prev[has] * (1.0 + rng.normal(0, DRIFT, has.sum()))
    fn = np.abs(fn)
    is_wall = cell.kind[pairs[:, 1]] != SYSTEM
    mu = np.where(is_wall, cell.mu_wall, cell.mu)
    ft = rng.uniform(-1, 1, len(pairs)) * mu * fn
    contacts = Contacts(pairs[:, 0], pairs[:, 1], fn, ft, is_wall)
    n = len(pos)
    wall = Wall(1e-3 * k, top_y, 1e-4, 0.0, 1e-5, 0.0, 0.3, 0.3)
    vel = rng.normal(0, 1e-3, (n, 2))
    frame = Frame(10 * k, 0.2 * k, pos.copy(), vel, np.zeros(n), contacts, wall)
    return frame, dict(zip(keys.tolist(), fn.tolist(), strict=True))


def synthetic_run(n_frames: int, seed: int = 0) -> tuple[Cell, list[Frame]]:
    """(cell, frames): n_frames consecutive synthetic frames."""
    rng = np.random.default_rng(seed)
    cell, pos, top_y = synthetic_cell(rng)
    frames, old = [], {}
    for k in range(n_frames):
        frame, old = make_frame(cell, pos, old, rng, k, top_y)
        frames.append(frame)
        pos = pos.copy()
        pos[:N] += rng.normal(0, STEP, (N, 2))
        pos[:N, 0] %= WIDTH
    return cell, frames


def _ms(fn, repeat: int, per: int = 1) -> float:
    """Best of `repeat` timings of fn(), in ms per unit (fn handles `per` units)."""
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / per


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10, help="frames for the pipeline cases")
    ap.add_argument("--repeat", type=int, default=3, help="timings per case (best kept)")
    args = ap.parse_args()
    cell, frames = synthetic_run(args.frames)
    a, b = frames[0], frames[1]
    sa, sb = system_contacts(cell, a), system_contacts(cell, b)
    pa, pb = frame_diagrams(cell, a, sc=sa), frame_diagrams(cell, b, sc=sb)
    sizes = dict(contacts=len(sa), pd0=len(pa[0]), pd1=len(pa[1]))
    print(f"# synthetic frame: {sizes}", file=sys.stderr)
    cases = {
        "system_contacts": lambda: system_contacts(cell, a),
        "networks_fn_dfn": lambda: (
            force_network(cell, a, sc=sa), differential_force_network(cell, a, b, sc_a=sa, sc_b=sb)
        ),
        "percolation_dfn": lambda: dfn_percolation(cell, a, b, sc_a=sa, sc_b=sb),
        "contacts_z_ftfn_rmn_broken": lambda: (
            coordination(cell, a, sc=sa), friction_measures(cell, a, sc=sa),
            broken_contacts(cell, a, b, sc_a=sa, sc_b=sb),
        ),
        "kinematics_speed_energies": lambda: (speed_stats(cell, a), energies(cell, a, sc=sa)),
        "stress": lambda: cauchy_stress(cell, a, sc=sa),
        "persistence_fn": lambda: frame_diagrams(cell, a, sc=sa),
        "tp0_tp1": lambda: (total_persistence(pa[0]), total_persistence(pa[1])),
        "w2b0": lambda: wasserstein(pa[0], pb[0]),
        "w2b1": lambda: wasserstein(pa[1], pb[1]),
    }  # fmt: skip
    other_cell, other = synthetic_run(1, seed=1)  # an independent packing of the same size
    po = frame_diagrams(other_cell, other[0])
    cases["w2b0_decorrelated"] = lambda: wasserstein(pa[0], po[0])
    cases["w2b1_decorrelated"] = lambda: wasserstein(pa[1], po[1])
    for name, fn in cases.items():
        _emit(name, _ms(fn, args.repeat))
    nf = len(frames)
    _emit("pipeline", _ms(lambda: measure_table(cell, frames), args.repeat, nf))
    cell, frames = engine_frames(60)
    _emit("pipeline_engine_frames", _ms(lambda: measure_table(cell, frames), 1, len(frames)))
    cell, frames = engine_frames(12, steps=DECORRELATED)
    _emit("pipeline_engine_frames_decorrelated",
          _ms(lambda: measure_table(cell, frames), 1, len(frames)))  # fmt: skip


def engine_frames(n: int, steps: int = 10):
    """n samples `steps` apart (10: consecutive) of the sheared paper cell, from the
    engine (the state cached by benchmarks/engine.py): real force networks."""
    from engine import sheared_paper_cell

    system = sheared_paper_cell(50000)
    system.cfg = system.cfg.replace(threads=1)
    frames = []
    for _ in range(n):
        system.advance(steps)
        frames.append(system.frame())
    return system.cell, frames


def _emit(case: str, ms: float) -> None:
    print(json.dumps({"case": case, "n": N, "ms_per_frame": round(ms, 4)}), flush=True)


if __name__ == "__main__":
    main()
