"""The same sheared cell in LAMMPS (GRANULAR and RIGID packages, through its Python module).

    system = LammpsSystem.from_config(cfg)     # the cell of stickslip.dem.packing
    system.advance(1000); system.wall; system.frame(); system.energies()

`LammpsSystem` offers what stickslip.simulate.run.Simulation needs of stickslip.dem.system.System,
so the run protocol drives either engine. `pair_commands` and `LammpsSystem._box`,
`_atoms` and `_drive` hold the whole LAMMPS input; docs/lammps.md maps every parameter
and lists what differs from our engine (velocity Verlet, the top wall's effective mass,
torque lever arms, the history at the Coulomb limit).

The contact forces of a frame are those of the last step of the last `advance`: a
`fix external` callback evaluates compute pair/local right after that step's force
computation, with the velocities (owned and ghost atoms) and histories the step used.

MPI: under `mpirun -np K python ...` every rank runs the same Python. `advance`, `wall`,
`energies`, `step_count` and `time` give the same on every rank; `frame` gathers every
atom and contact to rank 0 and returns None on the other ranks (`is_root` is False there).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from functools import cache

import numpy as np

from stickslip.backends import LAMMPS_ENGINE
from stickslip.dem.contact import G0
from stickslip.dem.damping import clipped_damping_ratio
from stickslip.dem.system import contact_parameters, fresh_cell
from stickslip.model.config import Config, wall_load
from stickslip.model.errors import InstabilityError, StickslipError
from stickslip.model.frame import TOP, Cell, Contacts, Frame, Wall

MPI_LIBRARY = "libmpi.so.12"  # what the PyPI lammps wheel links (MPICH ABI, `pip install mpich`)
INSTALL_HINT = "pip install 'stickslip[lammps]'"
# a local row of the contact computes: atom ids, force on id1 (normal, tangential), distance
ROW = np.dtype([("id1", "<i8"), ("id2", "<i8"), ("fn", "<f8", 2), ("ft", "<f8", 2), ("r", "<f8")])
# columns of the global array of fix rigid (one row, the top wall)
XCM, YCM, VXCM, VYCM, FXCM, FYCM, IMAGE_X = 0, 1, 3, 4, 6, 7, 12


@cache
def load_lammps():
    """(lammps module, MPI library): the MPI library is loaded first, globally, so that
    `import lammps` finds it. A StickslipError names the extra to install if either is
    missing."""
    mpi = None
    for path in (os.path.join(sys.prefix, "lib", MPI_LIBRARY), MPI_LIBRARY):
        try:
            mpi = ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            break
        except OSError:
            continue
    try:
        import lammps
    except (ImportError, OSError):
        raise StickslipError(f"--engine lammps needs LAMMPS: {INSTALL_HINT}") from None
    if mpi is None:
        raise StickslipError(f"--engine lammps cannot load {MPI_LIBRARY}: {INSTALL_HINT}")
    return lammps, mpi


def available() -> bool:
    """True if the LAMMPS Python module and its MPI library load."""
    try:
        load_lammps()
    except StickslipError:
        return False
    return True


class World:
    """The ranks of MPI_COMM_WORLD (the communicator of a LAMMPS opened without one),
    through the MPI library LAMMPS links; its handles are the fixed ones of the MPICH ABI."""

    COMM_WORLD, BYTE, INT, DOUBLE, SUM = 0x44000000, 0x4C00010D, 0x4C000405, 0x4C00080B, 0x58000003

    def __init__(self, mpi: ctypes.CDLL, rank: int, size: int):
        self.mpi, self.rank, self.size = mpi, rank, size

    def sum(self, values) -> np.ndarray:
        """Element-wise sum over the ranks of a float64 vector, on every rank."""
        values = np.ascontiguousarray(values, np.float64)
        if self.size == 1:
            return values
        out = np.empty_like(values)
        self._call("MPI_Allreduce", _ptr(values), _ptr(out), len(values), self.DOUBLE, self.SUM)
        return out

    def gather(self, rows: np.ndarray) -> np.ndarray | None:
        """The rows (a structured array) of every rank, in rank order, on rank 0; None on
        the others."""
        rows = np.ascontiguousarray(rows)
        if self.size == 1:
            return rows
        nbytes = np.array([rows.nbytes], np.int32)
        counts = np.zeros(self.size, np.int32)
        self._call("MPI_Gather", _ptr(nbytes), 1, self.INT, _ptr(counts), 1, self.INT, 0)
        displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
        out = np.empty(int(counts.sum()) // rows.dtype.itemsize, rows.dtype)
        self._call("MPI_Gatherv", _ptr(rows), rows.nbytes, self.BYTE, _ptr(out),
                   _ptr(counts), _ptr(displs), self.BYTE, 0)  # fmt: skip
        return out if self.rank == 0 else None

    def _call(self, name: str, *args) -> None:
        args = [ctypes.c_int(a) if isinstance(a, int) else a for a in (*args, self.COMM_WORLD)]
        if getattr(self.mpi, name)(*args) != 0:
            raise StickslipError(f"{name} failed")


def _ptr(array: np.ndarray) -> ctypes.c_void_p:
    return array.ctypes.data_as(ctypes.c_void_p)


def pair_commands(cfg: Config) -> list[str]:
    """pair_style and pair_coeff commands of our contact law (stickslip.dem.contact):
    hooke k_n with a mass-weighted dashpot or the restitution one (LAMMPS's
    coeff_restitution is 2 zeta sqrt(m_eff k_n) with zeta of the unclipped dashpot, so
    `clipped` passes the unclipped e of the same zeta), the Cundall-Strack spring k_t with
    damping gamma_t / gamma_n, mu between system disks, mu_wall against wall disks, the
    total normal force clipped at zero."""
    if cfg.damping in ("exact", "clipped"):
        normal = f"hooke {cfg.k_n!r} {_lammps_restitution(cfg)!r} damping coeff_restitution"
    else:  # kondic: gamma_n = -2 ln(e) / tau_c; none: 0
        normal = f"hooke {cfg.k_n!r} {float(contact_parameters(cfg)[G0])!r} damping mass_velocity"

    def model(mu: float) -> str:
        tangential = f"tangential linear_history {cfg.k_t!r} {cfg.gamma_t_over_gamma_n!r} {mu!r}"
        return f"{normal} {tangential} limit_damping"

    return ["pair_style granular", f"pair_coeff * * {model(cfg.mu_wall)}",
            f"pair_coeff 1 1 {model(cfg.mu)}"]  # fmt: skip


def _lammps_restitution(cfg: Config) -> float:
    """The e of LAMMPS's coeff_restitution that gives our dashpot for cfg.damping."""
    if cfg.damping == "exact":
        return cfg.restitution
    zeta = clipped_damping_ratio(cfg.restitution)
    if zeta >= 1.0:
        raise StickslipError(f"damping = 'clipped' with restitution = {cfg.restitution} is "
                             "overdamped, which LAMMPS's coeff_restitution cannot express; "
                             "use damping = 'kondic' or 'exact' with --engine lammps")  # fmt: skip
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


def _unsupported(key: str, value) -> StickslipError:
    """The error for a config choice this backend cannot run."""
    return StickslipError(f"{key} = {value!r} is not supported by --engine lammps; "
                          "use the stickslip engine")  # fmt: skip


class LammpsSystem:
    """The cell of stickslip.dem.system.System (same arguments) simulated by LAMMPS.

    Atom ids are particle indices + 1, atom types kind + 1 (1 system, 2 bottom, 3 top).
    The top-wall disks share one y and move as one rigid body of mass cfg.top_wall_mass
    (0: the sum of their masses).
    """

    def __init__(
        self, cfg: Config, positions, radii, kind, velocities=None, omega=None, masses=None
    ):
        kind = np.asarray(kind, np.int8)
        if np.any(np.diff(kind) < 0) or not np.any(kind == TOP):
            raise ValueError("particles must be ordered system, bottom, top, with a top wall")
        if cfg.wall_rotation != "locked":
            raise StickslipError(f"wall_rotation = {cfg.wall_rotation!r} is not supported "
                                 "by --engine lammps (its wall disks never spin)")  # fmt: skip
        for key, unsupported in (("relax_wall_speed", cfg.relax_wall_speed != 0),
                                 ("preparation", cfg.preparation == "frictionless"),
                                 ("top_wall", cfg.top_wall == "flexible")):
            if unsupported:  # refused before a run file exists
                raise _unsupported(key, getattr(cfg, key))
        self.cfg = cfg
        radii = np.asarray(radii, float)
        masses = (2 * radii) ** 2 if masses is None else np.asarray(masses, float)
        self.cell = Cell(radii, masses, kind, cfg.box_width, cfg.mu, cfg.mu_wall, cfg.k_n)
        self.n_sys = self.cell.n_system
        positions = np.asarray(positions, float)
        top = np.flatnonzero(kind == TOP)
        self._top_offset = float(np.mean(positions[top, 0] - positions[top[0], 0]))
        self._wall_mass = cfg.top_wall_mass or float(masses[top].sum())
        self._open()
        self._box(positions)
        n = len(kind)
        self._atoms(
            positions,
            np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float),
            np.zeros(n) if omega is None else np.asarray(omega, float),
        )
        self._drive(len(top))
        self._set_anchor(float(positions[top[0], 0]), 0.0)
        self._command("run 0 post no")

    @classmethod
    def config_for(cls, cfg: Config) -> Config:
        """cfg with every sample a frame (LAMMPS writes no snapshot to replay the others
        from) and velocity Verlet (its integrator; no Gear predictor-corrector)."""
        return cfg.replace(frame_every=1, integrator="verlet")

    @classmethod
    def from_config(cls, cfg: Config) -> LammpsSystem:
        """A fresh cell, the same as System.from_config(cfg) builds (stickslip.dem.packing)."""
        return cls(cfg, *fresh_cell(cfg))

    # ---- construction -------------------------------------------------------------------
    def _open(self) -> None:
        lammps, mpi = load_lammps()
        self._lammps, self._local = lammps, lammps.LMP_STYLE_LOCAL
        self._lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        rank, size = (self._lmp.extract_setting(k) for k in ("world_rank", "world_size"))
        self.world = World(mpi, rank, size)
        self.version = f"{LAMMPS_ENGINE} {self._lmp.version()}"

    def _box(self, positions) -> None:
        """2D, periodic in x, shrink-wrapped in y; the contact law; neighbour lists
        without wall-wall pairs."""
        cfg = self.cfg
        ylo, yhi = float(positions[:, 1].min()) - 2.0, float(positions[:, 1].max()) + 2.0
        self._commands(
            "units lj", "dimension 2", "atom_style sphere", "atom_modify map array",
            "boundary p m p", "comm_modify vel yes",
            f"region box block 0 {cfg.box_width!r} {ylo!r} {yhi!r} -0.5 0.5",
            "create_box 3 box", f"timestep {cfg.dt!r}", f"neighbor {cfg.skin!r} bin",
            "neigh_modify delay 0 every 1 check yes exclude type 2 2 exclude type 3 3 "
            "exclude type 2 3", *pair_commands(cfg),
        )  # fmt: skip

    def _atoms(self, positions, velocities, omega) -> None:
        """Atom i + 1 of type kind + 1 for particle i; top-wall atoms share the wall mass."""
        cell, n = self.cell, len(self.cell.kind)
        xyz = np.zeros((n, 3))
        xyz[:, :2] = positions
        xyz[:, 0] %= self.cfg.box_width
        ids = list(range(1, n + 1))
        self._lmp.create_atoms(n, ids, [int(k) + 1 for k in cell.kind], xyz.ravel().tolist())
        masses = cell.masses.copy()
        top = cell.kind == TOP
        masses[top] = self._wall_mass / top.sum()  # fix rigid's body mass is their sum
        self._scatter("radius", cell.radii)
        self._scatter("rmass", masses)
        self._scatter("v", np.column_stack([velocities, np.zeros(n)]))
        self._scatter("omega", np.column_stack([np.zeros((n, 2)), omega]))

    def _drive(self, n_top: int) -> None:
        """Walls, integrators, the spring and the pressure, and the computes read back."""
        cfg = self.cfg
        per_atom = cfg.k_s / n_top
        self._commands(
            "group sys type 1", "group bottom type 2", "group top type 3",
            "variable a0 internal 0.0", "variable vs internal 0.0", "variable s0 internal 0",
            f"variable anchor equal v_a0+v_vs*(step-v_s0)*{cfg.dt!r}",
            f"variable fx equal {per_atom!r}*(v_anchor-(xcm(top,x)-{self._top_offset!r}))",
            "fix frozen bottom freeze", "fix disks sys nve/sphere disc",
            f"fix drive top addforce v_fx {-wall_load(cfg) / n_top!r} 0.0",
            "fix wall top rigid single force * on on off torque * off off off",
            "fix plane all enforce2d", "compute ke sys ke",
            "compute ids all property/local patom1 patom2 cutoff radius",
            "compute pairs all pair/local fx fy p1 p2 dist cutoff radius",
            "group nobody empty", "fix capture nobody external pf/callback 1 1",
        )  # fmt: skip
        # fix capture calls back after the force computation of every step (it applies no
        # force: its group is empty); at the last step of an advance it evaluates the
        # contact computes, with the velocities and histories the step used
        self._capture_step = 0
        self._callback = self._lmp.FIX_EXTERNAL_CALLBACK_FUNC(self._on_forces)
        self._lmp.lib.lammps_set_fix_external_callback(self._lmp.lmp, b"capture",
                                                       self._callback, None)  # fmt: skip

    def _on_forces(self, caller, step, *args) -> None:
        if step == self._capture_step:
            for compute in ("ids", "pairs"):
                self._lmp.extract_compute(compute, self._local, self._lammps.LMP_SIZE_ROWS)

    def _scatter(self, name: str, values: np.ndarray) -> None:
        flat = np.ascontiguousarray(values, np.float64).ravel()
        count = flat.size // len(self.cell.kind)
        self._lmp.scatter_atoms(name, 1, count, (ctypes.c_double * flat.size)(*flat))

    def _commands(self, *lines: str) -> None:
        for line in lines:
            self._command(line)

    def _command(self, line: str, error=StickslipError) -> None:
        try:
            self._lmp.command(line)
        except Exception as exc:  # the lammps module raises plain Exception
            message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise error(f"LAMMPS: {message} (in '{line}')") from None

    # ---- stepping and driving -----------------------------------------------------------
    def advance(self, n_steps: int) -> None:
        """Integrate n_steps time steps (velocity Verlet), continuing the previous run."""
        if n_steps > 0:
            self._capture_step = self.step_count + int(n_steps)
            self._command(f"run {int(n_steps)} pre no post no", InstabilityError)

    @property
    def drive_speed(self) -> float:
        """Speed of the spring's end (units d / tau_c); 0 holds the anchor still."""
        return self._vs

    @drive_speed.setter
    def drive_speed(self, v: float) -> None:
        self._set_anchor(self._anchor(), float(v))

    def attach_spring(self) -> None:
        """Put the spring's end at the wall's x (zero stretch)."""
        self._set_anchor(self.wall.x, self._vs)

    @property
    def wall_drag(self) -> float:
        """No drag on the top wall here (relax_wall_speed is not supported)."""
        return 0.0

    @wall_drag.setter
    def wall_drag(self, c: float) -> None:
        if c:
            raise _unsupported("wall_drag", c)  # relax_wall_speed: refused in __init__

    def set_friction(self, on: bool) -> None:
        """Friction as configured; a frictionless preparation is not supported here."""
        if not on:
            raise _unsupported("preparation", "frictionless")

    def _anchor(self) -> float:
        return self._a0 + self._vs * (self.step_count - self._s0) * self.cfg.dt

    def _set_anchor(self, a0: float, vs: float) -> None:
        """The spring's end moves from a0 at the current step with speed vs."""
        self._a0, self._vs, self._s0 = a0, vs, self.step_count
        for name, value in (("a0", a0), ("vs", vs), ("s0", self._s0)):
            self._lmp.set_internal_variable(name, float(value))

    # ---- reading ------------------------------------------------------------------------
    can_checkpoint = False  # no restart state: a LAMMPS run neither resumes nor replays
    records_in_place = False

    @property
    def is_root(self) -> bool:
        return self.world.rank == 0

    def any_rank(self, flag: bool) -> bool:
        """`flag` or'ed over the MPI ranks (every rank must call it)."""
        return bool(self.world.sum([float(flag)])[0]) if self.world.size > 1 else flag

    @property
    def step_count(self) -> int:
        return int(self._lmp.extract_global("ntimestep"))

    @property
    def time(self) -> float:
        return self.step_count * self.cfg.dt

    @property
    def wall(self) -> Wall:
        """The top wall (x of its first disk, unwrapped), from fix rigid's body state."""
        lmp, style = self._lammps, self._lammps.LMP_STYLE_GLOBAL
        body = [self._lmp.extract_fix("wall", style, lmp.LMP_TYPE_ARRAY, 0, c) for c in range(15)]
        x = body[XCM] + body[IMAGE_X] * self.cfg.box_width - self._top_offset
        anchor = self._anchor()
        m = self._wall_mass
        return Wall(x, body[YCM], body[VXCM], body[VYCM], body[FXCM] / m, body[FYCM] / m,
                    self.cfg.k_s * (anchor - x), anchor)  # fmt: skip

    def energies(self) -> tuple[float, float]:
        """(E_k, E_p) as System.energies: translational kinetic energy of the system disks
        and k_n delta^2/2 over system-system contacts; the same on every rank."""
        lmp = self._lammps
        ek = self._lmp.extract_compute("ke", lmp.LMP_STYLE_GLOBAL, lmp.LMP_TYPE_SCALAR)
        rows = self._local_rows()
        rows = rows[(rows["id1"] <= self.n_sys) & (rows["id2"] <= self.n_sys)]
        radii = self.cell.radii
        delta = radii[rows["id1"] - 1] + radii[rows["id2"] - 1] - rows["r"]
        ep = 0.5 * self.cfg.k_n * np.sum(np.square(delta[delta > 0]))
        return float(ek), float(self.world.sum([ep])[0])

    def frame(self) -> Frame | None:
        """The current sample on rank 0 (None on the others): kinematics after the last
        step; contact forces as LAMMPS applied them in that step (captured after its force
        computation, see the module docstring)."""
        positions, velocities, omega = self._kinematics()
        rows = self.world.gather(self._local_rows())
        if rows is None:
            return None
        contacts = self._contacts(rows, positions)
        return Frame(self.step_count, self.time, positions, velocities, omega, contacts, self.wall)

    def contacts(self) -> Contacts | None:
        """Touching pairs and their forces (rank 0; None on the others)."""
        frame = self.frame()
        return None if frame is None else frame.contacts

    @property
    def system_forces(self) -> np.ndarray:
        """(n_system, 2) force LAMMPS applied to each system disk in the last step (the
        contacts' sum, as it integrated them), by particle index; on every rank."""
        return self._gather("f", 3)[: self.n_sys, :2].copy()

    def _gather(self, name: str, count: int) -> np.ndarray:
        data = self._lmp.gather_atoms(name, 1, count)
        return np.ctypeslib.as_array(data).reshape(-1, count)

    def _kinematics(self):
        """Positions (x wrapped into [0, Lx)), velocities, angular velocities, by atom id."""
        lx = self.cfg.box_width
        positions = self._gather("x", 3)[:, :2].copy()
        x = positions[:, 0] - lx * np.floor(positions[:, 0] / lx)
        positions[:, 0] = np.where(x >= lx, 0.0, x)
        return positions, self._gather("v", 3)[:, :2].copy(), self._gather("omega", 3)[:, 2].copy()

    def _local_rows(self) -> np.ndarray:
        """This rank's rows of the contact computes (pairs closer than R_i + R_j)."""
        lmp = self._lammps
        local = (self._local, lmp.LMP_TYPE_ARRAY)
        n = self._lmp.extract_compute("pairs", self._local, lmp.LMP_SIZE_ROWS)
        rows = np.zeros(n, ROW)
        if n:
            ids = np.asarray(self._lmp.numpy.extract_compute("ids", *local)).reshape(n, 2)
            cols = np.asarray(self._lmp.numpy.extract_compute("pairs", *local)).reshape(n, 5)
            rows["id1"], rows["id2"] = ids[:, 0], ids[:, 1]
            rows["fn"], rows["ft"], rows["r"] = cols[:, 0:2], cols[:, 2:4], cols[:, 4]
        return rows

    def _contacts(self, rows: np.ndarray, positions: np.ndarray) -> Contacts:
        """Rows keyed by atom ids as stickslip.model.frame contacts: i < j, sorted by (i, j),
        touching pairs only, fn and ft the force on i along n (from j to i) and t."""
        a, b = rows["id1"] - 1, rows["id2"] - 1
        return Contacts.from_pair_forces(self.cell, positions, a, b, rows["fn"] + rows["ft"])

    def close(self) -> None:
        """Free the LAMMPS instance (MPI stays up for further instances)."""
        self._lmp.close()
