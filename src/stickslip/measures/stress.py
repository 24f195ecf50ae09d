"""Cauchy stress of the system-system contacts (paper Appendix).

sigma_ab = (1 / 2A) sum over contacts c and both particles p of c of (F_a r_b + F_b r_a),
r = R_p times the unit vector from the centre of p toward its partner (the contact point of
undeformed disks), F = the full contact force on p (fn n + ft t for i, its negative for j).
For a contact (i, j) with n from j to i this sums to

    sigma_ab = -(1 / 2A) sum_c (R_i + R_j) (F_a n_b + F_b n_a),   F = fn n + ft t,

symmetric by construction (sxy = syx), negative under compression (tension positive).
A = box_width * (wall.y - mean y of the bottom-wall particle centres), the area between
the centre lines of the two walls (d^2). Units: stress m / tau_c^2 (force per length).
"""

from __future__ import annotations

import numpy as np

from stickslip.measures.networks import SystemContacts, resolve
from stickslip.model.frame import BOTTOM, Cell, Frame


def cell_area(cell: Cell, frame: Frame) -> float:
    """A = box_width * (frame.wall.y - mean y of the BOTTOM particles) (d^2)."""
    bottom = cell.kind == BOTTOM
    if not np.any(bottom):
        raise ValueError("the cell has no bottom-wall particles")
    height = frame.wall.y - float(frame.positions[bottom, 1].mean())
    return cell.box_width * height


def cauchy_stress(
    cell: Cell, frame: Frame, *, sc: SystemContacts | None = None
) -> tuple[float, float, float, float]:
    """(sxx, sxy, syx, syy) of the system-system contacts (m / tau_c^2)."""
    sc = resolve(cell, frame, sc)
    n = sc.normal
    force_x = sc.fn * n[:, 0] - sc.ft * n[:, 1]  # F = fn n + ft t, t = (-n_y, n_x)
    force_y = sc.fn * n[:, 1] + sc.ft * n[:, 0]
    lever = cell.radii[sc.i] + cell.radii[sc.j]
    scale = -1.0 / (2.0 * cell_area(cell, frame))
    lx, ly = lever * n[:, 0], lever * n[:, 1]
    sxx = scale * 2.0 * np.dot(force_x, lx)
    syy = scale * 2.0 * np.dot(force_y, ly)
    sxy = scale * (np.dot(force_x, ly) + np.dot(force_y, lx))
    return float(sxx), float(sxy), float(sxy), float(syy)
