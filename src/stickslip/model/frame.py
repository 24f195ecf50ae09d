"""One sampled state of the cell: the data every writer, reader and measure exchanges.

Units are reduced: length d (small-disk diameter), mass m (small-disk mass), time tau_c
(binary collision time).

Particle indexing (fixed for a whole run):
  0 .. n_system-1                 system particles
  n_system .. n_system+n_bottom-1 bottom-wall particles (fixed)
  the rest                        top-wall particles (one rigid body)
`kind` holds SYSTEM, BOTTOM or TOP for every particle.

Contact convention: for a contact (i, j), i < j always (so a wall particle is always j);
the unit normal n points from j to i (minimum image in x), t = (-n_y, n_x). The force on
particle i is fn * n + ft * t and the force on j is its negative. fn >= 0 is the normal
force magnitude, ft the signed tangential force, |ft| <= mu * fn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SYSTEM, BOTTOM, TOP = 0, 1, 2




def min_image_x(d, box_width: float) -> np.ndarray:
    """Displacements d (n, 2; |dx| < 1.5 box_width) with x folded into [-Lx/2, Lx/2], the
    minimum image: a new array. The arithmetic of the engine's dem.space.min_image (the
    same bits), in numpy, for code outside the kernels."""
    d = np.array(d, dtype=np.float64)
    dx, lx = d[:, 0], float(box_width)
    d[:, 0] = np.where(dx > 0.5 * lx, dx - lx, np.where(dx < -0.5 * lx, dx + lx, dx))
    return d


@dataclass(frozen=True)
class Cell:
    """What does not change during a run: particle sizes, masses, kinds and the box."""

    radii: np.ndarray  # (n,) float64, units d
    masses: np.ndarray  # (n,) float64, units m
    kind: np.ndarray  # (n,) int8: SYSTEM, BOTTOM or TOP
    box_width: float  # Lx, periodic length in x, units d
    mu: float  # particle-particle friction coefficient
    mu_wall: float  # particle-wall friction coefficient
    k_n: float  # normal spring constant, units m / tau_c^2

    @property
    def n_system(self) -> int:
        return int(np.count_nonzero(self.kind == SYSTEM))


@dataclass(frozen=True)
class Contacts:
    """The contact list of one frame; arrays of equal length n_contacts."""

    i: np.ndarray  # int32
    j: np.ndarray  # int32, j > i
    fn: np.ndarray  # float64, normal force magnitude >= 0, units m d / tau_c^2
    ft: np.ndarray  # float64, signed tangential force along t
    is_wall: np.ndarray  # bool, j is a wall particle

    def __len__(self) -> int:
        return len(self.i)

    @classmethod
    def from_pair_forces(cls, cell: Cell, positions, a, b, force_on_a) -> Contacts:
        """The touching pairs among (a, b) (particle indices in either order, any number
        of times) in the frame's convention, from the force (x, y) on a: i < j, sorted by
        (i, j), each pair once, pairs of two wall particles dropped; fn and ft are the
        force on i along n (from j to i, minimum image in x) and t. fn is not clipped."""
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        i, j = np.minimum(a, b), np.maximum(a, b)
        force = np.asarray(force_on_a, float) * np.where(a == i, 1.0, -1.0)[:, None]
        d = min_image_x(positions[i] - positions[j], cell.box_width)
        r2 = np.einsum("ij,ij->i", d, d)
        keep = (r2 < (cell.radii[i] + cell.radii[j]) ** 2) & (cell.kind[i] == SYSTEM) & (i != j)
        _, first = np.unique(i[keep] * len(cell.radii) + j[keep], return_index=True)
        k = np.flatnonzero(keep)[first]
        n = d[k] / np.sqrt(r2[k])[:, None]
        fn = force[k, 0] * n[:, 0] + force[k, 1] * n[:, 1]
        ft = force[k, 1] * n[:, 0] - force[k, 0] * n[:, 1]
        return cls(i[k].astype(np.int32), j[k].astype(np.int32), fn, ft,
                   cell.kind[j[k]] != SYSTEM)  # fmt: skip


@dataclass(frozen=True)
class Wall:
    """State of the rigid top wall and its driving spring at one sample."""

    x: float
    y: float
    vx: float
    vy: float
    ax: float
    ay: float
    spring_force: float  # k_s (anchor - x), units m d / tau_c^2
    anchor: float  # x of the spring's pulled end


@dataclass(frozen=True)
class Frame:
    """One sample: time, particle kinematics of all particles, contacts and wall."""

    step: int
    time: float  # units tau_c
    positions: np.ndarray  # (n, 2); x wrapped into [0, box_width)
    velocities: np.ndarray  # (n, 2)
    omega: np.ndarray  # (n,) angular velocity, units 1 / tau_c
    contacts: Contacts
    wall: Wall
