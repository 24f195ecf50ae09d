"""The measure registry: one description per measure, from which the rest is derived."""

import dataclasses
import string
from pathlib import Path

import numpy as np
from matplotlib.mathtext import MathTextParser

from measure_fixtures import lattice_frames
from stickslip.measures import registry
from stickslip.measures.pipeline import measure_table
from stickslip.model.frame import Frame, Wall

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


def test_each_figure_has_panels_a_b_c_without_gaps_or_repeats():
    """A figure's panels are the letters a, b, c, ... in order (or the figure is one
    unlettered panel), each drawn once, and one figure's measures are of one group."""
    by_figure: dict[str, list] = {}
    for m in registry.precursors():
        number = m.figure.rstrip(string.ascii_lowercase)
        assert number and number.lstrip("A").isdigit(), m.figure
        by_figure.setdefault(number, []).append(m)
    assert {"6", "7", "9"} <= set(by_figure)  # the main text's figures of measures
    for number, drawn in by_figure.items():
        panels = [m.figure[len(number) :] for m in drawn]
        if panels != [""]:
            assert panels == list(string.ascii_lowercase[: len(drawn)]), (number, panels)
        assert registry.figure(number) == tuple(m.name for m in drawn)
        assert len({m.group for m in drawn}) == 1, number
    assert {m.figure for m in registry.MEASURES if m.claim or m.after} <= {
        m.figure for m in registry.precursors()}  # a claim is of a drawn measure  # fmt: skip
    for m in registry.precursors():
        assert m.group in registry.GROUPS, m.name


def test_every_drawn_measure_has_a_unit_and_a_symbol_mathtext_draws():
    parser = MathTextParser("path")
    for m in registry.precursors():
        assert m.unit and m.symbol, m.name
        parser.parse(m.symbol)  # raises ValueError on a symbol matplotlib cannot draw
        unit_powers(m.unit)  # raises on a unit not made of d, m and tau_c


BASE = {"d": 0, "m": 1, "tau_c": 2}  # exponents of length, mass, time


def unit_powers(unit: str) -> np.ndarray:
    """Exponents of (d, m, tau_c) of a registry unit such as "m d^2 / tau_c^2" or "1"."""
    powers = np.zeros(3)
    numerator, _, denominator = unit.partition("/")
    for sign, part in ((1, numerator), (-1, denominator)):
        for factor in part.split():
            base, _, exponent = factor.partition("^")
            if base == "1" and not exponent:
                continue
            assert base in BASE, f"{unit!r}: unknown unit {base!r}"
            powers[BASE[base]] += sign * int(exponent or 1)
    return powers


def rescaled(cell, frames, length, mass, time):
    """The same cell and frames in other units: lengths times `length`, masses times
    `mass`, times times `time` (and every derived quantity accordingly)."""
    force, speed = mass * length / time**2, length / time
    cell = dataclasses.replace(cell, radii=cell.radii * length, masses=cell.masses * mass,
                               box_width=cell.box_width * length,
                               k_n=cell.k_n * mass / time**2)  # fmt: skip
    out = []
    for f in frames:
        w = f.wall
        wall = Wall(w.x * length, w.y * length, w.vx * speed, w.vy * speed,
                    w.ax * speed / time, w.ay * speed / time, w.spring_force * force,
                    w.anchor * length)  # fmt: skip
        contacts = dataclasses.replace(f.contacts, fn=f.contacts.fn * force,
                                       ft=f.contacts.ft * force)  # fmt: skip
        out.append(Frame(f.step, f.time * time, f.positions * length, f.velocities * speed,
                         f.omega / time, contacts, wall))  # fmt: skip
    return cell, out


def test_every_column_scales_with_the_units_of_its_registry_unit():
    """Measured in other units (lengths x2, masses x4, times x1/2: exact in binary), a
    column changes by the factor its unit says, so each registry unit is the right one."""
    cell, frames = lattice_frames(n_frames=3, seed=2)
    factors = np.array([2.0, 4.0, 0.5])
    table = measure_table(cell, frames)
    other = measure_table(*rescaled(cell, frames, *factors))
    for m in registry.MEASURES:
        if m.modulus_of:
            assert m.unit == registry.BY_NAME[m.modulus_of].unit, m.name
            continue
        scale = float(np.prod(factors ** unit_powers(m.unit)))
        np.testing.assert_allclose(other[m.name], scale * table[m.name], rtol=1e-12,
                                   err_msg=f"{m.name} [{m.unit}]")  # fmt: skip
        values = table[m.name].to_numpy()
        assert np.any(np.isfinite(values) & (values != 0)), m.name  # zeros prove nothing


def test_moduli_are_of_table_columns_and_not_columns():
    for name, source in registry.MODULI.items():
        assert source in registry.COLUMNS and name not in registry.COLUMNS
