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
# # The paper in ten minutes
#
# stickslip reproduces Kramar, Cheng, Basak & Kondic, "On intermittency in sheared
# granular systems": a sheared layer of frictional disks moves by stick-slip, and the
# paper reports how the wall's motion, the contact forces and the topology of the force
# network change before each slip. The main job does all of it in one call: simulate,
# detect the slips, measure every quantity in the window before each slip, average over
# the slips (a superposed-epoch analysis), compare each measure with what the paper
# states (the *verdict*), and write a report.
#
# The full-size reproduction is an ensemble of 13 realizations of the paper's cell
# (2500 disks), about 9 CPU-hours (4.5 h on two workers):
#
#     stickslip run paper --realizations 13 --workers 2 -o paper-ensemble
#
# (docs/reproduction.md shows its results). Here we run the same job on a toy: two
# realizations of a 60-disk cell with a stiff spring, about ten slips each, in under a
# minute on two cores (the very first run on a machine also compiles the engine's numba
# kernels, a few minutes; later runs reuse them). Too few slips to decide anything, so
# expect "inconclusive" verdicts; the point is to see every step and where its results
# land. Everything is written into the folder `paper-in-ten-minutes/` of the working
# directory.

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Image, display

from stickslip.model.config import apply_overrides, load_preset
from stickslip.orchestrate.job import run_job
from stickslip.present.verdict_text import summary_lines

# %% [markdown]
# ## The config
#
# A run is described by a config: a preset (`demo` or `paper`; `stickslip config paper`
# prints one) or a TOML file, with overrides, the same `key=value` strings as the command line's
# `--set`. We shrink the `demo` cell to 60 disks in a box 8 d wide, shorten the
# preparation, record 6000 samples (a frame every 100) and stiffen the driving spring
# (`k_s`), which makes slips frequent.

# %%
TINY = ["n_particles=60", "box_width=8.0", "top_wall_particles=7", "prepare_steps=2000",
        "samples=6000", "frame_every=100", "checkpoint_every=500", "relax_ratio=1e-3",
        "k_s=0.1"]  # fmt: skip
cfg = apply_overrides(load_preset("demo"), TINY)
print(f"{cfg.n_particles} disks, box width {cfg.box_width} d, k_s = {cfg.k_s}, "
      f"{cfg.samples} samples")  # fmt: skip

# %% [markdown]
# ## The ensemble
#
# `run_job` with `realizations=2` runs two realizations, the config with seeds 1 and 2
# (each its own random cell, relaxation, preparation and production), as Dask tasks on
# local worker processes, then pools their slips into one analysis. Its command-line
# form is
#
#     stickslip run demo --realizations 2 --workers 2 --no-forecast \
#         -o paper-in-ten-minutes --set n_particles=60 --set box_width=8.0 ...
#
# Rerunning it reuses what is finished (and resumes a killed simulation).
# `forecast=False` skips the slip forecast (docs/forecast.md), so the report comes
# sooner.

# %%
out = Path("paper-in-ten-minutes")
result = run_job(cfg, out, realizations=2, workers=2, forecast=False, progress=False)
report = result.report.parent
print(f"the report: {result.report}")
result.realizations[["realization", "seed", "status", "slips", "used", "rate", "mean_drop"]]

# %% [markdown]
# Each realization's row: its slips, how many of them were used for the averages (a
# slip too close to the previous one, or to the start of the series, is left out), the
# slip rate per 1000 tau_c and the mean drop of the spring force. Every onset is in
# `result.events` (and `report/events.csv`).

# %%
result.events[["realization", "onset_time", "duration", "force_drop", "peak_vx"]].head()

# %% [markdown]
# ## The verdict
#
# For every measure the paper makes a claim about (the wall's velocity doubling before a
# slip, the total persistence TP0 rising, the broken contacts, ...), the verdict table
# says whether this ensemble *agrees*, *disagrees*, is *inconclusive* (the effect is not
# resolved, or too few events) or *untestable* (the paper states nothing testable), in
# four windows before (and after) the slips, with the effect, its 95 % interval and the
# reason. `summary_lines` turns it into one sentence per window.

# %%
for line in summary_lines(result.verdict):
    print(line)

# %% [markdown]
# A few rows of the paper's window ("fixed": the 20 tau_c before each onset):

# %%
fixed = result.verdict[result.verdict["window"] == "fixed"]
pd.set_option("display.max_colwidth", 60)
fixed[["measure", "paper", "verdict", "effect_name", "effect", "reason"]].head(8)

# %% [markdown]
# ## The report
#
# The report folder holds the pooled tables (`events.csv`, `epoch.csv` with the mean and
# standard error of every measure at each time before the onsets, `verdict.csv`, ...),
# the figures of the paper as PNG and PDF, and `index.html`, which shows them all. Here is
# the mean wall motion before the slips (the paper's Fig. 6):

# %%
print(sorted(p.name for p in report.glob("*.png")))
display(Image(filename=str(report / "fig06_wall_mean.png"), width=600))

# %% [markdown]
# The numbers behind the figures are in `result.stats`, the pooled superposed-epoch
# statistics (and in `report/epoch.csv`), to draw as you like: here the total
# persistence TP0 of the force network (the paper's Fig. 7e: it increases linearly
# before a slip), averaged over the slips, against the time to the onset, with its
# standard error. (stickslip draws with matplotlib's non-interactive Agg
# backend, so a figure is not shown by itself: we save it and show the PNG.)

# %%
stats = result.stats
mean, sem = stats.mean("TP0"), stats.sem("TP0")
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(stats.delta_t, mean)
ax.fill_between(stats.delta_t, mean - sem, mean + sem, alpha=0.3)
ax.set_xlabel("t - t_onset (tau_c)")
ax.set_ylabel("mean TP0 (m d / tau_c^2)")
ax.set_title(f"{stats.n_used} slips of {len(result.realizations)} realizations")
fig.tight_layout()
fig.savefig(out / "tp0_before_slips.png", dpi=100)
plt.close(fig)
display(Image(filename=str(out / "tp0_before_slips.png")))

# %% [markdown]
# ## Full size
#
# - `stickslip run paper --realizations 13 -o paper-ensemble` is the reproduction
#   (`--workers N` for N local processes, `--scheduler ADDRESS` for a Dask cluster);
#   `stickslip run paper -o paper-run` is a single realization.
# - `stickslip report RUN.h5` reports on one run file, `stickslip forecast RUN.h5`
#   forecasts its slips.
# - docs/reproduction.md explains the verdict of the full ensemble; docs/report.md every
#   file of the report.
