"""Measures of the force network and of the cell, per frame and per pair of frames.

Stable public API: `persistence`, `total_persistence`, `wasserstein` (persistent homology,
`topology`), `percolation_thresholds`, the per-frame measure functions and the pipeline
(`measure_table`, `MeasureAccumulator`, `write_table`); the registry of every measure
(`MEASURES`, `COLUMNS`: name, symbol, unit, group, meaning, the paper's claim).
"""

from stickslip.measures.contacts import broken_contacts, coordination, friction_measures
from stickslip.measures.kinematics import energies, kinetic_energy, potential_energy, speed_stats
from stickslip.measures.networks import (
    MeasureError,
    SystemContacts,
    check_frame,
    contact_network,
    differential_force_network,
    force_network,
    system_contacts,
)
from stickslip.measures.percolation import percolation_thresholds
from stickslip.measures.pipeline import (
    MeasureAccumulator,
    dfn_percolation,
    frame_diagrams,
    frame_measures,
    measure_table,
    pair_measures,
    write_table,
)
from stickslip.measures.registry import COLUMNS, MEASURES, PAIR_COLUMNS, Measure
from stickslip.measures.stress import cauchy_stress, cell_area
from stickslip.measures.topology import persistence, total_persistence, wasserstein

__all__ = [
    "COLUMNS",
    "MEASURES",
    "PAIR_COLUMNS",
    "Measure",
    "MeasureAccumulator",
    "MeasureError",
    "SystemContacts",
    "broken_contacts",
    "cauchy_stress",
    "cell_area",
    "check_frame",
    "contact_network",
    "coordination",
    "dfn_percolation",
    "differential_force_network",
    "energies",
    "force_network",
    "frame_diagrams",
    "frame_measures",
    "friction_measures",
    "kinetic_energy",
    "measure_table",
    "pair_measures",
    "percolation_thresholds",
    "persistence",
    "potential_energy",
    "speed_stats",
    "system_contacts",
    "total_persistence",
    "wasserstein",
    "write_table",
]
