"""Throughput of the DEM engine on the paper's cell in its sheared state.

    python benchmarks/engine.py [--steps 20000] [--threads 1 2] [--engine lammps]
                                [--state RUN.h5.ckpt] [--repeats 7]

Prints one JSON line per case. The sheared state (relaxed, then sheared for --shear
steps) is cached in benchmarks/.cache/ so repeated runs time the same configuration; the
N = 10000 cell (4 Lx) is four side-by-side copies of the N = 2500 one. With
--engine lammps every case is also timed in LAMMPS (one MPI rank, in this process), with
`pair granular` (our backend's) and with `gran/hooke/history` (the older style the
throughput targets name), started from the same positions, velocities and spins (its
contact histories start at zero; the spring is attached there with zero stretch).
--state times the cell of a run's checkpoint instead (for example one in production),
with that run's config.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numba
import numpy as np

from stickslip.dem.system import System
from stickslip.model.config import Config
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

CACHE = Path(__file__).parent / ".cache"


def sheared_paper_cell(shear_steps: int) -> System:
    """The paper cell relaxed (E_k/E_p < 1e-5) and sheared; cached between runs."""
    cfg = Config(threads=0)
    path = CACHE / f"paper-sheared-{shear_steps}-lx{cfg.box_width:g}-n{cfg.n_particles}.npz"
    system = System.from_config(cfg)
    if path.exists():
        system.restore(dict(np.load(path)))
        return system
    while True:
        system.advance(100)
        ek, ep = system.energies()
        if ek < cfg.relax_ratio * ep:
            break
    system.attach_spring()
    system.drive_speed = cfg.v_s
    system.advance(shear_steps)
    CACHE.mkdir(exist_ok=True)
    np.savez(path, **system.state())
    return system


def checkpointed_cell(path: Path) -> System:
    """The cell of a run checkpoint (RUN.h5.ckpt), with the run's config."""
    import tomllib

    from stickslip.model.config import from_dict
    from stickslip.store.checkpoint import load_checkpoint

    arrays, meta = load_checkpoint(path)
    cfg = from_dict(tomllib.loads(meta["config"]), source=str(path)).replace(threads=0)
    system = System.from_config(cfg)
    system.restore(arrays, source=str(path))
    return system


def tiled(system: System, copies: int) -> System:
    """`copies` side-by-side copies of a cell in a box `copies` times as wide."""
    lx = system.cfg.box_width
    cfg = Config(
        n_particles=system.cfg.n_particles * copies,
        box_width=lx * copies,
        top_wall_particles=system.cfg.top_wall_particles * copies,
    )
    pos, vel, kind = system.positions, system.velocities, system.cell.kind
    top_x = (system.gw[0, 0, 0] + system.top_off) % lx
    pos[kind == TOP, 0] = top_x
    parts = []
    for k in (SYSTEM, BOTTOM, TOP):
        sel = kind == k
        shift = np.repeat(np.arange(copies) * lx, sel.sum())
        p = np.tile(pos[sel], (copies, 1))
        p[:, 0] += shift
        parts.append(
            (
                p,
                np.tile(vel[sel], (copies, 1)),
                np.tile(system.cell.radii[sel], copies),
                np.full(sel.sum() * copies, k),
            )
        )
    if parts[2][0].size:
        order = np.argsort(parts[2][0][:, 0], kind="stable")
        parts[2] = tuple(a[order] for a in parts[2])
    pos, vel, radii, kinds = (np.concatenate(x) for x in zip(*parts, strict=True))
    omega = np.zeros(len(pos))
    omega[: cfg.n_particles] = np.tile(system.omega[: system.n_sys], copies)
    out = System(cfg, pos, radii, kinds, velocities=vel, omega=omega)
    out.attach_spring()
    out.drive_speed = cfg.v_s
    return out


def time_case(name: str, system, steps: int, threads: int, engine: str = "stickslip",
              repeats: int = 1) -> dict:  # fmt: skip
    """Steps per second over `steps` steps, in `repeats` timed blocks (best and median
    block rate besides the overall one: on a noisy machine the best is the cleanest)."""
    if engine == "stickslip":
        system.cfg = system.cfg.replace(threads=threads)
    system.advance(200)  # warm up (compilation, caches)
    block = steps // repeats
    rates, elapsed = [], 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        system.advance(block)
        took = time.perf_counter() - start
        rates.append(block / took)
        elapsed += took
    steps = block * repeats
    n = system.n_sys
    return {
        "case": name,
        "engine": engine,
        "n": n,
        "threads": threads,
        "steps": steps,
        "steps_per_s": round(steps / elapsed, 1),
        "ns_per_particle_step": round(elapsed / steps / n * 1e9, 2),
        "pairs": len(system.pi) if engine == "stickslip" else None,
        "best_block_steps_per_s": round(max(rates), 1),
        "median_block_steps_per_s": round(float(np.median(rates)), 1),
    }


def in_lammps(system: System, hooke_history: bool = False):
    """The same cell and state in LAMMPS, sheared at v_s: with our backend's `pair
    granular`, or (hooke_history) with the older `gran/hooke/history`, the anchor of the
    throughput targets, which has one friction coefficient for every pair (no mu_wall)
    and a mass-weighted dashpot (the Kondic gamma_n): for timing only."""
    from stickslip.backends.lammps import LammpsSystem
    from stickslip.dem.contact import G0
    from stickslip.dem.system import contact_parameters

    cfg, cell = system.cfg, system.cell
    out = LammpsSystem(cfg, system.positions, cell.radii, cell.kind,
                       velocities=system.velocities, omega=system.omega)  # fmt: skip
    if hooke_history:
        g_n = float(contact_parameters(cfg.replace(damping="kondic"))[G0])
        out._command(f"pair_style gran/hooke/history {cfg.k_n!r} {cfg.k_t!r} {g_n!r} "
                     f"{g_n * cfg.gamma_t_over_gamma_n!r} {cfg.mu!r} 1")  # fmt: skip
        out._command("pair_coeff * *")
        out._command("run 0")  # set up the new style
    out.attach_spring()
    out.drive_speed = cfg.v_s
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--shear", type=int, default=50000, help="shearing steps before timing")
    ap.add_argument(
        "--threads", type=int, nargs="+", default=sorted({1, numba.config.NUMBA_NUM_THREADS})
    )
    ap.add_argument("--engine", choices=("stickslip", "lammps"), default="stickslip",
                    help="lammps: time LAMMPS on the same states as well")  # fmt: skip
    ap.add_argument("--state", type=Path, help="time the cell of this run checkpoint")
    ap.add_argument("--repeats", type=int, default=1, help="timed blocks per case")
    args = ap.parse_args()
    paper = checkpointed_cell(args.state) if args.state else sheared_paper_cell(args.shear)
    big = tiled(paper, 4)
    big.advance(2000)  # let the copies' seams settle
    cases = (("paper-sheared", paper), ("n10000-sheared", big))
    if args.engine == "lammps":
        for name, system in cases:
            for style, hooke in (("granular", False), ("gran/hooke/history", True)):
                lammps = in_lammps(system, hooke_history=hooke)
                result = time_case(name, lammps, args.steps, 1, "lammps", args.repeats)
                print(json.dumps(result | {"pair_style": style}), flush=True)
    for threads in args.threads:
        for name, system in cases:
            result = time_case(name, system, args.steps, threads, repeats=args.repeats)
            print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
