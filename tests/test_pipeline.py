import dataclasses
import itertools
import json
import math
import statistics
import subprocess
import sys

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from measure_fixtures import (
    brute_force_percolation,
    lattice_frames,
    make_cell,
    make_frame,
    make_wall,
)
from stickslip.measures import (
    COLUMNS,
    PAIR_COLUMNS,
    MeasureAccumulator,
    broken_contacts,
    differential_force_network,
    force_network,
    measure_table,
    percolation_thresholds,
    persistence,
    total_persistence,
    wasserstein,
    write_table,
)
from stickslip.measures.networks import MeasureError, wall_touching
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

EXPECTED_COLUMNS = (
    "time, wall_x, wall_y, wall_vx, wall_ax, spring_force, Z, Ft_Fn, RMN, TP0, TP1, W2B0, "
    "W2B1, f_plr, f_ptb, r_bc, f_bc, v_mean, v_std, Ek, Ep, Ek_Ep, sxx, sxy, syx, syy"
).split(", ")


@pytest.fixture(scope="module")
def run():
    return lattice_frames(n_frames=6, seed=1)


@pytest.fixture(scope="module")
def table(run):
    cell, frames = run
    return measure_table(cell, iter(frames))


def test_columns_and_rows(run, table):
    assert list(table.columns) == EXPECTED_COLUMNS == list(COLUMNS)
    assert len(table) == len(run[1])
    assert table.dtypes.eq(np.float64).all()


def test_pair_measures_nan_only_in_last_row(table):
    pair = list(PAIR_COLUMNS)
    assert table[pair].iloc[-1].isna().all()
    assert table[pair].iloc[:-1].notna().all().all()
    static = [c for c in COLUMNS if c not in PAIR_COLUMNS]
    assert table[static].notna().all().all()


def test_rows_match_direct_measures(run, table):
    cell, frames = run
    for t in range(len(frames) - 1):
        a, b = frames[t], frames[t + 1]
        pa = persistence(cell.n_system, *force_network(cell, a))
        pb = persistence(cell.n_system, *force_network(cell, b))
        row = table.iloc[t]
        assert row.TP0 == total_persistence(pa[0]) and row.TP1 == total_persistence(pa[1])
        assert row.W2B0 == wasserstein(pa[0], pb[0])
        assert row.W2B1 == wasserstein(pa[1], pb[1])
        edges, w = differential_force_network(cell, a, b)
        bottom = np.union1d(wall_touching(cell, a, BOTTOM), wall_touching(cell, b, BOTTOM))
        top = np.union1d(wall_touching(cell, a, TOP), wall_touching(cell, b, TOP))
        x = a.positions[: cell.n_system, 0]
        assert (row.f_plr, row.f_ptb) == percolation_thresholds(
            edges, w, x, cell.box_width, bottom, top
        )
        assert (row.r_bc, row.f_bc) == broken_contacts(cell, a, b)
        assert row.time == a.time and row.wall_x == a.wall.x
        assert row.spring_force == a.wall.spring_force and row.wall_ax == a.wall.ax


def test_lattice_dfn_percolation_equals_brute_force(run, table):
    cell, frames = run
    for t in range(len(frames) - 1):
        a, b = frames[t], frames[t + 1]
        edges, w = differential_force_network(cell, a, b)
        bottom = np.union1d(wall_touching(cell, a, BOTTOM), wall_touching(cell, b, BOTTOM))
        top = np.union1d(wall_touching(cell, a, TOP), wall_touching(cell, b, TOP))
        x = a.positions[: cell.n_system, 0]
        expected = brute_force_percolation(x, edges, w, cell.box_width, bottom, top)
        assert (table.f_plr.iloc[t], table.f_ptb.iloc[t]) == expected
    # a full lattice with random forces: the DFN spans the cell both ways
    assert (table.f_plr.iloc[:-1] > 0).all() and (table.f_ptb.iloc[:-1] > 0).all()


def test_accumulator_equals_measure_table(run, table):
    cell, frames = run
    acc = MeasureAccumulator(cell)
    for k, frame in enumerate(frames):
        acc.add(frame)
        partial = acc.table()
        assert len(partial) == len(acc) == k + 1
        assert partial[list(PAIR_COLUMNS)].iloc[-1].isna().all()
    pd.testing.assert_frame_equal(acc.table(), table)


def test_empty_and_single_frame(run):
    cell, frames = run
    empty = measure_table(cell, [])
    assert list(empty.columns) == list(COLUMNS) and len(empty) == 0
    one = measure_table(cell, frames[:1])
    assert len(one) == 1 and one[list(PAIR_COLUMNS)].isna().all().all()


def test_plain_graph_option_changes_tp1_only_via_triangles(run):
    cell, frames = run
    flag = measure_table(cell, frames[:2])
    plain = measure_table(cell, frames[:2], triangles=False)
    pd.testing.assert_series_equal(flag.TP0, plain.TP0)
    assert (plain.TP1 >= flag.TP1).all()


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_write_table_roundtrip(tmp_path, table, suffix):
    path = write_table(table, tmp_path / f"m{suffix}")
    back = pd.read_parquet(path) if suffix == ".parquet" else pd.read_csv(path)
    pd.testing.assert_frame_equal(back, table, check_exact=suffix == ".parquet")


def test_write_table_rejects_unknown_suffix(tmp_path, table):
    with pytest.raises(ValueError):
        write_table(table, tmp_path / "m.txt")


# A hand-made pair of frames: four system disks (2 is large) in a loop 0-1-3-2 without
# triangles, two bottom-wall disks and one top-wall disk. From a to b the contact 0-2
# breaks and the forces of 0-1 and 2-3 change.
HAND_KIND = [SYSTEM] * 4 + [BOTTOM, BOTTOM, TOP]
HAND_RADII = [0.5, 0.5, 0.625, 0.5, 0.5, 0.5, 0.5]
HAND_POS = [(1.0, 1.0), (1.9, 1.0), (1.0, 2.05), (1.9, 1.9), (1.0, 0.1), (1.9, 0.1), (1.45, 2.9)]
HAND_VEL = [(3e-3, 4e-3), (0.0, -2e-3), (1e-3, 1e-3), (-6e-3, 8e-3), (0, 0), (0, 0), (0, 0)]
WALLS = [(0, 4, 1.2, 0.1), (1, 5, 0.9, 0.0), (2, 6, 0.6, 0.0), (3, 6, 0.4, 0.0)]
HAND_A = [(0, 1, 1.0, 0.2), (0, 2, 0.5, -0.35), (1, 3, 0.8, 0.1), (2, 3, 0.3, 0.0)]
HAND_B = [(0, 1, 0.4, 0.1), (1, 3, 0.8, 0.1), (2, 3, 0.9, 0.2)]


def w2_brute_force(a, b):
    """2-Wasserstein distance (L-inf ground metric, a point to the diagonal at (b - d) / 2)
    by trying every matching of the points and the diagonal copies."""
    a, b = [tuple(p) for p in a], [tuple(p) for p in b]
    left = a + [None] * len(b)  # None: the diagonal
    right = b + [None] * len(a)

    def cost(p, q):
        if p is None and q is None:
            return 0.0
        if p is None or q is None:
            p = p or q
            return (p[0] - p[1]) / 2
        return max(abs(p[0] - q[0]), abs(p[1] - q[1]))

    best = min(sum(cost(p, right[k]) ** 2 for p, k in zip(left, perm, strict=True))
               for perm in itertools.permutations(range(len(right))))  # fmt: skip
    return math.sqrt(best)


def test_table_row_equals_measures_computed_by_hand():
    cell = make_cell(HAND_RADII, HAND_KIND, box_width=10.0)
    wall = make_wall(y=2.9, x=0.3, vx=2e-3, ax=-1e-4, spring_force=0.05)
    a = make_frame(cell, HAND_POS, HAND_A + WALLS, velocities=HAND_VEL, time=4.0,
                   wall=wall, step=200)  # fmt: skip
    b = make_frame(cell, HAND_POS, HAND_B + WALLS, velocities=HAND_VEL, time=4.2,
                   wall=wall, step=210)  # fmt: skip
    row = measure_table(cell, [a, b]).iloc[0]
    n, radii, pos = 4, np.asarray(HAND_RADII), np.asarray(HAND_POS)
    mass = (2 * radii) ** 2  # make_cell's default
    expected = {"time": 4.0, "wall_x": 0.3, "wall_y": 2.9, "wall_vx": 2e-3, "wall_ax": -1e-4,
                "spring_force": 0.05, "Z": 2 * 4 / n}  # fmt: skip
    ratios = [abs(ft) / fn for *_, fn, ft in HAND_A]
    mobile = sum(r > cell.mu - 1e-3 for r in ratios)  # only 0-2 is at the Coulomb limit
    expected |= {"Ft_Fn": sum(ratios) / len(ratios), "RMN": mobile / (len(ratios) - mobile)}
    # total persistence of the superlevel filtration, from networkx: a vertex is born with
    # its strongest edge and every edge of a maximum spanning forest kills a component,
    # so TP0 = sum of the vertex births - the forest's weight; without triangles every
    # other edge is born a loop that never dies (death 0), so TP1 = their weight
    g = nx.Graph()
    g.add_weighted_edges_from((i, j, fn) for i, j, fn, _ in HAND_A)
    assert sum(nx.triangles(g).values()) == 0
    forest = nx.maximum_spanning_tree(g).size(weight="weight")
    births = sum(max(w for *_, w in g.edges(v, data="weight")) for v in g)
    expected |= {"TP0": births - forest, "TP1": g.size(weight="weight") - forest}
    # the diagrams by hand: one component each (born with its strongest edge), the loop
    # 0-1-3-2 closed by 2-3 in a only
    pd0_a, pd0_b, pd1_a = [(1.0, 0.0)], [(0.9, 0.0)], [(0.3, 0.0)]
    assert sum(b - d for b, d in pd0_a + pd1_a) == pytest.approx(expected["TP0"] + expected["TP1"])
    expected |= {"W2B0": w2_brute_force(pd0_a, pd0_b), "W2B1": w2_brute_force(pd1_a, [])}
    # the differential force network: |fn(b) - fn(a)| on the union of the two contact sets
    fa, fb = ({(i, j): fn for i, j, fn, _ in rows} for rows in (HAND_A, HAND_B))
    union = sorted(fa.keys() | fb.keys())
    edges = np.array(union)
    weights = np.array([abs(fb.get(e, 0.0) - fa.get(e, 0.0)) for e in union])
    bottom = sorted({i for i, j, *_ in WALLS if HAND_KIND[j] == BOTTOM})
    top = sorted({i for i, j, *_ in WALLS if HAND_KIND[j] == TOP})
    f_plr, f_ptb = brute_force_percolation(pos[:n, 0], edges, weights, 10.0, bottom, top)
    assert (f_plr, f_ptb) == (0.0, 0.5)  # no loop around the box; 0-2 joins the walls
    broken = [e for e in fa if e not in fb]
    expected |= {"f_plr": f_plr, "f_ptb": f_ptb, "r_bc": len(broken) / len(fa),
                 "f_bc": sum(fa[e] for e in broken) / len(broken)}  # fmt: skip
    speeds = [math.hypot(*v) for v in HAND_VEL[:n]]
    ek = sum(
        0.5 * m * (vx * vx + vy * vy) for m, (vx, vy) in zip(mass[:n], HAND_VEL[:n], strict=True)
    )
    deltas = [radii[i] + radii[j] - math.dist(pos[i], pos[j]) for i, j, *_ in HAND_A]
    ep = sum(0.5 * cell.k_n * d * d for d in deltas)
    expected |= {"v_mean": statistics.fmean(speeds), "v_std": statistics.pstdev(speeds),
                 "Ek": ek, "Ep": ep, "Ek_Ep": ek / ep}  # fmt: skip
    # Cauchy stress from its definition: (1 / 2A) sum over contacts and both their disks
    # p of F_a r_b + F_b r_a, F the force on p, r from p's centre to the contact point
    area = 10.0 * (2.9 - 0.1)
    sigma = np.zeros((2, 2))
    for i, j, fn, ft in HAND_A:
        normal = (pos[i] - pos[j]) / math.dist(pos[i], pos[j])  # from j to i
        force_on_i = fn * normal + ft * np.array([-normal[1], normal[0]])
        for p, force, toward in ((i, force_on_i, -normal), (j, -force_on_i, normal)):
            r = radii[p] * toward
            sigma += np.outer(force, r) + np.outer(r, force)
    sigma /= 2 * area
    expected |= dict(zip(("sxx", "sxy", "syx", "syy"), sigma.ravel(), strict=True))
    assert set(expected) == set(COLUMNS)
    for name, value in expected.items():
        assert row[name] == pytest.approx(value, rel=1e-12, abs=1e-15), name


def test_progress_bar_gives_same_table(run, table):
    cell, frames = run
    pd.testing.assert_frame_equal(measure_table(cell, frames, progress=True), table)


def test_warm_up_measures_a_tiny_frame_pair(monkeypatch):
    """warm_up measures one pair of frames of a tiny cell, every column of its first
    row: the pair measures too (they are the kernels a single frame never reaches)."""
    from stickslip.measures import pipeline

    seen = []

    def spy(cell, frames, **options):
        frames = list(frames)
        table = measure_table(cell, frames, **options)
        seen.append((cell, frames, table))
        return table

    monkeypatch.setattr(pipeline, "measure_table", spy)
    pipeline.warm_up()
    [(cell, frames, table)] = seen
    assert len(frames) == len(table) == 2 and frames[0].step != frames[1].step
    first = table.iloc[0]
    # every measure, the pair ones too (f_bc is undefined where no contact broke)
    assert np.isfinite(first.drop("f_bc").to_numpy()).all()
    assert np.isfinite(first.f_bc) or first.r_bc == 0
    assert table[list(PAIR_COLUMNS)].iloc[1].isna().all()
    system = frames[0].contacts.i < cell.n_system
    system &= ~frames[0].contacts.is_wall
    assert table.Z.iloc[0] == 2 * np.count_nonzero(system) / cell.n_system > 0
    assert table.TP0.iloc[0] > 0  # a force network with a component


WARM_UP_KERNELS = """
import json
from numba.core.registry import CPUDispatcher
from stickslip.measures import contacts, kinematics, networks, percolation, pipeline
from stickslip.measures import stress, topology
called = {name: f for m in (contacts, kinematics, networks, percolation, stress, topology)
          for name, f in vars(m).items() if isinstance(f, CPUDispatcher)}
pipeline.warm_up()
print(json.dumps({name: len(f.signatures) for name, f in called.items()}))
"""


@pytest.fixture(scope="module")
def warmed_kernels():
    """kernel -> compiled signatures after warm_up in a fresh interpreter, for every
    numba kernel the measure modules call."""
    done = subprocess.run([sys.executable, "-c", WARM_UP_KERNELS], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


# the numba kernels the measure modules call, and those warm_up is known not to compile
MEASURE_KERNELS = ("geometry", "member", "merge_forces", "min_image_array",
                   "percolation_kernel", "persistence_kernel", "w2_squared_1d_kernel",
                   "w2_squared_kernel")  # fmt: skip
NOT_WARMED: dict[str, str] = {}  # kernels warm_up may leave to the first real frames


def test_every_kernel_the_measures_call_is_checked_after_warm_up(warmed_kernels):
    assert set(MEASURE_KERNELS) == set(warmed_kernels)


@pytest.mark.parametrize("kernel", [
    pytest.param(k, marks=pytest.mark.xfail(strict=True, reason=NOT_WARMED[k]))
    if k in NOT_WARMED else k for k in MEASURE_KERNELS])  # fmt: skip
def test_warm_up_compiles_every_measure_kernel(warmed_kernels, kernel):
    assert warmed_kernels.get(kernel, 0) > 0


def test_rows_measured_aside_raise_what_measuring_raises():
    """A row measured in the second process raises the error measuring it here raises
    (a negative normal force names the contact), and the next rows are still measured."""
    from stickslip.measures.pipeline import measured
    from stickslip.measures.strided import pair_row
    from stickslip.simulate.aside import Aside

    cell, frames = lattice_frames(n_frames=2, seed=3)
    bad = dataclasses.replace(frames[1], contacts=dataclasses.replace(
        frames[1].contacts, fn=-frames[1].contacts.fn))  # fmt: skip
    with pytest.raises(MeasureError) as here:
        measured(cell, bad)
    aside = Aside()
    try:
        aside.submit("stickslip.simulate.rows:start_aside", cell)
        aside.submit("stickslip.simulate.rows:row_aside", frames[0], bad)
        aside.submit("stickslip.simulate.rows:row_aside", frames[0], frames[1])
        assert aside.result() is None
        with pytest.raises(MeasureError) as there:
            aside.result()
        assert str(there.value) == str(here.value)
        expected = pair_row(cell, measured(cell, frames[0]), measured(cell, frames[1]))
        np.testing.assert_array_equal(aside.result(), expected)
    finally:
        aside.stop()
