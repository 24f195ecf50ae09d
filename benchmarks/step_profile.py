"""What one time step of the engine costs, kernel by kernel (one thread, N = 2500).

    python benchmarks/step_profile.py [--reps 400] [--repeats 5] [--state RUN.h5.ckpt]

On the sheared paper cell of benchmarks/engine.py (or a run checkpoint's cell), times
each kernel that a step of stickslip.dem.step.advance calls, on its own, called `reps`
times in a row (best of `repeats`), and a whole step for comparison; a neighbour-list
rebuild is timed too, with how many steps pass between rebuilds in 20,000 steps of
shear. Prints one JSON line per kernel: microseconds per call and per step, and its
share of the whole step. The kernels run on copies of the state, so the cell is not
advanced by them (see `kernels` for the state they get back before each call).

A kernel called again and again on its own can cost far more, or less, than inside a step
(the sum of the lines exceeds the whole step): use the shares to see where to look, and
benchmarks/engine_ab.py to decide whether a change made the step faster.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from engine import checkpointed_cell, sheared_paper_cell
from stickslip.dem import step
from stickslip.dem.contact import pair_forces


def best_us(call, reps: int, repeats: int) -> float:
    """Best mean time of `call()` over `repeats` blocks of `reps` calls (microseconds)."""
    call()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(reps):
            call()
        best = min(best, (time.perf_counter() - start) / reps)
    return 1e6 * best


def kernels(system):
    """(name, call) of every kernel of a step, on copies of the system's arrays. A kernel
    that updates state (the histories, the Gear arrays) gets the original back before
    every call: called again and again on its own output the state would run away (all
    contacts sliding, say); what restoring costs is a line of its own."""
    written = ("hist", "g", "gw", "gs", "clock", "rows", "fn", "ft", "touch", "forces",
               "work", "acc", "acc_w", "acc_s")  # fmt: skip
    a = system._arrays()._replace(**{name: getattr(system, name).copy() for name in written})
    g0, hist0 = a.g.copy(), a.hist.copy()
    n_sys = a.g.shape[1]
    gear = system.cfg.integrator == "gear"
    pair_args = (a.rows, a.coef, n_sys, a.pi, a.pj, a.hist, a.par, a.work, a.fn, a.ft,
                 a.touch, a.forces, 0, 1)  # fmt: skip
    cp_args = (a.g, a.start, a.tstart, a.tlist, a.forces, a.radius, a.inv_mass,
               a.inv_inertia, a.acc, a.par[step.DT], gear, True, True, a.rows, a.ref_pos,
               a.par[step.LX], 0, 1)  # fmt: skip

    def restore():
        np.copyto(a.hist, hist0)
        np.copyto(a.g, g0)

    return [
        ("pair forces", lambda: (restore(), pair_forces(*pair_args))),
        ("pair forces, then the walls' sums",
         lambda: (restore(), step._pair_and_wall_forces(a, a.hist))),
        ("gather, correct and predict",
         lambda: (restore(), step.correct_and_predict(*cp_args))),
        ("wall correction", lambda: (step.correct(a.gw, a.acc_w, a.par[step.DT], gear),
                                     step.correct(a.gs, a.acc_s, a.par[step.DT], gear))),
        ("state check", lambda: step.check_state(a.g, a.gw, a.limits)),
        ("(restoring the state, in the first three lines)", restore),
    ]


def rebuilds(system, steps: int = 20000) -> int:
    """Neighbour-list rebuilds in `steps` steps of shear (the system is advanced)."""
    count = 0
    rebuild = system.rebuild

    def counted():
        nonlocal count
        count += 1
        rebuild()

    system.rebuild = counted
    system.advance(steps)
    system.rebuild = rebuild
    return count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--state", type=Path, help="time the cell of this run checkpoint")
    args = ap.parse_args()
    if args.reps < 1 or args.repeats < 1:
        ap.error("--reps and --repeats must be >= 1")
    system = checkpointed_cell(args.state) if args.state else sheared_paper_cell(50000)
    system.cfg = system.cfg.replace(threads=1)
    system.advance(100)
    whole = best_us(lambda: system.advance(20), max(1, args.reps // 20), args.repeats) / 20
    n_rebuilds = rebuilds(system)
    rows = [(name, best_us(call, args.reps, args.repeats), 1.0) for name, call in kernels(system)]
    rows.append(("neighbour-list rebuild", best_us(system.rebuild, 20, args.repeats),
                 n_rebuilds / 20000))  # fmt: skip
    for name, us, per_step in rows:
        print(json.dumps({"kernel": name, "us_per_call": round(us, 2), "calls_per_step":
                          per_step, "share": round(us * per_step / whole, 3)}))  # fmt: skip
    print(json.dumps({"kernel": "whole step", "us_per_step": round(whole, 2), "n": system.n_sys,
                      "pairs": int(system.pi.shape[0]),
                      "steps_per_rebuild": round(20000 / max(n_rebuilds, 1))}))  # fmt: skip


if __name__ == "__main__":
    main()
