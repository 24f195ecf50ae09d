"""Export a run as a GSD trajectory (HOOMD schema) that OVITO and freud read.

Per frame (layout: docs/interop.md): particles with ``position`` (x - Lx/2, y - y_c, 0),
``typeid`` 0 system, 1 bottom wall, 2 top wall, ``diameter``, ``mass``, ``velocity``
(vx, vy, 0) and ``moment_inertia`` (0, 0, m r^2 / 2); the box (Lx, Ly, 0) with
``dimensions`` 2; every contact as a bond (``bonds/group`` = (i, j), typeid 0 between two
system particles, 1 with a wall particle) with its forces in ``log/bonds/fn`` and
``log/bonds/ft`` (stickslip's convention, float64). ``log/particles/omega`` holds the
angular velocities, ``log/stickslip/time`` and ``log/wall/<field>`` the frame's time and
top-wall state. GSD stores positions and velocities as float32.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stickslip.model.errors import StickslipError
from stickslip.model.frame import Cell, Frame
from stickslip.store import WALL_FIELDS, open_run

PARTICLE_TYPES = ["system", "bottom", "top"]
BOND_TYPES = ["system", "wall"]


def _gsd_hoomd():
    try:
        import gsd.hoomd
    except ImportError:
        raise StickslipError(
            'GSD export needs the gsd package: pip install "stickslip[gsd]"'
        ) from None
    return gsd.hoomd


def layer_centre(cell: Cell, frame: Frame) -> float:
    """y_c: the middle of the layer's extent (walls included) in ``frame``."""
    y, r = frame.positions[:, 1], cell.radii
    return float(np.min(y - r) + np.max(y + r)) / 2


def gsd_frame(cell: Cell, frame: Frame, y_centre: float):
    """The `gsd.hoomd.Frame` of one stickslip frame (y shifted by ``y_centre``)."""
    out = _gsd_hoomd().Frame()
    n, width = len(cell.radii), cell.box_width
    xy = frame.positions - [width / 2, y_centre]
    height = 2 * float(np.max(np.abs(xy[:, 1])) + np.max(cell.radii)) + 1.0
    out.configuration.step = int(frame.step)
    out.configuration.dimensions = 2
    out.configuration.box = [width, height, 0.0, 0.0, 0.0, 0.0]
    p = out.particles
    p.N, p.types, p.typeid = n, PARTICLE_TYPES, cell.kind.astype(np.uint32)
    p.position = np.column_stack([xy, np.zeros(n)])
    p.diameter, p.mass = 2 * cell.radii, cell.masses
    p.velocity = np.column_stack([frame.velocities, np.zeros(n)])
    p.moment_inertia = np.column_stack([np.zeros((n, 2)), cell.masses * cell.radii**2 / 2])
    c = frame.contacts
    out.bonds.N, out.bonds.types = len(c), BOND_TYPES
    out.bonds.typeid = c.is_wall.astype(np.uint32)
    out.bonds.group = np.column_stack([c.i, c.j]).astype(np.uint32).reshape(-1, 2)
    out.log = {
        "bonds/fn": np.asarray(c.fn, np.float64),
        "bonds/ft": np.asarray(c.ft, np.float64),
        "particles/omega": np.asarray(frame.omega, np.float64),
        "stickslip/time": np.array([frame.time]),
    } | {f"wall/{f}": np.array([getattr(frame.wall, f)]) for f in WALL_FIELDS}
    return out


def export_gsd(run_path, out_path) -> Path:
    """Write every stored frame of a run to a GSD file; returns its path.

    y_c, the y shift, is the layer centre of the first frame (the same for all frames, so
    the wall's rise shows); Ly grows per frame to hold every particle.
    """
    hoomd = _gsd_hoomd()
    out_path = Path(out_path)
    with open_run(run_path) as run, hoomd.open(out_path, "w") as traj:
        y_centre = None
        for frame in run.frames():
            if y_centre is None:
                y_centre = layer_centre(run.cell, frame)
            traj.append(gsd_frame(run.cell, frame, y_centre))
    return out_path
