import dataclasses

import numpy as np
import pandas as pd
import pytest

from measure_fixtures import brute_force_percolation, lattice_frames
from stickslip.frame import BOTTOM, TOP
from stickslip.measures import (
    COLUMNS,
    PAIR_COLUMNS,
    MeasureAccumulator,
    broken_contacts,
    differential_force_network,
    force_network,
    frame_measures,
    measure_table,
    pair_measures,
    percolation_thresholds,
    persistence,
    total_persistence,
    wasserstein,
    write_table,
)
from stickslip.measures.networks import MeasureError, wall_touching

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


def test_frame_and_pair_functions_equal_table_rows(run, table):
    cell, frames = run
    static = frame_measures(cell, frames[2])
    assert set(static) == set(COLUMNS) - set(PAIR_COLUMNS)
    for name, value in static.items():
        assert table[name].iloc[2] == value
    for name, value in pair_measures(cell, frames[2], frames[3]).items():
        assert table[name].iloc[2] == value


def test_progress_bar_gives_same_table(run, table):
    cell, frames = run
    pd.testing.assert_frame_equal(measure_table(cell, frames, progress=True), table)


def test_warm_up_measures_a_tiny_frame_pair():
    from stickslip.measures.pipeline import warm_up

    warm_up()  # compiles every measure kernel; must not depend on a simulation


def test_rows_measured_aside_raise_what_measuring_raises():
    """A row measured in the second process raises the error measuring it here raises
    (a negative normal force names the contact), and the next rows are still measured."""
    from stickslip.aside import Aside
    from stickslip.measures.strided import measured, pair_row

    cell, frames = lattice_frames(n_frames=2, seed=3)
    bad = dataclasses.replace(frames[1], contacts=dataclasses.replace(
        frames[1].contacts, fn=-frames[1].contacts.fn))  # fmt: skip
    with pytest.raises(MeasureError) as here:
        measured(cell, bad)
    aside = Aside()
    try:
        aside.submit("stickslip.measures.strided:start_aside", cell)
        aside.submit("stickslip.measures.strided:row_aside", frames[0], bad)
        aside.submit("stickslip.measures.strided:row_aside", frames[0], frames[1])
        assert aside.result() is None
        with pytest.raises(MeasureError) as there:
            aside.result()
        assert str(there.value) == str(here.value)
        expected = pair_row(cell, measured(cell, frames[0]), measured(cell, frames[1]))
        np.testing.assert_array_equal(aside.result(), expected)
    finally:
        aside.stop()
