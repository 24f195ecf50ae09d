"""The simulated cell as a Python object: build it, advance it, read it (orchestration only).

system = System.from_config(cfg)
system.advance(1000)                 # compiled loop; nothing is copied while stepping
system.positions, system.wall, system.contacts()
"""

from __future__ import annotations

import math

import numpy as np

from stickslip.dem import engine_fingerprint, neighbors, record, step
from stickslip.dem.contact import (
    MASS,
    MU,
    MU_WALL,
    N_COEFFICIENTS,
    N_FORCE_COLUMNS,
    N_PARAMS,
    N_WORK,
    OMEGA,
    RADIUS,
    VX,
    VY,
    X,
    Y,
    pair_coefficients,
)
from stickslip.dem.damping import gamma_coefficients
from stickslip.dem.packing import build_cell
from stickslip.dem.space import min_image_array
from stickslip.dem.threads import set_threads
from stickslip.model.config import Config, collision_time, wall_load
from stickslip.model.errors import InstabilityError, StickslipError
from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall

# arrays that make a complete restart state; fn, ft, touch and pos (the last force
# evaluation) make frame() after a restore equal to frame() before the checkpoint
STATE_ARRAYS = (
    "g",
    "gw",
    "gs",
    "pi",
    "pj",
    "hist",
    "ref_pos",
    "ref_wall",
    "clock",
    "step",
    "drive",
    "fn",
    "ft",
    "touch",
    "pos",
)


def contact_parameters(cfg: Config) -> np.ndarray:
    """The kernel parameter vector (see dem.contact) for a config."""
    g0, g1 = gamma_coefficients(cfg.damping, cfg.restitution, collision_time(cfg))
    par = np.array(
        [
            cfg.k_n,
            cfg.k_t,
            g0,
            g1,
            cfg.gamma_t_over_gamma_n,
            cfg.mu,
            cfg.mu_wall,
            cfg.dt,
            cfg.box_width,
            float(cfg.coulomb_rescale == "spring_dashpot"),
        ]
    )
    assert par.shape == (N_PARAMS,)
    return par


class System:
    """A cell of system disks between an optional fixed bottom row and a top row, rigid
    or flexible (cfg.top_wall: a body a disk, bonded to its neighbours).

    positions (n, 2), radii (n,), kind (n,) ordered SYSTEM, BOTTOM, TOP; the top-wall disks
    share one y (a flexible wall starts at rest in that shape). masses default to (2R)^2
    (mass proportional to area, small disk = 1).
    Implements stickslip.model.engine.Engine: one process, bitwise checkpoints, compiled
    recording straight into the writer's buffers.
    """

    is_root = True
    can_checkpoint = True
    records_in_place = True

    @property
    def version(self) -> str:
        return engine_fingerprint()

    @staticmethod
    def any_rank(flag: bool) -> bool:
        return flag

    def __init__(
        self, cfg: Config, positions, radii, kind, velocities=None, omega=None, masses=None
    ):
        kind = np.asarray(kind, np.int8)
        order = np.diff(kind)
        if np.any(order < 0):
            raise ValueError("particles must be ordered system, bottom, top")
        self.cfg = cfg
        self.n_sys = int(np.count_nonzero(kind == SYSTEM))
        self.first_top = int(np.searchsorted(kind, TOP))
        n = len(kind)
        radii = np.asarray(radii, float)
        masses = (2 * radii) ** 2 if masses is None else np.asarray(masses, float)
        self.cell = Cell(radii, masses, kind, cfg.box_width, cfg.mu, cfg.mu_wall, cfg.k_n)
        positions = np.asarray(positions, float)
        velocities = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, float)
        omega = np.zeros(n) if omega is None else np.asarray(omega, float)
        self._init_integrator(positions, velocities, omega)
        self.pi, self.pj, self.hist = np.empty(0, np.int32), np.empty(0, np.int32), np.empty(0)
        self.acc = np.zeros((self.n_sys, 3))
        self.acc_w = np.zeros((self.gw.shape[1], 2))
        self.rebuild()
        self.set_accelerations()

    @classmethod
    def from_config(cls, cfg: Config) -> System:
        """A fresh cell: random bidisperse placement from cfg.seed (see dem.packing)."""
        return cls(cfg, *fresh_cell(cfg))

    @classmethod
    def config_for(cls, cfg: Config) -> Config:
        """cfg itself: this engine runs every config as it is."""
        return cfg

    # ---- construction -------------------------------------------------------------------
    def _init_integrator(self, positions, velocities, omega):
        cfg, ns, ft = self.cfg, self.n_sys, self.first_top
        dt = cfg.dt
        self.g = np.zeros((5, ns, 3))
        self.g[0, :, :2] = positions[:ns]
        self.g[0, :, 0] %= cfg.box_width
        self.g[1, :, :2] = dt * velocities[:ns]
        self.g[1, :, 2] = dt * omega[:ns]
        n_top = len(self.cell.kind) - ft
        bodies = (n_top if cfg.top_wall == "flexible" else 1) if n_top else 0
        self.gw = np.zeros((5, bodies, 2))
        self.top_off = positions[ft:, 0] - (positions[ft, 0] if n_top else 0.0)
        if n_top:
            if np.ptp(positions[ft:, 1]) > 0:
                raise ValueError("top-wall particles must share one y")
            self.gw[0, :] = positions[ft]
            self.gw[1, :] = dt * velocities[ft : ft + bodies]
        m = self.cell.masses[:ns]
        r = self.cell.radii[:ns]
        self.inv_mass = 1.0 / m
        self.inv_inertia = 1.0 / (0.5 * m * r**2)
        n_spin = len(positions) - ns if cfg.wall_rotation == "free" else 0
        self.gs = np.zeros((5, n_spin, 1))
        self.gs[1, :, 0] = dt * omega[ns : ns + n_spin]
        self.acc_s = np.zeros((n_spin, 1))
        wall_m, wall_r = self.cell.masses[ns : ns + n_spin], self.cell.radii[ns : ns + n_spin]
        self.inv_inertia_wall = 1.0 / (0.5 * wall_m * wall_r**2)
        wall_mass = cfg.top_wall_mass or float(self.cell.masses[ft:].sum())
        self.par = contact_parameters(cfg)
        self.drive = np.array([wall_load(cfg), cfg.k_s, 0.0, wall_mass or 1.0])
        self.drag = np.zeros(1)
        self.coupling = np.array([cfg.wall_coupling])
        self.clock = np.array([0.0, self.gw[0, 0, 0] if n_top else 0.0])
        self.step = np.zeros(1, np.int64)
        has_bottom = bool(np.any(self.cell.kind == BOTTOM))
        y_low = positions[:, 1].min() - 2.0 * r.max() - 1.0 if has_bottom else -np.inf
        self.limits = np.array([cfg.max_overlap, cfg.skin, y_low, 2.0])
        # one row of (x, y, vx, vy, w, R, m, -) per particle (columns X ... MASS of
        # dem.contact): a pair's data for j sits in one cache line; pos, vel, omg, radius
        # and mass are views of it
        self.rows = rows = np.zeros((len(positions), 8))
        self.pos, self.vel = rows[:, X : Y + 1], rows[:, VX : VY + 1]
        self.omg, self.radius, self.mass = rows[:, OMEGA], rows[:, RADIUS], rows[:, MASS]
        self.radius[:] = self.cell.radii
        self.mass[:] = self.cell.masses
        self.pos[:], self.vel[:], self.omg[:] = positions, velocities, omega
        self._sync()

    # ---- stepping -----------------------------------------------------------------------
    def rebuild(self):
        """New pair list at the current positions, carrying every tangential history."""
        cfg = self.cfg
        bad, status = step.check_state(self.g, self.gw, self.limits)
        if status != step.OK:  # a NaN or a far-away particle would break the cell grid
            raise InstabilityError(self._blowup_message(status, bad))
        pi, pj, self.start, overflow = neighbors.build_pairs(
            self.pos, self.cell.radii, self.n_sys, cfg.box_width, cfg.skin
        )
        if overflow:
            raise InstabilityError(
                f"step {self.step_count}: {overflow} particles have too "
                "many neighbours (the packing has collapsed)"
            )
        self.hist = neighbors.carry_history(self.pi, self.pj, self.hist, pi, pj, len(self.pos))
        self.pi, self.pj = pi, pj
        self._index_pairs()
        self.fn, self.ft = np.zeros(len(pi)), np.zeros(len(pi))
        self.touch = np.zeros(len(pi), np.uint8)
        self.ref_pos = self.pos[: self.n_sys].copy()
        self.ref_wall = self.gw[0].reshape(-1).copy() if self.gw.shape[1] else np.zeros(2)

    def set_accelerations(self) -> None:
        """Start the integrator from the accelerations of the current forces."""
        step.set_accelerations(self._arrays())

    def advance(self, n_steps: int) -> None:
        """Integrate n_steps time steps; raises InstabilityError on a blow-up."""
        threads, gear = self._mode()
        mid, left = False, int(n_steps)
        while left > 0:
            status, done, bad = step.advance(left, mid, gear, threads, self._arrays())
            left -= done
            mid = self._handle(status, bad)

    def record(self, n_samples: int, sample_every: int, frame_every: int,
               out: record.Buffers, fill: np.ndarray, at: np.ndarray) -> bool:  # fmt: skip
        """Advance n_samples samples of sample_every steps, writing every sample's wall
        row and every frame_every-th sample's frame (see frame()) into `out` at `fill`
        (dem.record). Returns False when done, True when `out` is full first: call again
        with room and the same `at`, which counts the samples done."""
        threads, gear = self._mode()
        mid = False
        while True:
            status, bad = record.produce(n_samples, sample_every, frame_every, mid, gear,
                                         threads, self._arrays(), out, fill, at)  # fmt: skip
            if status == record.FULL:
                return True
            mid = self._handle(status, bad)
            if not mid:
                return False

    def _mode(self) -> tuple[int, bool]:
        """(threads, gear): the kernels' thread count (1: their serial builds) and which
        integrator runs."""
        return set_threads(self.cfg.threads, self.n_sys), self.cfg.integrator == "gear"

    def _handle(self, status: int, bad: int) -> bool:
        """Act on a step-loop status: rebuild (returns True: resume mid-step) or raise."""
        if status == step.REBUILD:
            self.rebuild()
            return True
        if status != step.OK:
            raise InstabilityError(self._blowup_message(status, bad))
        return False

    def _arrays(self) -> step.Arrays:
        return step.Arrays(*(getattr(self, name) for name in step.Arrays._fields))

    def _blowup_message(self, status, bad):
        what = {
            step.OVERLAP: "an overlap larger than max_overlap",
            step.NOT_FINITE: "a non-finite position or velocity",
            step.ESCAPED: "a particle left the cell",
        }[status]
        return f"unstable at step {self.step_count}: {what} (particle {bad})"

    # ---- driving ------------------------------------------------------------------------
    @property
    def drive_speed(self) -> float:
        """Speed of the spring's end (units d / tau_c); 0 holds the anchor still."""
        return float(self.drive[step.V_S])

    @drive_speed.setter
    def drive_speed(self, v: float) -> None:
        self.drive[step.V_S] = v

    @property
    def wall_drag(self) -> float:
        """Drag coefficient c on the top wall's y velocity (force -c v_y; units m /
        tau_c); 0: none. A setting, like the thread count: not part of state()."""
        return float(self.drag[0])

    @wall_drag.setter
    def wall_drag(self, c: float) -> None:
        self.drag[0] = c

    def attach_spring(self, stretch: float = 0.0) -> None:
        """Put the spring's end at the wall's x (zero stretch), or `stretch` (d) ahead of
        it: the spring then pulls with k_s * stretch."""
        x = self.wall.x if self.gw.shape[1] else 0.0
        self.clock[step.ANCHOR] = x + stretch if stretch else x  # the same bits at 0

    def set_wall_derivative(self, order: int, value) -> None:
        """Set the top wall's `order`-th time derivative (x, y), order 2 to 4 (units
        d / tau_c^order): an exact start of the integrator on a known motion of the wall
        (set_accelerations sets order 2 from the forces; Verlet uses no higher order)."""
        if not 2 <= order <= 4 or not self.gw.shape[1]:
            raise ValueError(f"the top wall's derivatives of order 2 to 4, not {order} "
                             "(or the cell has no top wall)")  # fmt: skip
        scale = self.cfg.dt**order / math.factorial(order)  # the integrator's dt^k / k!
        self.gw[order, :] = np.asarray(value, float) * scale  # every disk of a flexible wall

    def set_friction(self, on: bool) -> None:
        """Coulomb friction as configured (on), or none: mu = mu_wall = 0, so every
        tangential force and history is zero (a frictionless preparation)."""
        self.par[MU] = self.cfg.mu if on else 0.0
        self.par[MU_WALL] = self.cfg.mu_wall if on else 0.0

    # ---- reading ------------------------------------------------------------------------
    @property
    def step_count(self) -> int:
        return int(self.step[0])

    @property
    def time(self) -> float:
        return float(self.clock[step.TIME])

    @property
    def positions(self) -> np.ndarray:
        """(n, 2) positions of all particles after the last step, x in [0, Lx)."""
        return self._kinematics()[0]

    @property
    def velocities(self) -> np.ndarray:
        """(n, 2) velocities of all particles after the last step."""
        return self._kinematics()[1]

    @property
    def omega(self) -> np.ndarray:
        """(n,) angular velocities (wall particles: 0 unless wall_rotation = "free")."""
        return self._kinematics()[2]

    def _kinematics(self):
        n = len(self.pos)
        positions, velocities, omega = np.empty((n, 2)), np.empty((n, 2)), np.empty(n)
        record.kinematics_into(self.g, self.gw, self.gs, self.pos, self.top_off, self.cfg.dt,
                               self.cfg.box_width, positions, velocities, omega)  # fmt: skip
        return positions, velocities, omega

    @property
    def wall(self) -> Wall:
        return Wall(*record.wall_state(self.gw, self.clock, self.drive, self.cfg.dt))

    def contacts(self) -> Contacts:
        """Touching pairs and their forces as evaluated in the last step."""
        p = len(self.pi)
        i, j, fn, ft = np.empty(p, np.int32), np.empty(p, np.int32), np.empty(p), np.empty(p)
        wall = np.empty(p, np.uint8)
        m = record.touching_into(self._arrays(), i, j, fn, ft, wall, 0)
        return Contacts(i[:m].copy(), j[:m].copy(), fn[:m].copy(), ft[:m].copy(),
                        wall[:m].view(np.bool_).copy())  # fmt: skip

    @property
    def max_contacts(self) -> int:
        """An upper bound of len(self.contacts()): the listed pairs."""
        return len(self.pi)

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(i, j) of the neighbour list, copies: every pair (i < j, i a system disk) closer
        than R_i + R_j + skin when the list was last built, sorted by (i, j); contacts()
        are those of them that touched in the last step."""
        return self.pi.copy(), self.pj.copy()

    @property
    def displacement_since_rebuild(self) -> float:
        """Largest distance (d) a system disk has moved since the neighbour list was
        built, at its position of the last force evaluation (minimum image in x); a step
        rebuilds the list before a disk (or the top wall) would move more than skin / 2."""
        n, lx = self.n_sys, self.cfg.box_width
        dx = min_image_array(np.ascontiguousarray(self.pos[:n, 0] - self.ref_pos[:, 0]), lx)
        dy = self.pos[:n, 1] - self.ref_pos[:, 1]
        return math.sqrt(float(np.max(dx * dx + dy * dy, initial=0.0)))

    @property
    def accelerations(self) -> np.ndarray:
        """(n_sys, 3) accelerations of the system disks, (a_x, a_y) and the angular one,
        as the integrator holds them after the last step (those of the forces it evaluated
        then; after set_accelerations, of the current forces). The top wall's: `wall`."""
        return self.g[2] * 2 / self.cfg.dt**2

    def frame(self) -> Frame:
        """The current sample: kinematics after the last step, contacts as evaluated in it."""
        positions, velocities, omega = self._kinematics()
        return Frame(
            self.step_count, self.time, positions, velocities, omega, self.contacts(), self.wall
        )

    def energies(self) -> tuple[float, float]:
        """(E_k, E_p): translational kinetic energy of the system disks and k_n delta^2/2
        summed over system-system contacts (the paper's Appendix)."""
        return record.energies(
            self.g,
            self.cell.masses,
            self.positions,
            self.cell.radii,
            self.pi,
            self.pj,
            self.n_sys,
            self.cfg.dt,
            self.cfg.box_width,
            self.cfg.k_n,
        )

    # ---- restart state ------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Copies of every array needed to continue bit for bit (see restore)."""
        return {name: getattr(self, name).copy() for name in STATE_ARRAYS}

    def restore(self, arrays: dict[str, np.ndarray], source: str = "restart state") -> None:
        """Continue from a state() taken earlier; `source` names it in errors."""
        for name in STATE_ARRAYS:
            if name not in arrays:
                raise StickslipError(f"{source}: lacks '{name}' (written by an older stickslip)")
            if name == "pos":
                self.pos[:] = arrays[name]
            else:
                setattr(self, name, np.array(arrays[name]))
        self.start = np.searchsorted(self.pi, np.arange(self.n_sys + 1)).astype(np.int64)
        self._index_pairs()
        self.vel[:] = self.velocities
        self.omg[:] = self.omega

    def _index_pairs(self) -> None:
        """What follows from a new pair list pi, pj: the pairs of each j (transposed) and
        the per-pair coefficients of the contact law."""
        self.tstart, self.tlist = neighbors.transpose_pairs(self.pj, len(self.pos))
        self.coef = np.empty((N_COEFFICIENTS, len(self.pi)))
        self.work = np.empty((N_WORK, len(self.pi)))
        self.forces = np.zeros((len(self.pi), N_FORCE_COLUMNS))
        pair_coefficients(self.pi, self.pj, self.radius, self.mass, self.n_sys, self.par,
                          self.coef)  # fmt: skip

    def _sync(self):
        """pos, vel, omg of every particle from the integrator state."""
        self.pos[:] = self.positions
        self.vel[:] = self.velocities
        self.omg[:] = self.omega


def fresh_cell(cfg: Config):
    """(positions, radii, kind) of the fresh cell of cfg (dem.packing.build_cell)."""
    return build_cell(cfg.n_particles, cfg.large_fraction, cfg.large_diameter,
                      cfg.box_width, cfg.top_wall_particles, cfg.seed)  # fmt: skip
