"""Small hand-made cells and frames for the measure tests."""

from __future__ import annotations

import networkx as nx
import numpy as np

from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall


def make_cell(radii, kind, *, box_width=10.0, mu=0.7, mu_wall=2.0, k_n=100.0, masses=None):
    """A Cell; masses default to (2 R)^2 (unit areal density in units of the small disk)."""
    radii = np.asarray(radii, dtype=np.float64)
    if masses is None:
        masses = (2.0 * radii) ** 2
    return Cell(
        radii=radii,
        masses=np.asarray(masses, dtype=np.float64),
        kind=np.asarray(kind, dtype=np.int8),
        box_width=float(box_width),
        mu=mu,
        mu_wall=mu_wall,
        k_n=k_n,
    )


def make_contacts(cell, rows):
    """Contacts from rows (i, j, fn, ft); is_wall from the kind of j."""
    rows = list(rows)
    i = np.array([r[0] for r in rows], dtype=np.int32)
    j = np.array([r[1] for r in rows], dtype=np.int32)
    assert np.all(i < j)
    return Contacts(
        i=i,
        j=j,
        fn=np.array([r[2] for r in rows], dtype=np.float64),
        ft=np.array([r[3] for r in rows], dtype=np.float64),
        is_wall=cell.kind[j] != SYSTEM,
    )


def make_wall(y=4.0, x=0.0, vx=0.0, ax=0.0, spring_force=0.0):
    return Wall(x=x, y=y, vx=vx, vy=0.0, ax=ax, ay=0.0, spring_force=spring_force, anchor=0.0)


def make_frame(cell, positions, rows, *, velocities=None, time=0.0, wall=None, step=0):
    """A Frame from positions (n, 2), contact rows (i, j, fn, ft) and optional velocities."""
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    if velocities is None:
        velocities = np.zeros((n, 2))
    return Frame(
        step=step,
        time=time,
        positions=positions,
        velocities=np.asarray(velocities, dtype=np.float64),
        omega=np.zeros(n),
        contacts=make_contacts(cell, rows),
        wall=wall if wall is not None else make_wall(),
    )


def lattice_cell(nx=6, ny=5, spacing=0.98):
    """System disks (R = 0.5) on a triangular lattice, a bottom and a top wall row.

    Returns (cell, positions, neighbour pairs (P, 2) with i < j, wall y).
    """
    width = nx * spacing
    row_h = spacing * np.sqrt(3.0) / 2.0
    pos = []
    for r in range(ny):
        for c in range(nx):
            pos.append(((c + 0.5 * (r % 2)) * spacing, (r + 1) * row_h))
    bottom = [(c * spacing, 0.0) for c in range(nx)]
    top_y = (ny + 1) * row_h
    top = [((c + 0.5 * (ny % 2)) * spacing, top_y) for c in range(nx)]
    positions = np.array(pos + bottom + top)
    kind = [SYSTEM] * len(pos) + [BOTTOM] * nx + [TOP] * nx
    cell = make_cell(np.full(len(positions), 0.5), kind, box_width=width)
    d = positions[:, None, :] - positions[None, :, :]
    d[..., 0] -= width * np.round(d[..., 0] / width)
    dist = np.hypot(d[..., 0], d[..., 1])
    i, j = np.nonzero(np.triu(dist < 1.0, k=1))
    pairs = np.stack([i, j], axis=1)
    keep = ~((cell.kind[i] != SYSTEM) & (cell.kind[j] != SYSTEM))
    return cell, positions, pairs[keep], top_y


def lattice_frames(n_frames=5, seed=0, drop=0.15):
    """(cell, frames): consecutive frames of a lattice cell with random forces.

    Each frame keeps a random (1 - drop) of the neighbour contacts, fn uniform in (0.1, 2),
    ft in [-mu fn, mu fn] (a quarter at the Coulomb limit), small random velocities.
    """
    rng = np.random.default_rng(seed)
    cell, positions, pairs, top_y = lattice_cell()
    frames = []
    for k in range(n_frames):
        keep = pairs[rng.random(len(pairs)) > drop]
        fn = rng.uniform(0.1, 2.0, len(keep))
        mu = np.where(cell.kind[keep[:, 1]] == SYSTEM, cell.mu, cell.mu_wall)
        ft = rng.uniform(-1.0, 1.0, len(keep)) * mu * fn
        at_limit = rng.random(len(keep)) < 0.25
        ft[at_limit] = np.sign(ft[at_limit]) * mu[at_limit] * fn[at_limit]
        rows = zip(keep[:, 0], keep[:, 1], fn, ft, strict=True)
        vel = rng.normal(0.0, 1e-3, positions.shape)
        wall = make_wall(y=top_y, x=1e-3 * k, vx=1e-3, ax=1e-4 * k, spring_force=0.1 + 0.01 * k)
        frames.append(
            make_frame(cell, positions, rows, velocities=vel, time=0.2 * k, wall=wall, step=10 * k)
        )
    return cell, frames


def brute_force_percolation(x, edges, w, width, bottom, top):
    """Highest weight level whose subgraph wraps (cycle basis) / joins bottom to top."""

    def wraps(g):
        for cycle in nx.cycle_basis(g):
            a = x[cycle]
            b = x[np.roll(cycle, -1)]
            step = b - a
            step -= width * np.round(step / width)
            if abs(step.sum()) > width / 2:
                return True
        return False

    def joins(g):
        return any(c & set(bottom) and c & set(top) for c in nx.connected_components(g))

    f_lr = f_tb = 0.0
    for level in np.unique(w)[::-1]:
        g = nx.Graph()
        g.add_edges_from(map(tuple, edges[w >= level]))
        if f_lr == 0.0 and wraps(g):
            f_lr = float(level)
        if f_tb == 0.0 and joins(g):
            f_tb = float(level)
    return f_lr, f_tb
