"""Which of a run's slips the spring stopped and which the material: the spring-block estimate.

    python validation/spring_block.py RUN.h5 [RUN.h5 ...] [--rows N] [--v-rough V]

For each run: its slips (stickslip.analysis.slips.wall_slips on the stored wall series, the
paper's detection; --v-rough sets v*_f), each against the slip of a rigid wall of the
run's top-wall mass on its spring k_s pulled at v_s (stickslip.analysis.spring_block; docs/
calibration.md, "The spring-block estimate"): the spring-block's half period, the
fraction of material-arrested slips (travel below ARREST_CUT of the spring's unloading
distance 2 v_p sqrt(M / k_s)), the medians of measured over predicted duration and peak
of the spring-arrested ones, and a table of the first N slips. It reads the whole wall
series (a few tens of bytes a sample).
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

import pandas as pd

from stickslip.analysis.slips import SlipDetection, wall_slips
from stickslip.analysis.spring_block import ARREST_CUT, arrest_summary, classify_slips
from stickslip.model.config import from_dict
from stickslip.model.frame import TOP
from stickslip.store.reader import open_run

SHOWN = ("onset_time", "duration", "duration_pred", "peak_vx", "peak_pred", "force_drop",
         "x_advance", "unloading", "unloading_ratio", "arrest")  # fmt: skip


def wall_mass(cfg, cell) -> float:
    """The top wall's mass (m) as the engine takes it: top_wall_mass, or (0) the sum of
    its disks' masses."""
    return cfg.top_wall_mass or float(cell.masses[cell.kind == TOP].sum())


def run_slips(path: Path, params: SlipDetection) -> tuple[dict, pd.DataFrame]:
    """(the run's wall and spring, its classified slips joined to their onset times)."""
    with open_run(path) as run:
        cfg = from_dict(tomllib.loads(run.config_toml), source=str(path))
        mass = wall_mass(cfg, run.cell)
        events = wall_slips(run.wall, params)
    table = classify_slips(events.table, cfg.k_s, mass, v_s=cfg.v_s)
    table.insert(0, "onset_time", events.table["onset_time"])
    drive = {"M": mass, "k_s": cfg.k_s, "v_s": cfg.v_s,
             "half_period": math.pi * math.sqrt(mass / cfg.k_s)}  # fmt: skip
    return drive, table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--rows", type=int, default=10, help="slips shown per run (default 10)")
    ap.add_argument("--v-rough", type=float, default=SlipDetection().v_rough,
                    help="the detection's v*_f (d / tau_c)")  # fmt: skip
    args = ap.parse_args()
    params = SlipDetection(v_rough=args.v_rough)
    for path in args.runs:
        drive, table = run_slips(path, params)
        s = arrest_summary(table)
        print(f"{path}: M = {drive['M']:.4g} m, k_s = {drive['k_s']:.4g}, v_s = "
              f"{drive['v_s']:.3g}; spring-block half period pi sqrt(M / k_s) = "
              f"{drive['half_period']:.4g} tau_c")  # fmt: skip
        print(
            f"  {s['slips']} slips ended: {s['material']} material-arrested "
            f"(x_advance < {ARREST_CUT:g} x 2 v_p sqrt(M / k_s)), fraction "
            f"{s['material_fraction']:.3g}; spring-arrested, median measured / predicted: "
            f"duration {s['spring_duration_ratio']:.3g}, peak {s['spring_peak_ratio']:.3g}"
        )
        if len(table):
            shown = table.loc[:, list(SHOWN)].head(args.rows)
            print(shown.to_string(float_format="{:.3g}".format))


if __name__ == "__main__":
    main()
