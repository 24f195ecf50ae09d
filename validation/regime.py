"""Slip statistics of a cell variant: relax, shear, detect slips as the paper does.

    python validation/regime.py NAME TAU [key=value ...]     e.g.
    python validation/regime.py wall-touching 20000 top_wall_particles=50

Starts from the `paper` preset with the given overrides, relaxes it, shears it for TAU
tau_c recording the wall every 10 steps, and prints one JSON line: slips by the paper's
rule (Sec. 3.1) over the last 80 % of the run, their rate, median peak v_x, mean force
drop, v_f, and how many were large (peak v_x > 1e-2). The wall series is saved as
validation/out/NAME.npy (time, x, y, vx, spring force) for plots.

The pseudo-override prep=frictionless relaxes the bed with mu = mu_wall = 0 first (a
denser bed), then with the friction of the config, before shearing.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from stickslip.analysis.slips import detect_slips
from stickslip.dem.system import System, contact_parameters
from stickslip.model.config import apply_overrides, load_preset

OUT = Path(__file__).parent / "out"


def relax(system: System, ratio: float) -> None:
    while True:
        system.advance(100)
        ek, ep = system.energies()
        if ek < ratio * ep or system.step_count > system.cfg.relax_max_steps:
            return


def shear(system: System, tau: float) -> np.ndarray:
    system.attach_spring()
    system.drive_speed = system.cfg.v_s
    n = int(tau / (10 * system.cfg.dt))
    rows = np.empty((n, 5))
    for k in range(n):
        system.advance(10)
        w = system.wall
        rows[k] = (system.time, w.x, w.y, w.vx, w.spring_force)
    return rows


def statistics(rows: np.ndarray) -> dict:
    keep = rows[len(rows) // 5 :]
    t, x, y, vx, f = keep.T
    events = detect_slips(t, vx, x=x, y=y, spring_force=f)
    table, duration = events.table, t[-1] - t[0]
    big = table[table["peak_vx"] > 1e-2]
    return {"tau": round(duration), "slips": len(table),
            "per_1e4_tau": round(len(table) / duration * 1e4, 1),
            "large_slips": len(big),
            "median_peak_vx": float(np.median(table["peak_vx"])) if len(table) else None,
            "mean_drop": float(table["force_drop"].mean()) if len(table) else None,
            "mean_drop_large": float(big["force_drop"].mean()) if len(big) else None,
            "v_f": float(events.v_fine),
            "y_jump_large": float(big["y_jump"].abs().mean()) if len(big) else None}  # fmt: skip


def prepared(cfg, prep: str) -> System:
    """A relaxed bed: relaxed as configured, or first without friction."""
    if prep == "frictionless":
        system = System.from_config(cfg.replace(mu=0.0, mu_wall=0.0))
        relax(system, cfg.relax_ratio)
        system.cfg = cfg
        system.par[:] = contact_parameters(cfg)
        system.cell = dataclasses.replace(system.cell, mu=cfg.mu, mu_wall=cfg.mu_wall)
    elif prep == "standard":
        system = System.from_config(cfg)
    else:
        raise SystemExit(f"prep={prep!r}: expected 'standard' or 'frictionless'")
    relax(system, cfg.relax_ratio)
    return system


def main() -> None:
    name, tau, args = sys.argv[1], float(sys.argv[2]), sys.argv[3:]
    prep = next((a.split("=", 1)[1] for a in args if a.startswith("prep=")), "standard")
    overrides = [a for a in args if not a.startswith("prep=")]
    cfg = apply_overrides(load_preset("paper"), ["threads=1", *overrides])
    start = time.perf_counter()
    system = prepared(cfg, prep)
    relax_steps = system.step_count
    rows = shear(system, tau)
    OUT.mkdir(exist_ok=True)
    np.save(OUT / f"{name}.npy", rows)
    print(json.dumps({"name": name, "overrides": args, "relax_steps": relax_steps,
                      **statistics(rows), "wall_s": round(time.perf_counter() - start)}),
          flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
