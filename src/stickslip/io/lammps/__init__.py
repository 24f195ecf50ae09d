"""LAMMPS text dumps to and from the stickslip run file (mapping: docs/interop.md).

Two dumps describe a trajectory, with the same timesteps:

- atoms: ``dump custom`` with (by default) the columns ``id type x y vx vy omegaz radius``
  and optionally ``mass`` (else m = (2 r)^2: area-proportional, small disk d = 1 has m = 1);
- contacts: ``dump local`` with, per pair, both atom ids and the force on the FIRST atom
  split into a normal part (``compute pair/local fx fy``) and a tangential part (the
  p-columns of the granular pair styles), by default ``c_ids[1] c_ids[2] c_pl[1] c_pl[2]
  c_pl[3] c_pl[4]``.

Atom types in ``wall_types = (bottom, top)`` are the wall rows, every other type is a
system particle. Particles are stored system, bottom, top, each by increasing id.
Contacts are keyed by atom ids (LAMMPS reorders local rows between steps), so the row
order is irrelevant; fn and ft are recomputed in stickslip's convention (i < j, n from j
to i, force on i = fn n + ft t, t = (-n_y, n_x)).

dump.py reads the dumps, importer.py writes a run file from them, exporter.py writes them
from a run file.
"""

from stickslip.io.lammps.dump import (
    ATOM_COLUMNS,
    CONTACT_COLUMNS,
    DumpBlock,
    LammpsFormatError,
    LammpsImportWarning,
    read_dump,
)
from stickslip.io.lammps.exporter import export_lammps
from stickslip.io.lammps.importer import (
    IMPORT_ENGINE,
    WallTable,
    import_lammps,
    import_record,
    read_wall_table,
)

__all__ = ["ATOM_COLUMNS", "CONTACT_COLUMNS", "IMPORT_ENGINE", "DumpBlock", "LammpsFormatError",
           "LammpsImportWarning", "WallTable", "export_lammps", "import_lammps",
           "import_record", "read_dump", "read_wall_table"]  # fmt: skip
