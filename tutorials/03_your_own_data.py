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
# # Your own data through the analysis
#
# Any simulation or experiment that can write a table can use stickslip's measures and
# slip detection: three tables (particles, contacts, and the top wall) become a run file
# with `stickslip.io.tables.import_table` (on the command line: `stickslip import-table`),
# and from there everything reads it like one of stickslip's own runs.
#
# Here we make the tables ourselves with pandas, for a small sheared cell of 18 disks
# between two walls over 24 frames, with two slips of the top wall, then
#
# 1. import them into a run file,
# 2. compute the measure table, a row per frame (`stickslip.analysis.runs.run_measures`),
# 3. detect the slips in the wall's velocity (`stickslip.analysis.runs.run_events`).
#
# The column names and options are in docs/interop.md, "Tables from other codes and
# experiments". Everything is written into the folder `my_data/` of the working
# directory. It runs in a few seconds.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from stickslip.analysis.runs import run_events, run_measures
from stickslip.analysis.slips import SlipDetection
from stickslip.io.tables import import_table
from stickslip.store import open_run

data = Path("my_data")
data.mkdir(exist_ok=True)
rng = np.random.default_rng(7)

# %% [markdown]
# ## The wall: two slips
#
# One row per frame: `time` is required; the top wall's `x`, `y`, `vx` and the driving
# spring's force `spring_force` are optional (a tracked wall gives `x` and `vx`, a force
# sensor `spring_force`). Slip detection reads `vx`.
#
# Our frames are 5 tau_c apart. The wall creeps at about 1e-4 d / tau_c (a little faster
# just before each slip) while the spring loads, and slips at frames 7 and 17: its
# velocity jumps past 2e-3 d / tau_c for two frames and the spring force drops.

# %%
n_frames, dt = 24, 5.0
frames = np.arange(n_frames)
time = frames * dt
vx = 1e-4 * (1 + 0.1 * rng.standard_normal(n_frames))
slips = (7, 17)
for s in slips:
    vx[s - 2 : s] *= 2.0  # the creep speeds up before the slip
    vx[s : s + 2] = (2.5e-2, 6e-3)  # the slip
wall_x = np.concatenate([[0.0], np.cumsum(vx[1:] * dt)])
k_s, v_s = 0.1, 5e-3
spring_force = k_s * (v_s * time - wall_x) + 0.2
box_width, height = 6 * 0.98, 4 * 0.98
wall = pd.DataFrame({"frame": frames, "time": time, "x": wall_x, "y": height, "vx": vx,
                     "spring_force": spring_force})  # fmt: skip
wall.to_csv(data / "wall.csv", index=False)
wall.head(10)

# %% [markdown]
# ## The particles
#
# One row per particle per frame: `frame`, `id` (any integer numbering), `x`, `y`,
# `radius`; optionally `vx`, `vy`, `omega`, `kind` (0 system, the default; 1 bottom
# wall; 2 top wall) and `mass` (default (2 r)^2). Every frame lists the same particles.
#
# A square lattice of spacing 0.98 in a box 6 x 0.98 wide (periodic in x): a row of 6
# bottom-wall disks, three rows of 6 system disks and a row of 6 top-wall disks. Each
# frame shears it: a disk at height y is carried by y / H of the wall's displacement.

# %%
per_row, a = 6, 0.98
row_of = np.repeat(np.arange(5), per_row)  # 0: bottom wall, 1-3: system, 4: top wall
column = np.tile(np.arange(per_row), 5)
kind = np.select([row_of == 0, row_of == 4], [1, 2], 0)
ids = 101 + np.arange(row_of.size)  # an experiment's own numbering
radius = np.full(row_of.size, 0.5)

tables = []
for f in frames:
    share = row_of / 4  # fraction of the wall's motion
    jitter = 2e-3 * rng.standard_normal((row_of.size, 2)) * (kind == 0)[:, None]
    tables.append(pd.DataFrame({
        "frame": f, "id": ids, "kind": kind, "radius": radius,
        "x": (column + 0.5) * a + share * wall_x[f] + jitter[:, 0],
        "y": row_of * a + jitter[:, 1],
        "vx": share * vx[f], "vy": 0.0,
    }))  # fmt: skip
particles = pd.concat(tables, ignore_index=True)
particles.to_csv(data / "particles.csv", index=False)
print(f"{len(particles)} rows: {row_of.size} particles x {n_frames} frames")
particles.head()

# %% [markdown]
# ## The contacts
#
# One row per contact per frame: `frame`, `i`, `j` (particle ids, either order), `fn`
# (normal force magnitude) and optionally `ft` (signed tangential force; the force on i
# is fn n + ft t, n the unit vector from j to i). We list the lattice neighbours: each
# disk touches its left and right neighbour (across the periodic boundary too) and the
# disks above and below. The forces grow with the spring's load, the tangential ones
# mobilize before a slip, and during a slip a quarter of the contacts break.

# %%
index = row_of * per_row + column
right = [(index[k], row_of[k] * per_row + (column[k] + 1) % per_row)
         for k in range(row_of.size) if 1 <= row_of[k] <= 3]  # fmt: skip
up = [(index[k], index[k] + per_row) for k in range(row_of.size) if row_of[k] <= 3]
lattice = np.array(right + up)
vertical = np.array([False] * len(right) + [True] * len(up))

rows = []
for f in frames:
    load = spring_force[f] / spring_force.max()
    fn = load * np.where(vertical, 1.0, 0.4) * (1 + 0.2 * rng.random(len(lattice)))
    since = min(f - s for s in (-10, *slips) if s <= f)  # frames since the last slip
    mobilized = np.minimum(1.0, (0.3 + 0.07 * since) * rng.uniform(0.6, 1.2, len(lattice)))
    ft = 0.7 * fn * mobilized * rng.choice([-1, 1], len(lattice))  # |ft| <= mu fn, mu = 0.7
    keep = np.ones(len(lattice), bool)
    if any(s <= f < s + 2 for s in slips):
        keep[rng.choice(len(lattice), len(lattice) // 4, replace=False)] = False
    i, j = ids[lattice[keep, 0]], ids[lattice[keep, 1]]
    rows.append(pd.DataFrame({"frame": f, "i": i, "j": j, "fn": fn[keep], "ft": ft[keep]}))
contacts = pd.concat(rows, ignore_index=True)
contacts.to_csv(data / "contacts.csv", index=False)
print(f"{len(contacts)} contact rows")
contacts.head()

# %% [markdown]
# ## Import
#
# `import_table` checks the tables (a problem is a one-line `TableFormatError` naming
# the file, row and column) and writes the run file. `box_width` (the periodic length) is
# required; `k_n` (for the elastic energy) and `mu` (for the mobilized contacts, RMN) are
# the constants the tables cannot give. What is missing is stored as NaN with a warning
# naming the measures it leaves undefined. Values are taken as given: nothing is
# converted, so tables in other units give measures in those units.

# %%
run = import_table(data / "particles.csv", data / "contacts.csv", data / "run.h5",
                   box_width=box_width, wall=data / "wall.csv", k_n=4.9348, mu=0.7,
                   overwrite=True)  # fmt: skip
with open_run(run) as r:
    print(f"{run}: {r.n_samples} samples, {r.cell.n_system} system particles")

# %% [markdown]
# ## The measure table
#
# `run_measures` measures every stored frame: a row per frame, every column of
# docs/measures.md: the wall's state, Z, the friction measures, the total persistences
# TP0 and TP1, the speeds and energies, the stresses, and the pair measures (W2B0, W2B1,
# the percolation thresholds, the broken contacts), which compare each frame with the
# next (the last row has none). The command line does the same with
# `stickslip measures my_data/run.h5 -o measures.parquet`.

# %%
measures = run_measures(run)
pd.set_option("display.max_columns", 12)
measures[["time", "wall_vx", "spring_force", "Z", "Ft_Fn", "RMN", "TP0", "TP1", "W2B0",
          "r_bc"]].head(12)  # fmt: skip

# %% [markdown]
# ## The slips
#
# `run_events` detects slips in the wall's `vx` as stickslip does for its own runs
# (docs/events.md): a slip starts where vx crosses the rough threshold v_rough upwards,
# its onset is moved back to where vx left its quiet level (the fine threshold), and it
# ends when vx and its mean over the `end_window` samples before are back below v_rough.
# The default thresholds are in stickslip's reduced units and its sampling (v_rough =
# 2e-3 d / tau_c, slips at least 30 tau_c apart, a 50-sample end window); with 24 frames
# we shorten the end window to 3 samples. Data in other units need their own thresholds.

# %%
events = run_events(run, SlipDetection(v_rough=2e-3, min_separation=30.0, end_window=3))
print(f"{len(events)} slips detected, onsets at frames {events.onsets.tolist()}")
events.table[["rough_onset", "onset", "onset_time", "end", "duration", "force_drop",
              "x_advance", "peak_vx"]]  # fmt: skip

# %% [markdown]
# vx crosses v_rough at frames 7 and 17 (`rough_onset`), where we put the slips, but the
# onsets are frames 5 and 15: the creep that sped up in the two frames before each slip
# is already above the fine threshold (mean + standard deviation of the quiet vx), so
# the onset moves back to where vx left its quiet level. The contacts we broke show in
# the measure table at the slips: Z falls, and r_bc, the fraction of a frame's contacts
# broken in the next, rises in the row before.

# %%
fig, axes = plt.subplots(3, 1, figsize=(6, 6), sharex=True)
for ax, name in zip(axes, ("wall_vx", "Z", "r_bc"), strict=True):
    ax.plot(measures["time"], measures[name], marker="o", ms=3)
    ax.set_ylabel(name)
    for t in events.table["onset_time"]:
        ax.axvline(t, color="tab:red", lw=0.8)
axes[0].set_yscale("log")
axes[-1].set_xlabel("time (tau_c)")
axes[0].set_title("red: slip onsets")
fig.tight_layout()
fig.savefig(data / "slips.png", dpi=100)
plt.show()

# %% [markdown]
# ## What next
#
# With a long series and many slips, the rest of the analysis runs on the run file as
# well: `stickslip report my_data/run.h5` (the superposed-epoch averages before the
# slips, the verdict against the paper) and `stickslip forecast my_data/run.h5`.
# Tutorial 1 shows the whole job on a simulated cell.
