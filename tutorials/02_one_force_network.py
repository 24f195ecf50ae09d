# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # One force network, from numpy arrays
#
# stickslip's measures do not need a simulation: they take one frame of a cell, built
# from plain numpy arrays, and return numbers (the way freud or networkx are used on
# someone else's data). This tutorial builds a tiny cell by hand, 8 disks between two
# rough walls, writes its contact list, and computes
#
# - every per-frame measure (`stickslip.measures.pipeline.frame_measures`),
# - the persistence diagrams of its force network (`frame_diagrams`, the functions of
#   `stickslip.measures.topology`),
# - the pair measures against a second frame in which a few contacts changed
#   (`pair_measures`),
#
# and checks a few of the numbers by hand. Units are stickslip's reduced units: length d
# (the small-disk diameter), mass m, time tau_c, forces m d / tau_c^2. It runs in a few
# seconds (most of it compiling the numba kernels the first time).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from stickslip.measures.pipeline import frame_diagrams, frame_measures, pair_measures
from stickslip.measures.registry import BY_NAME
from stickslip.measures.topology import persistence, total_persistence, wasserstein
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall

# %% [markdown]
# ## The cell
#
# A `Cell` holds what does not change during a run: every particle's radius, mass and
# kind (`SYSTEM`, `BOTTOM` wall or `TOP` wall), the periodic box width Lx, the friction
# coefficients and the normal spring constant k_n (needed for the elastic energy Ep).
# Particles are ordered system first, then bottom wall, then top wall.
#
# Our cell is a square lattice of spacing `a = 0.98` in a box of width `Lx = 4 a`
# (periodic in x): a row of 4 bottom-wall disks at y = 0, two rows of 4 system disks
# at y = a and 2 a, and a row of 4 top-wall disks at y = 3 a. Every disk has diameter
# 1, so neighbours on the lattice overlap by 1 - a = 0.02: they touch.

# %%
a, per_row = 0.98, 4
box_width = per_row * a
n_system, n_wall = 2 * per_row, per_row
n = n_system + 2 * n_wall

kind = np.array([SYSTEM] * n_system + [BOTTOM] * n_wall + [TOP] * n_wall, dtype=np.int8)
radii = np.full(n, 0.5)
masses = (2 * radii) ** 2  # the disk of diameter 1 has mass 1
cell = Cell(radii, masses, kind, box_width=box_width, mu=0.7, mu_wall=0.7, k_n=4.9348)

column = np.arange(per_row)
x = (column + 0.5) * a
rows = {"system row 1": 1, "system row 2": 2, "bottom wall": 0, "top wall": 3}
positions = np.concatenate([np.column_stack([x, np.full(per_row, r * a)])
                            for r in rows.values()])  # fmt: skip
pd.DataFrame({"kind": kind, "radius": radii, "x": positions[:, 0], "y": positions[:, 1]})

# %% [markdown]
# Particle 0-3 is the lower system row, 4-7 the upper one, 8-11 the bottom wall and
# 12-15 the top wall.
#
# ## The contacts
#
# A `Contacts` list holds, for each contact, the two particles `i < j` (so a wall
# particle is always `j`), the normal force magnitude `fn >= 0` and the signed tangential
# force `ft` (|ft| <= mu fn), and whether `j` is a wall particle. The force on `i` is
# `fn n + ft t`, with `n` the unit vector from `j` to `i` (minimum image in x) and
# `t = (-n_y, n_x)`.
#
# We write them by hand: 4 horizontal contacts in each system row (3 inside the row and
# one across the periodic boundary, 3-0), 4 vertical contacts between the rows, and 4
# contacts of each system row with its wall. The vertical contacts carry most of the
# load, a force chain from wall to wall.

# %%
pairs = [
    # i, j, fn, ft
    (0, 1, 0.20, 0.05), (1, 2, 0.35, -0.10), (2, 3, 0.15, 0.02), (0, 3, 0.25, 0.08),  # row 1
    (4, 5, 0.30, -0.05), (5, 6, 0.10, 0.03), (6, 7, 0.40, 0.12), (4, 7, 0.18, -0.04),  # row 2
    (0, 4, 1.00, 0.20), (1, 5, 0.80, -0.30), (2, 6, 1.20, 0.84), (3, 7, 0.90, 0.10),  # chains
    (0, 8, 1.10, 0.10), (1, 9, 0.90, 0.00), (2, 10, 1.30, 0.20), (3, 11, 1.00, -0.10),
    (4, 12, 1.05, 0.30), (5, 13, 0.85, 0.10), (6, 14, 1.25, -0.20), (7, 15, 0.95, 0.00),
]  # fmt: skip
i, j, fn, ft = (np.array(c) for c in zip(*pairs, strict=True))
contacts = Contacts(i.astype(np.int32), j.astype(np.int32), fn.astype(float),
                    ft.astype(float), is_wall=kind[j] != SYSTEM)  # fmt: skip
print(f"{len(contacts)} contacts, {int((~contacts.is_wall).sum())} between system disks")

# %% [markdown]
# Drawn: the disks (system grey, walls dark) and each contact as a line whose width is
# its normal force (the contact 3-0 across the periodic boundary is drawn at both
# edges).

# %%
fig, ax = plt.subplots(figsize=(5, 4))
for p, r, k in zip(positions, radii, kind, strict=True):
    ax.add_patch(plt.Circle(p, r, color="0.8" if k == SYSTEM else "0.45", ec="k", lw=0.5))
for ci, cj, f in zip(i, j, fn, strict=True):
    d = positions[cj] - positions[ci]
    d[0] -= box_width * np.round(d[0] / box_width)  # minimum image in x
    ends = [(positions[ci], positions[ci] + d)]
    if not np.allclose(positions[ci] + d, positions[cj]):  # across the boundary
        ends.append((positions[cj] - d, positions[cj]))
    for p0, p1 in ends:
        ax.plot([p0[0], p1[0]], [p0[1], p1[1]], color="tab:red", lw=4 * f)
label = {"ha": "center", "va": "center", "fontsize": 8, "zorder": 3,
         "bbox": {"boxstyle": "round", "fc": "white", "lw": 0, "pad": 0.15}}  # fmt: skip
for ci in range(n):
    ax.annotate(str(ci), positions[ci] + (0.22, 0.22), **label)
ax.axvline(0, color="k", ls=":", lw=0.8)
ax.axvline(box_width, color="k", ls=":", lw=0.8)
ax.set_xlim(-0.6, box_width + 0.6)
ax.set_aspect("equal")
ax.set_title("contacts, line width = fn")
plt.show()

# %% [markdown]
# ## The frame
#
# A `Frame` is one sample: step and time, the positions, velocities and angular
# velocities of all particles, the contacts and the state of the top wall (`Wall`: its
# position, velocity, acceleration, the driving spring's force and its anchor). The
# wall's `y` sets the height of the cell in the stress; the speeds come from the system
# particles' velocities.

# %%
rng = np.random.default_rng(1)
velocities = np.zeros((n, 2))
velocities[:n_system] = 1e-3 * rng.standard_normal((n_system, 2))
wall = Wall(x=0.0, y=3 * a, vx=1e-4, vy=0.0, ax=0.0, ay=0.0, spring_force=0.3, anchor=0.5)
frame_a = Frame(step=0, time=0.0, positions=positions, velocities=velocities,
                omega=np.zeros(n), contacts=contacts, wall=wall)  # fmt: skip

# %% [markdown]
# ## Every per-frame measure
#
# `frame_measures` returns every column of stickslip's measure table that needs one frame
# only: the wall's state, the coordination number Z, the friction measures Ft_Fn and RMN,
# the total persistences TP0 and TP1, the speeds, the energies and the Cauchy stress.
# The registry (`stickslip.measures.registry.BY_NAME`) gives each one's unit and
# meaning.

# %%
measures = frame_measures(cell, frame_a)
pd.set_option("display.max_colwidth", 70)
table = pd.DataFrame({
    "value": list(measures.values()),
    "unit": [BY_NAME[k].unit for k in measures],
    "meaning": [BY_NAME[k].meaning for k in measures],
}, index=list(measures))  # fmt: skip
print(table.to_string())

# %% [markdown]
# ### Checked by hand
#
# - **Z** counts the contacts between two system disks, twice (each has two ends), per
#   system disk: 12 system-system contacts (4 + 4 in the rows, 4 between them) over 8
#   disks, Z = 2 x 12 / 8 = 3. The 8 wall contacts do not count.
# - **Ep** is the elastic energy of those 12 contacts, k_n delta^2 / 2 each, with the
#   overlap delta = 1 - a = 0.02 of every lattice neighbour (the forces we wrote do not
#   enter: Ep is a function of the geometry).
# - **RMN** is the ratio of mobile contacts (|ft| / fn within 1e-3 of mu) to the others:
#   only 2-6 (|ft| / fn = 0.84 / 1.2 = 0.7 = mu) is mobile, so RMN = 1 / 11.

# %%
z_by_hand = 2 * 12 / n_system
ep_by_hand = 12 * 0.5 * cell.k_n * (1 - a) ** 2
print(f"Z   = {measures['Z']:.6g}   by hand 2 x 12 / 8 = {z_by_hand:.6g}")
print(f"Ep  = {measures['Ep']:.6g}   by hand 12 k_n (1 - a)^2 / 2 = {ep_by_hand:.6g}")
print(f"RMN = {measures['RMN']:.6g}   by hand 1 / 11 = {1 / 11:.6g}")
assert np.isclose(measures["Z"], z_by_hand) and np.isclose(measures["Ep"], ep_by_hand)
assert np.isclose(measures["RMN"], 1 / 11)

# %% [markdown]
# ## The persistence diagrams
#
# The force network FN of a frame is the graph of the system disks with an edge per
# system-system contact, weighted by fn. Its superlevel filtration adds the edges from
# the strongest down (and fills a triangle when its weakest edge enters); PD0 records
# when connected components are born and merge (the elder rule), PD1 when loops appear.
# Each point is (birth, death) in force units; a component that never dies has death 0,
# and every PD1 death is set to 0 (docs/topology.md explains the conventions).
#
# Our lattice has no triangles, so every square of 4 contacts stays an open loop. The
# network is connected: one component lives forever (born at the strongest force,
# 1.2, death 0), the others merge into it. TP0 and TP1 are the sums of the lifespans.

# %%
pd0, pd1 = frame_diagrams(cell, frame_a)
print("PD0 (birth, death):\n", pd0)
print("PD1 (birth, death):\n", pd1)
print(f"TP0 = {total_persistence(pd0):.4g}, TP1 = {total_persistence(pd1):.4g}")

# %% [markdown]
# By hand, following the filtration: the edges enter in the order 1.2 (2-6), 1.0 (0-4),
# 0.9 (3-7), 0.8 (1-5), each a new component of two disks born at its weight. At 0.4
# the edge 6-7 joins {3, 7} to {2, 6}: the younger one, born at 0.9, dies, the point
# (0.9, 0.4). Then 1-2 at 0.35 ends {1, 5}, (0.8, 0.35), and 4-5 at 0.3 ends {0, 4},
# (1.0, 0.3). Those 7 edges connect all 8 disks; the 5 weaker system-system contacts
# (0.25, 0.2, 0.18, 0.15, 0.1) each close a loop that no triangle fills, the 5 points
# of PD1. So TP0 = 0.5 + 0.45 + 0.7 + 1.2 = 2.85 and TP1 = 0.88.

# %%
assert np.isclose(total_persistence(pd0), 0.5 + 0.45 + 0.7 + 1.2)
assert np.isclose(total_persistence(pd1), 0.25 + 0.2 + 0.18 + 0.15 + 0.1)
print("TP0 and TP1 agree with the hand count")

# %% [markdown]
# `frame_diagrams` is a thin wrapper: the same diagrams come from
# `stickslip.measures.topology.persistence` on any weighted graph, given as numpy arrays of
# edges and weights (here the 12 system-system contacts).

# %%
system = ~contacts.is_wall
edges = np.column_stack([contacts.i[system], contacts.j[system]])
same = persistence(n_system, edges, contacts.fn[system])
assert all(np.allclose(p, q) for p, q in zip(same, (pd0, pd1), strict=True))
print("persistence() on the edge list gives the same diagrams")

# %% [markdown]
# ## A second frame, and the pair measures
#
# The pair measures compare frame t with frame t + 1 (in a run, one sample later). Our
# second frame breaks two contacts, 1-2 and 1-5, and lets the chain through 2-6 carry
# more. `pair_measures` returns
#
# - W2B0 and W2B1, the 2-Wasserstein distances between the two frames' PD0s and PD1s,
# - f_plr and f_ptb, the left-right and top-bottom percolation thresholds of the
#   differential force network DFN (edges of either frame, weight |fn(t+1) - fn(t)|),
# - r_bc, the fraction of frame t's system-system contacts broken at t + 1, and f_bc,
#   their mean normal force at t.

# %%
changed = {(1, 2): None, (1, 5): None, (2, 6): 1.5, (6, 7): 0.6}  # None: the contact breaks
rows_b = [(ci, cj, changed.get((ci, cj), f), t) for ci, cj, f, t in pairs
          if (ci, cj) not in changed or changed[(ci, cj)] is not None]  # fmt: skip
i_b, j_b, fn_b, ft_b = (np.array(c) for c in zip(*rows_b, strict=True))
contacts_b = Contacts(i_b.astype(np.int32), j_b.astype(np.int32), fn_b.astype(float),
                      ft_b.astype(float), is_wall=kind[j_b] != SYSTEM)  # fmt: skip
frame_b = Frame(step=1, time=0.2, positions=positions, velocities=velocities,
                omega=np.zeros(n), contacts=contacts_b, wall=wall)  # fmt: skip

pairs_ab = pair_measures(cell, frame_a, frame_b)
for name, value in pairs_ab.items():
    print(f"{name:6s} {value:10.4g}  {BY_NAME[name].unit:14s} {BY_NAME[name].meaning}")

# %% [markdown]
# f_ptb = 0.8: the strongest DFN edge is the broken contact 1-5, weight |0 - 0.8|, and it
# alone joins a disk on the bottom wall (1) to one on the top wall (5). f_plr = 0: the
# changed edges (1-2, 2-6, 6-7) do not make a cluster that wraps around the periodic box;
# only with the unchanged ones, of weight 0, does one.
#
# By hand: 2 of the 12 system-system contacts broke, so r_bc = 2 / 12, and their mean
# force at t was (0.35 + 0.80) / 2 = 0.575. W2B0 is the Wasserstein distance of the two
# PD0s, which `wasserstein` computes from the diagrams directly.

# %%
pd0_b, pd1_b = frame_diagrams(cell, frame_b)
print(f"r_bc = {pairs_ab['r_bc']:.6g}   by hand 2 / 12 = {2 / 12:.6g}")
print(f"f_bc = {pairs_ab['f_bc']:.6g}   by hand (0.35 + 0.80) / 2 = {0.575:.6g}")
print(f"W2B0 = {pairs_ab['W2B0']:.6g}   wasserstein(PD0(t), PD0(t+1)) = "
      f"{wasserstein(pd0, pd0_b):.6g}")  # fmt: skip
print(f"Z at t + 1 = {frame_measures(cell, frame_b)['Z']:.6g}   by hand 2 x 10 / 8 = 2.5")

# %% [markdown]
# ## What next
#
# The same functions run on every frame of a run: `stickslip.measures.pipeline.measure_table`
# (or `MeasureAccumulator`, fed one frame at a time, e.g. from a live simulation) makes
# the table with a row per frame, and `stickslip measures RUN.h5` does it from the
# command line. Tutorial 3 brings a whole series of frames in from CSV tables.
