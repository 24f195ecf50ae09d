"""Other engines behind the interface of stickslip.dem.system.System, so that the run
protocol (stickslip.run) drives them unchanged: `lammps` (LAMMPS through its Python module).
"""
