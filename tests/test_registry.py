"""The measure registry: one description per measure, from which the rest is derived."""

from pathlib import Path

import numpy as np

from measure_fixtures import lattice_frames
from stickslip.measures import registry
from stickslip.measures.pipeline import measure_table
from stickslip.verdict import CLAIMS

DOCS = Path(__file__).parents[1] / "docs" / "measures.md"


def test_docs_list_exactly_the_registry():
    assert registry.markdown() in DOCS.read_text()


def test_the_table_has_the_registry_columns_in_order():
    cell, frames = lattice_frames()
    table = measure_table(cell, frames)
    assert tuple(table.columns) == registry.COLUMNS
    pair = list(registry.PAIR_COLUMNS)
    assert table[pair].iloc[-1].isna().all()
    assert np.isfinite(table.drop(columns=pair).iloc[-1].to_numpy(dtype=float)).all()


def test_figures_hold_the_papers_panels():
    assert registry.figure("6") == ("wall_vx", "wall_ax")
    assert registry.figure("7") == ("spring_force", "wall_y", "Ft_Fn", "RMN", "TP0", "TP1")
    assert registry.figure("9") == ("W2B0", "W2B1", "f_plr", "f_ptb", "r_bc", "f_bc",
                                    "v_mean", "v_std")  # fmt: skip
    assert registry.figure("A2") == ("sxx", "sxy_abs", "syx_abs", "syy")


def test_every_drawn_measure_has_a_group_and_a_claim_naming_its_figure():
    for m in registry.precursors():
        assert m.group in registry.GROUPS
        assert CLAIMS[m.name].paper.endswith(f"(Fig. {m.figure})")
    assert set(CLAIMS) == {m.name for m in registry.precursors()}


def test_moduli_are_of_table_columns_and_not_columns():
    for name, source in registry.MODULI.items():
        assert source in registry.COLUMNS and name not in registry.COLUMNS
