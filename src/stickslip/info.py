"""A human-readable summary of a run file (`stickslip info`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stickslip.backends import made_by_lammps
from stickslip.store import open_run


def describe(path) -> str:
    """Config summary, phases, samples, frames with contacts, and size of a run file."""
    path = Path(path)
    with open_run(path) as run:
        cfg, cell = run.config, run.cell
        wall = run.wall
        lines = [
            f"{path}  ({path.stat().st_size / 2**20:.1f} MiB, stickslip "
            f"{_known(run.versions.get('stickslip'))}, created {run.created})",
            f"engine     {_engine(run.versions.get('engine'), cfg.get('source'))}",
            f"cell       N = {cell.n_system} system disks + {len(cell.radii) - cell.n_system} "
            f"wall disks, Lx = {cell.box_width:g} d, mu = {cell.mu:g} / {cell.mu_wall:g} (wall)",
            f"top wall   {_top_wall(cfg)}",
            f"drive      p = {_known(cfg.get('pressure'))}, k_s = {_known(cfg.get('k_s'), '.4g')}, "
            f"v_s = {_known(cfg.get('v_s'))}, dt = {_known(cfg.get('dt'))}, "
            f"integrator {_known(cfg.get('integrator'))}, seed {run.seed}",
            "phases     "
            + (
                ", ".join(f"{p['name']} {p['first_step']}-{p['last_step']}" for p in run.phases)
                or "none finished"
            ),
            f"samples    {run.n_samples} ({_every(cfg.get('sample_every'), 'step')})",
            f"frames     {run.n_frames} with particles and contacts "
            f"({_every(run.frame_every, 'sample')})",
        ]
        if run.n_samples:
            t, vx = wall["time"], wall["vx"]
            lines.append(
                f"time       {t[0]:.1f} .. {t[-1]:.1f} tau_c; wall v_x max "
                f"{np.max(vx):.3g}, mean {np.mean(vx):.3g}; spring force "
                f"{wall['spring_force'][-1]:.4g} at the end"
            )
    return "\n".join(lines)


def _top_wall(cfg: dict) -> str:
    """The top wall's kind, mass (m) and, flexible, its bonds (m / tau_c^2)."""
    mass = cfg.get("top_wall_mass")
    text = f"{cfg.get('top_wall', 'rigid')}, M = " + (
        "its disks' masses" if mass == 0 else _known(mass, "g"))
    if cfg.get("top_wall") == "flexible":
        text += f", bonds k_c = {_known(cfg.get('wall_coupling'), 'g')} between neighbours"
    return text


def _known(value, spec: str = "") -> str:
    """A config value as text, or 'unknown' for a value the run does not record."""
    return "unknown" if value is None else format(value, spec)


def _engine(version, source=None) -> str:
    """Who computed the run: LAMMPS (version), or this package's engine (build hash)."""
    if source is not None:
        return f"imported from {source} (frames stored, no replay)"
    if version is None:
        return "unknown"
    if made_by_lammps(version):
        return f"{version} (stickslip simulate --engine lammps; frames stored, no replay)"
    return f"stickslip.dem build {version}"


def _every(k, unit: str) -> str:
    """'every step', 'every 10 steps', 'every unknown number of steps'."""
    if k is None:
        return f"every unknown number of {unit}s"
    return f"every {unit}" if k == 1 else f"every {k} {unit}s"
