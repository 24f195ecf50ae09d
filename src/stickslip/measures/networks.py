"""Contact, force and differential force networks of the system particles (paper Sec. 3.2).

Vertices are the system particles 0 .. n_system-1 (wall particles are left out). An edge
(i, j) with i < j is keyed by the int64 key ``i * n + j`` (n = number of particles in the
cell), so edge sets of two frames are matched by merging sorted keys.

Shapes: ``edges`` is an (E, 2) int64 array, ``weights`` an (E,) float64 array; forces are in
units of m d / tau_c^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stickslip.measures._kernels import geometry, member, merge_forces
from stickslip.model.errors import StickslipError
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame


class MeasureError(StickslipError, ValueError):
    """A frame the measures cannot take: the message names the frame and the contact."""


def check_frame(cell: Cell, frame: Frame) -> None:
    """Raise `MeasureError` naming the first contact (its row in the frame's list) that is
    not a contact of the cell, or a system-system contact whose forces are not finite or
    whose normal force is negative (force-network weights are force magnitudes)."""
    c, n = frame.contacts, len(cell.radii)
    if frame.positions.shape != (n, 2) or not np.all(np.isfinite(frame.positions)):
        raise MeasureError(f"positions of shape {frame.positions.shape} not all finite, or "
                           f"not the ({n}, 2) of the cell")  # fmt: skip
    bad = np.flatnonzero((c.i < 0) | (c.j >= n) | (c.i >= c.j))
    if bad.size:
        k = int(bad[0])
        raise MeasureError(f"contact {k} joins particles {c.i[k]} and {c.j[k]}: "
                           f"not 0 <= i < j < {n}")  # fmt: skip
    sys = system_mask(cell, c)
    bad = np.flatnonzero(sys & ~(np.isfinite(c.fn) & np.isfinite(c.ft) & (c.fn >= 0)))
    if bad.size:
        k = int(bad[0])
        raise MeasureError(
            f"contact {k} (particles {c.i[k]} and {c.j[k]}) has fn = {c.fn[k]:.4g}, "
            f"ft = {c.ft[k]:.4g}: force-network weights must be finite and >= 0"
            + (f" ({bad.size} such contacts)" if bad.size > 1 else "")
        )


def system_mask(cell: Cell, contacts: Contacts) -> np.ndarray:
    """(n_contacts,) bool: True for contacts between two system particles."""
    kind = cell.kind
    return (~contacts.is_wall) & (kind[contacts.i] == SYSTEM) & (kind[contacts.j] == SYSTEM)


def edge_keys(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """(E,) int64 keys ``i * n + j`` of the edges (i, j), i < j."""
    return i.astype(np.int64) * np.int64(n) + j.astype(np.int64)


def keys_to_edges(keys: np.ndarray, n: int) -> np.ndarray:
    """Inverse of `edge_keys`: (E, 2) int64 array of (i, j)."""
    i, j = np.divmod(keys, np.int64(n))
    return np.stack([i, j], axis=1)


@dataclass(frozen=True, eq=False)
class SystemContacts:
    """The system-system contacts of one frame, sorted by key, with their geometry.

    Computed once per frame and shared by every measure (pass it as ``sc=``).
    keys, i, j: (E,) int64; fn, ft: (E,) float64 (m d / tau_c^2); normal: (E, 2) unit
    vectors from j to i (minimum image); dist: (E,) centre distances (d); at_bottom, at_top:
    (n_system,) bool, the system particles touching the bottom / top wall.
    """

    keys: np.ndarray
    i: np.ndarray
    j: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    normal: np.ndarray
    dist: np.ndarray
    at_bottom: np.ndarray
    at_top: np.ndarray

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) int64 edges (i, j)."""
        return np.stack([self.i, self.j], axis=1)


def system_contacts(cell: Cell, frame: Frame) -> SystemContacts:
    """Select, sort and measure the system-system contacts of `frame` (`check_frame`)."""
    check_frame(cell, frame)
    c = frame.contacts
    m = system_mask(cell, c)
    i, j = c.i[m].astype(np.int64), c.j[m].astype(np.int64)
    keys = edge_keys(i, j, len(cell.radii))
    fn, ft = c.fn[m], c.ft[m]
    if not np.all(keys[1:] > keys[:-1]):  # engine lists usually come sorted
        order = np.argsort(keys, kind="stable")
        keys, i, j, fn, ft = keys[order], i[order], j[order], fn[order], ft[order]
        if np.any(same := keys[1:] == keys[:-1]):
            k = int(np.flatnonzero(same)[0])
            rows = np.flatnonzero(m)[order[k : k + 2]]
            raise MeasureError(f"contacts {rows[0]} and {rows[1]} both join particles "
                               f"{i[k]} and {j[k]}")  # fmt: skip
    normal, dist = contact_geometry(cell, frame.positions, i, j)
    return SystemContacts(
        keys, i, j, fn.astype(np.float64), ft.astype(np.float64), normal, dist,
        _touching(cell, c, BOTTOM), _touching(cell, c, TOP),
    )  # fmt: skip


def resolve(cell: Cell, frame: Frame, sc: SystemContacts | None) -> SystemContacts:
    """`sc` if given, else `system_contacts(cell, frame)`."""
    return system_contacts(cell, frame) if sc is None else sc


def contact_network(cell: Cell, frame: Frame, *, sc: SystemContacts | None = None) -> np.ndarray:
    """CN(t): (E, 2) int64 edges (i, j), i < j, sorted by key; system particles only."""
    return resolve(cell, frame, sc).edges


def force_network(
    cell: Cell, frame: Frame, *, sc: SystemContacts | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """FN(t): edges of CN(t) and their weights, the normal force magnitude fn (m d/tau_c^2)."""
    sc = resolve(cell, frame, sc)
    return sc.edges, sc.fn


def match_keys(keys_a: np.ndarray, keys_b: np.ndarray) -> np.ndarray:
    """For each key of `keys_a`, True if it is in `keys_b` (sorted, unique)."""
    return member(keys_a, keys_b)


def differential_force_network(
    cell: Cell,
    frame_a: Frame,
    frame_b: Frame,
    *,
    sc_a: SystemContacts | None = None,
    sc_b: SystemContacts | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """DFN(t): edges of CN(t) union CN(t+1), weight |fn(t+1) - fn(t)|, a missing contact 0.

    Returns (edges (E, 2) int64 sorted by key, weights (E,) float64, units m d / tau_c^2).
    """
    sc_a, sc_b = resolve(cell, frame_a, sc_a), resolve(cell, frame_b, sc_b)
    union, f_a, f_b = merge_forces(sc_a.keys, sc_a.fn, sc_b.keys, sc_b.fn)
    return keys_to_edges(union, len(cell.radii)), np.abs(f_b - f_a)


def _touching(cell: Cell, c: Contacts, wall_kind: int) -> np.ndarray:
    """(n_system,) bool: system particles in contact with a wall of `wall_kind`."""
    kind = cell.kind
    m = c.is_wall & (kind[c.j] == wall_kind) & (kind[c.i] == SYSTEM)
    flags = np.zeros(cell.n_system, dtype=bool)
    flags[c.i[m]] = True
    return flags


def wall_touching(cell: Cell, frame: Frame, wall_kind: int) -> np.ndarray:
    """Sorted unique indices of system particles in contact with a wall (BOTTOM or TOP)."""
    if wall_kind not in (BOTTOM, TOP):
        raise ValueError("wall_kind must be BOTTOM or TOP")
    return np.flatnonzero(_touching(cell, frame.contacts, wall_kind)).astype(np.int64)


def contact_geometry(
    cell: Cell, positions: np.ndarray, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals n (E, 2), from j to i with the minimum image in x, and distances (E,) d.

    Coincident centres get n = (0, 0).
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    return geometry(pos, i.astype(np.int64), j.astype(np.int64), float(cell.box_width))
