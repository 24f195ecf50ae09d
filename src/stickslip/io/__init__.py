"""Import and export of other simulators' formats (LAMMPS text dumps, GSD).

Only the standard library, numpy and h5py are needed for LAMMPS dumps; GSD export needs
the optional ``gsd`` package (``pip install "stickslip[gsd]"``), imported when called.
"""

from stickslip.io.gsd import export_gsd
from stickslip.io.lammps import (
    LammpsFormatError,
    LammpsImportWarning,
    export_lammps,
    import_lammps,
)

__all__ = [
    "LammpsFormatError",
    "LammpsImportWarning",
    "export_gsd",
    "export_lammps",
    "import_lammps",
]
