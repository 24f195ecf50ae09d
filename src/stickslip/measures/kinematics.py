"""Kinematic and energy measures of the system particles (paper Appendix).

Units: speed d / tau_c, energy m d^2 / tau_c^2.
E_k is translational only, sum m |v|^2 / 2, as the paper's formula (no rotational term).
E_p = sum k_n delta^2 / 2 over system-system contacts, delta = R_i + R_j - |r_ij| (minimum
image in x), clipped at 0 for a listed contact that does not overlap.
"""

from __future__ import annotations

import numpy as np

from stickslip.measures.networks import SystemContacts, resolve
from stickslip.model.frame import Cell, Frame


def speed_stats(cell: Cell, frame: Frame) -> tuple[float, float]:
    """(v_mean, v_std): mean and population standard deviation (ddof 0) of |v| (d/tau_c)."""
    n = cell.n_system
    v = frame.velocities[:n]
    speed = np.hypot(v[:, 0], v[:, 1])
    return float(speed.mean()), float(speed.std())


def kinetic_energy(cell: Cell, frame: Frame) -> float:
    """E_k = sum over system particles of m |v|^2 / 2 (m d^2 / tau_c^2)."""
    n = cell.n_system
    v = frame.velocities[:n]
    return float(0.5 * np.sum(cell.masses[:n] * (v[:, 0] ** 2 + v[:, 1] ** 2)))


def overlaps(sc: SystemContacts, radii: np.ndarray) -> np.ndarray:
    """delta = R_i + R_j - |r_ij| (d) of the contacts of `sc`, clipped at 0."""
    return np.maximum(radii[sc.i] + radii[sc.j] - sc.dist, 0.0)


def potential_energy(cell: Cell, frame: Frame, *, sc: SystemContacts | None = None) -> float:
    """E_p = sum k_n delta^2 / 2 over system-system contacts (m d^2 / tau_c^2)."""
    delta = overlaps(resolve(cell, frame, sc), cell.radii)
    return float(0.5 * cell.k_n * np.dot(delta, delta))


def energies(
    cell: Cell, frame: Frame, *, sc: SystemContacts | None = None
) -> tuple[float, float, float]:
    """(E_k, E_p, E_k / E_p); the ratio is NaN when E_p = 0."""
    ek = kinetic_energy(cell, frame)
    ep = potential_energy(cell, frame, sc=sc)
    return ek, ep, (ek / ep if ep > 0 else np.nan)
