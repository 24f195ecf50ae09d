"""Other engines behind the interface of stickslip.dem.system.System, so that the run
protocol (stickslip.simulate.run) drives them unchanged: `lammps` (LAMMPS through its
Python module).
"""

LAMMPS_ENGINE = "lammps"  # the run file's engine version starts with it: "lammps <version>"


def made_by_lammps(engine_version) -> bool:
    """True if a run file's engine version says LAMMPS computed it (no replay, no resume)."""
    return str(engine_version or "").startswith(LAMMPS_ENGINE)
