"""One run of a calibration trial, as a Dask task (stickslip.calibrate.study, confirm)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from stickslip.analysis.runs import relaxation_steps
from stickslip.analysis.slips import SlipDetection, sticking_fraction, wall_slips
from stickslip.analysis.steady import steady_wall
from stickslip.calibrate.objective import run_record
from stickslip.calibrate.spec import counted_time
from stickslip.model.config import Config
from stickslip.model.errors import StickslipError
from stickslip.orchestrate.sweep import exclusive, regime, simulate_point
from stickslip.store import open_run

WALL_SERIES = ("time", "x", "y", "vx", "spring_force")  # what a trial's record reads


def run_trial_seed(cfg: Config, path: str, detection: SlipDetection) -> dict:
    """One run of a calibration trial (a Dask task of stickslip.calibrate.study):
    simulate via simulate_point (resumed from its checkpoint, skipped if complete) and return
    its slip record (calibrate.objective.run_record) with seed, regime, run status,
    relax_steps (those of its relaxation: relax_max_steps if it was cut there;
    analysis.relaxation_steps), relaxed (it was not cut), steady (its counted window:
    analysis.steady.steady_wall) and wall_s (s). A StickslipError or ValueError, e.g. an
    unstable run, is returned as ``error`` (one line) instead of raised."""
    start = time.perf_counter()
    try:
        with exclusive(Path(path)):
            status = simulate_point(cfg, path)
        with open_run(path) as run:  # the wall series read once, the slips detected once
            wall = {k: np.asarray(run.wall[k]) for k in WALL_SERIES}
        events = wall_slips(wall, detection)
        vx = wall["vx"]
        record = run_record(events, counted_time(cfg), sticking_fraction(vx, events, cfg.v_s))
        peaks = events.table["peak_vx"].to_numpy(float)
        relax_steps = relaxation_steps(path)
        record |= {"regime": regime(vx, peaks, detection.v_rough), "run_status": status,
                   "error": "", "relax_steps": relax_steps,
                   "relaxed": relax_steps is not None and relax_steps < cfg.relax_max_steps,
                   "steady": steady_wall(wall["time"], wall["y"],
                                         wall["spring_force"])}  # fmt: skip
    except (StickslipError, ValueError) as exc:
        record = {"error": f"{type(exc).__name__}: {exc}".replace("\n", " ")}
    return record | {"seed": cfg.seed, "run": Path(path).name,
                     "wall_s": time.perf_counter() - start}  # fmt: skip

