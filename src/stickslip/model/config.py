"""Run configuration: one frozen dataclass, loaded from TOML, validated, with named presets.

Reduced units throughout: length d (small-disk diameter), mass m (small-disk mass),
time tau_c (binary collision time of two small disks). A TOML file may group keys in the
tables [cell], [contact], [drive], [integration], [protocol]; every key name is unique, so
`--set samples=50000` and `--set protocol.samples=50000` mean the same.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import tomli_w

from stickslip.dem.damping import (
    DAMPINGS,
    STABLE_DAMPING,
    fastest_contact_mode,
    gamma_coefficients,
)
from stickslip.dem.damping import stable_dt as _mode_stable_dt
from stickslip.model.errors import ConfigError

PRESETS = ("paper", "demo")
PREPARATIONS = ("standard", "frictionless")  # how the bed settles (docs/physics.md)
# What the number `pressure` means (docs/physics.md, the load): force per unit length of
# the wall (the paper's p, read as a 2D pressure), the wall's total force, or a pressure
# in units of k_n per d (the paper: p is "of the order of the mean overlap").
PRESSURE_READINGS = ("per_length", "total", "k_n_per_d")
# The top wall: one rigid body, or "flexible": each disk its own body with an equal share
# of the wall's mass, spring and load, bonded to its neighbours by wall_coupling.
TOP_WALLS = ("rigid", "flexible")

GROUPS = {
    "cell": (
        "n_particles",
        "large_fraction",
        "large_diameter",
        "box_width",
        "top_wall_particles",
        "top_wall_mass",
        "top_wall",
        "wall_coupling",
        "wall_rotation",
        "seed",
    ),
    "contact": (
        "k_n",
        "k_t_over_k_n",
        "restitution",
        "damping",
        "gamma_t_over_gamma_n",
        "coulomb_rescale",
        "mu",
        "mu_wall",
    ),
    "drive": ("pressure", "pressure_reading", "k_s", "v_s"),
    "integration": ("dt", "integrator", "skin", "threads"),
    "protocol": (
        "relax_ratio",
        "relax_max_steps",
        "relax_wall_speed",
        "prepare_steps",
        "discard_steps",
        "samples",
        "sample_every",
        "frame_every",
        "checkpoint_every",
        "snapshot_every",
        "max_overlap",
        "preparation",
    ),
}


@dataclass(frozen=True)
class Config:
    """Every parameter of a run. Defaults are the paper's values (Sec. 2)."""

    # cell
    n_particles: int = 2500  # system particles N
    large_fraction: float = 0.25  # number fraction of large disks
    large_diameter: float = 1.25  # units d
    box_width: float = 35.0  # Lx, periodic, units d (ours; see docs/physics.md)
    top_wall_particles: int = 32  # small disks in the top wall, evenly spaced over Lx
    top_wall_mass: float = 0.0  # units m; 0 means the sum of its particles' masses
    top_wall: str = "rigid"  # TOP_WALLS: one rigid body, or a body a disk (docs/physics.md)
    wall_coupling: float = 0.0  # a flexible wall's bonds between neighbours, m / tau_c^2
    wall_rotation: str = "locked"  # "locked": wall disks never spin; "free": each spins
    seed: int = 1
    # contact
    k_n: float = math.pi**2 / 2  # units m / tau_c^2
    k_t_over_k_n: float = 6 / 7
    restitution: float = 0.5
    damping: str = "clipped"  # e for every pair type (dem.damping); "exact", "kondic", "none"
    gamma_t_over_gamma_n: float = 0.5
    coulomb_rescale: str = "spring"  # at the Coulomb limit: "spring" or "spring_dashpot" on it
    mu: float = 0.7  # particle-particle Coulomb coefficient
    mu_wall: float = 2.0  # particle-wall Coulomb coefficient
    # drive
    pressure: float = 0.02  # the load on the top wall, read as pressure_reading says
    pressure_reading: str = "per_length"  # pressure in m / tau_c^2 (PRESSURE_READINGS)
    k_s: float = math.pi**2 / 2 / 400  # pulling spring, units m / tau_c^2
    v_s: float = 1.5e-3  # speed of the spring's end, units d / tau_c
    # integration
    dt: float = 0.02  # units tau_c
    integrator: str = "gear"  # "gear" (5-value predictor-corrector) or "verlet"
    skin: float = 0.05  # Verlet-list skin, units d (a run option: see RUN_OPTIONS)
    threads: int = 0  # 0: all cores from 2000 system disks on, else 1
    # protocol
    relax_ratio: float = 1e-5  # relaxation ends when E_k / E_p drops below this
    relax_max_steps: int = 2_000_000
    relax_wall_speed: float = 0.0  # d / tau_c; > 0: a drag slows the top wall while relaxing
    prepare_steps: int = 600_000  # shearing before production
    discard_steps: int = 30_000
    samples: int = 300_000  # production samples
    sample_every: int = 10  # steps between samples
    frame_every: int = 1  # store particles and contacts every k-th sample
    checkpoint_every: int = 5_000  # samples between checkpoints
    snapshot_every: int = 0  # production samples between replay snapshots; 0: at checkpoints
    max_overlap: float = 0.25  # blow-up if an overlap exceeds this fraction of d
    preparation: str = "standard"  # "frictionless": mu = mu_wall = 0 while relaxing

    def __post_init__(self) -> None:
        """Coerce every value to its field's type and check it (ConfigError naming the key)."""
        self._coerce_fields()
        validate(self)

    def _coerce_fields(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _coerce(f.name, getattr(self, f.name), "config"))

    @classmethod
    def unchecked(cls, **values) -> Config:
        """A Config whose types are coerced but whose physics is not checked: only to show
        what the checks refuse (an integrator past its stability bound, say)."""
        cfg = object.__new__(cls)
        for f in fields(cls):
            object.__setattr__(cfg, f.name, values.pop(f.name, f.default))
        if values:
            raise ConfigError(f"config: unknown key '{next(iter(values))}'")
        cfg._coerce_fields()
        return cfg

    @property
    def k_t(self) -> float:
        return self.k_t_over_k_n * self.k_n

    def replace(self, **changes) -> Config:
        """A copy with `changes`, coerced and checked."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        flat = self.to_dict()
        return tomli_w.dumps({g: {k: flat[k] for k in keys} for g, keys in GROUPS.items()})


_FIELDS = {f.name: f for f in fields(Config)}
# How a run is computed, and what it keeps for replay: never changes a trajectory (the
# skin neither: every touching pair is listed whatever it is, and a listed pair not
# touching adds exact zeros; tests/test_engine.py checks the bits).
RUN_OPTIONS = ("threads", "skin", "snapshot_every")
# Config keys added after runs, sidecars and studies were first saved, with the value that
# gives what was saved before them: a saved config that lacks one is read with it, and
# identities leave it out at that value, so what was saved earlier stays valid.
ADDED_KEYS = {"preparation": "standard", "relax_wall_speed": 0.0,
              "pressure_reading": "per_length", "top_wall": "rigid",
              "wall_coupling": 0.0}  # fmt: skip
# The wall's drag (relax_wall_speed) may damp its velocity at half the integrator's bound:
# the bound is that of a free damped mode, and the wall also rests on damped contacts.
DRAG_MARGIN = 0.5
# The top wall is one rigid body: each of its disks carries m_w = M / top_wall_particles,
# and the contacts that damp that share are those of the disk, one in the settled cells
# (13 of 13 and 28 of 32 wall disks touch the bed): the wall's mode counts one contact a
# disk where a system disk's counts MODE_CONTACTS (docs/physics.md, stability).
WALL_MODE_CONTACTS = 1


def physics(cfg: Config, *, ignore: tuple[str, ...] = ()) -> dict:
    """The values that define a run's trajectory: every field but RUN_OPTIONS (and
    `ignore`). Two configs are "the same" when these are equal."""
    skip = (*RUN_OPTIONS, *ignore)
    return {k: v for k, v in cfg.to_dict().items() if k not in skip}


def same_physics(a: Config, b: Config, *, ignore: tuple[str, ...] = ()) -> bool:
    """True if `a` and `b` give the same trajectory (see `physics`)."""
    return physics(a, ignore=ignore) == physics(b, ignore=ignore)
_GROUP_OF = {k: g for g, keys in GROUPS.items() for k in keys}
assert set(_GROUP_OF) == set(_FIELDS), "every Config field belongs to exactly one group"


def _flatten(data: dict, source: str) -> dict:
    flat = {}
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in GROUPS:
                raise ConfigError(f"{source}: unknown table [{key}]")
            for sub, v in value.items():
                if _GROUP_OF.get(sub) != key:
                    raise ConfigError(f"{source}: unknown key '{key}.{sub}'")
                flat[sub] = v
        else:
            flat[key] = value
    return flat


def _coerce(key: str, value, source: str):
    if key not in _FIELDS:
        raise ConfigError(f"{source}: unknown key '{key}'")
    kind = _FIELDS[key].type
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ConfigError(f"{source}: '{key}' must be an integer, got {value!r}")
        return int(value)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{source}: '{key}' must be a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"{source}: '{key}' must be a string, got {value!r}")
    return value


def from_dict(data: dict, base: Config | None = None, source: str = "config") -> Config:
    """A validated Config from a (possibly grouped) mapping, on top of `base`; errors
    name `source` (the file, the preset or --set)."""
    flat = {k: _coerce(k, v, source) for k, v in _flatten(data, source).items()}
    try:
        return dataclasses.replace(base or Config(), **flat)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {str(exc).removeprefix('config: ')}") from None


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word such as verlet


def apply_overrides(cfg: Config, assignments: list[str]) -> Config:
    """Apply `key=value` strings (values in TOML syntax; bare words are strings)."""
    data = {}
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep:
            raise ConfigError(f"--set {item!r}: expected key=value")
        group, _, key = key.strip().rpartition(".")
        if group and group not in GROUPS:
            raise ConfigError(f"--set {item.strip()!r}: unknown group '{group}' "
                              f"(groups: {', '.join(GROUPS)})")  # fmt: skip
        if group and _GROUP_OF.get(key, group) != group:
            raise ConfigError(f"--set {item.strip()!r}: '{key}' is in [{_GROUP_OF[key]}], "
                              f"not [{group}]")  # fmt: skip
        data[key] = _parse_value(text.strip())
    return from_dict(data, cfg, source="--set")


def load_preset(name: str) -> Config:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    text = resources.files("stickslip.presets").joinpath(f"{name}.toml").read_text()
    return from_dict(tomllib.loads(text), source=f"preset {name}")


def load(spec: str | Path) -> Config:
    """A preset name or the path of a TOML file."""
    if str(spec) in PRESETS:
        return load_preset(str(spec))
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        raise ConfigError(f"unknown preset '{spec}' (choose from {', '.join(PRESETS)})")
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(data, source=str(path))


def read_study_file(path: Path, what: str, keys: tuple[str, ...], error=ConfigError) -> dict:
    """The tables of a TOML file that builds on a config (a sweep, a calibration spec):
    its keys among `keys` and 'base' naming a preset or a config file; raises `error`
    with one line naming the file otherwise."""
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise error(f"{path}: cannot read: {exc}") from None
    for key in data:
        if key not in keys:
            raise error(f"{path}: unknown key '{key}' (known: {', '.join(keys)})")
    if not isinstance(data.get("base"), str):
        raise error(f"{path}: 'base' must name a preset or a config TOML file")
    return data


def estimated_height(cfg: Config) -> float:
    """Bed height (units d) of N disks at a packing fraction of 0.84 over width Lx."""
    mean_area = (
        math.pi / 4 * ((1 - cfg.large_fraction) + cfg.large_fraction * cfg.large_diameter**2)
    )
    return cfg.n_particles * mean_area / (0.84 * cfg.box_width)


def _checks(cfg: Config):
    spacing = cfg.box_width / max(cfg.top_wall_particles, 1)
    yield "k_n", cfg.k_n > 0, "must be positive"
    yield "k_t_over_k_n", cfg.k_t_over_k_n >= 0, "must be >= 0"
    yield "restitution", 0 < cfg.restitution < 1, "must lie in (0, 1)"
    yield "damping", cfg.damping in DAMPINGS, f"must be one of {', '.join(map(repr, DAMPINGS))}"
    yield "gamma_t_over_gamma_n", cfg.gamma_t_over_gamma_n >= 0, "must be >= 0"
    yield (
        "coulomb_rescale",
        cfg.coulomb_rescale in ("spring", "spring_dashpot"),
        "must be 'spring' or 'spring_dashpot'",
    )
    yield "mu", cfg.mu >= 0, "must be >= 0"
    yield "mu_wall", cfg.mu_wall >= 0, "must be >= 0"
    yield "pressure", cfg.pressure >= 0, "must be >= 0"
    yield (
        "pressure_reading",
        cfg.pressure_reading in PRESSURE_READINGS,
        f"must be one of {', '.join(map(repr, PRESSURE_READINGS))}",
    )
    yield "k_s", cfg.k_s >= 0, "must be >= 0"
    yield "n_particles", cfg.n_particles >= 1, "must be positive"
    yield "large_fraction", 0 <= cfg.large_fraction <= 1, "must lie in [0, 1]"
    yield "large_diameter", cfg.large_diameter >= 1, "must be >= 1 (units of the small d)"
    yield "box_width", cfg.box_width >= 4 * cfg.large_diameter, "must be at least 4 d_large"
    yield (
        "top_wall_particles",
        1 <= spacing <= 1.5,
        (f"gives a spacing of {spacing:.3g} d; it must lie in [1, 1.5]"),
    )
    yield "top_wall_mass", cfg.top_wall_mass >= 0, "must be >= 0 (0: sum of its particles)"
    yield "wall_rotation", cfg.wall_rotation in ("locked", "free"), "must be 'locked' or 'free'"
    walls = ", ".join(map(repr, TOP_WALLS))
    yield "top_wall", cfg.top_wall in TOP_WALLS, f"must be one of {walls}"
    yield "wall_coupling", cfg.wall_coupling >= 0, "must be >= 0 (0: no bonds)"
    yield (
        "wall_coupling",
        cfg.wall_coupling == 0 or cfg.top_wall == "flexible",
        "bonds the disks of a flexible wall only: set top_wall = 'flexible' (or 0)",
    )
    bond_dt = bond_stable_dt(cfg)
    if bond_dt < math.inf:
        yield (
            "wall_coupling",
            cfg.dt <= bond_dt,
            f"is too stiff for dt = {cfg.dt:g}: a wall disk's bonds oscillate with a half "
            f"period of {10 * bond_dt:.3g} tau_c, which needs dt <= "
            f"{_round(bond_dt, up=False):.3g} (a tenth of it, as for a contact)",
        )
    yield (
        "n_particles",
        estimated_height(cfg) >= 4 * cfg.large_diameter,
        (
            f"fills a bed only {estimated_height(cfg):.2g} d high in a box "
            f"{cfg.box_width:g} d wide (too few particles for the box)"
        ),
    )
    yield (
        "dt",
        0 < cfg.dt <= 0.1 * collision_time(cfg),
        (
            f"is too large for the shortest collision time "
            f"{collision_time(cfg):.3g} tau_c (need dt <= a tenth of it)"
        ),
    )
    yield "integrator", cfg.integrator in ("gear", "verlet"), "must be 'gear' or 'verlet'"
    if _has_damped_mode(cfg):
        mode = damped_mode(cfg)
        limit = _mode_stable_dt(cfg.integrator, mode)
        yield (
            "dt",
            cfg.dt <= limit,
            (
                f"is too large for integrator '{cfg.integrator}' with this damping: the "
                f"fastest damped contact mode relaxes at {mode:.3g} / tau_c, which needs "
                f"dt <= {limit:.3g} (docs/physics.md, stability)"
                + ("; or use integrator = 'verlet'" if cfg.integrator == "gear" else "")
            ),
        )
    wall_dt = _wall_stable_dt(cfg)
    if wall_dt < math.inf and cfg.dt > 0:
        lightest = _round(top_wall_mass(cfg) * cfg.dt / wall_dt, up=True)  # rate ~ 1 / M
        verlet = STABLE_DAMPING["verlet"] / STABLE_DAMPING[cfg.integrator] * wall_dt
        yield (
            "top_wall_mass",
            cfg.dt <= wall_dt,
            f"is too light for integrator '{cfg.integrator}' at dt = {cfg.dt:g}: its "
            f"{cfg.top_wall_particles} disks' contacts damp the wall at "
            f"{wall_mode(cfg):.3g} / tau_c, which needs dt <= {_round(wall_dt, up=False):.3g} "
            f"(docs/physics.md, stability); use top_wall_mass >= {lightest:.3g}"
            + (" or integrator = 'verlet'" if cfg.integrator == "gear" and cfg.dt <= verlet
               else ""),  # fmt: skip
        )
    yield "skin", 0 < cfg.skin <= 1, "must lie in (0, 1] d"
    yield "threads", cfg.threads >= 0, "must be >= 0"
    yield "relax_ratio", cfg.relax_ratio > 0, "must be positive"
    yield "relax_wall_speed", cfg.relax_wall_speed >= 0, "must be >= 0 (0: no drag)"
    drag_dt = _drag_stable_dt(cfg)
    if drag_dt < math.inf:
        slowest = cfg.relax_wall_speed * cfg.dt / drag_dt
        yield (
            "relax_wall_speed",
            cfg.dt <= drag_dt,
            f"is too small for integrator '{cfg.integrator}' at dt = {cfg.dt:g}: the wall's "
            f"drag would damp it faster than the integrator is stable; use >= {slowest:.3g}",
        )
    for key in ("relax_max_steps", "prepare_steps", "discard_steps", "samples"):
        yield key, getattr(cfg, key) >= 0, "must be >= 0"
    for key in ("sample_every", "frame_every", "checkpoint_every"):
        yield key, getattr(cfg, key) >= 1, "must be >= 1"
    yield "snapshot_every", cfg.snapshot_every >= 0, "must be >= 0 (0: at checkpoints only)"
    yield "max_overlap", 0 < cfg.max_overlap < 1, "must lie in (0, 1)"
    yield (
        "preparation",
        cfg.preparation in PREPARATIONS,
        f"must be one of {', '.join(map(repr, PREPARATIONS))}",
    )


def stable_dt(cfg: Config) -> float:
    """The largest dt (tau_c) at which cfg's integrator is stable with its damping, the
    top wall's mass, the wall's drag and bonds: the checks that refuse "'dt' = ... is too
    large for integrator ... with this damping", "'top_wall_mass' = ... is too light",
    "'relax_wall_speed' = ... is too small" and "'wall_coupling' = ... is too stiff"
    accept exactly dt <= stable_dt(cfg) (docs/physics.md, stability). It does not depend
    on cfg.dt, so it also serves a Config.unchecked. inf where nothing bounds dt
    (damping = "none", no drag) or the values it needs are invalid (other checks refuse
    those). validate also needs dt <= collision_time(cfg) / 10."""
    limit = min(_drag_stable_dt(cfg), _wall_stable_dt(cfg), bond_stable_dt(cfg))
    if _has_damped_mode(cfg):
        limit = min(limit, _mode_stable_dt(cfg.integrator, damped_mode(cfg)))
    return limit


def wall_mode(cfg: Config) -> float:
    """Rate (1 / tau_c) at which the contacts damp the top wall's velocity: a wall disk's
    share of its mass, m_w = M / top_wall_particles, on WALL_MODE_CONTACTS contacts,
    each the dashpot of a wall pair, gamma_n m_i (m_eff = m_i, dem.contact) of the
    heavier of a small and a large disk, and gamma_t / gamma_n of it along the wall
    where that is larger: WALL_MODE_CONTACTS max(1, gamma_t / gamma_n) max_i gamma_n(m_i)
    m_i / m_w. Only for a config with _has_damped_mode."""
    g0, g1 = gamma_coefficients(cfg.damping, cfg.restitution, collision_time(cfg))
    dashpot = max((g0 + g1 * math.sqrt(cfg.k_n / m)) * m for m in (1.0, cfg.large_diameter**2))
    share = top_wall_mass(cfg) / cfg.top_wall_particles
    return WALL_MODE_CONTACTS * max(1.0, cfg.gamma_t_over_gamma_n) * dashpot / share


def _wall_stable_dt(cfg: Config) -> float:
    """The largest dt at which the integrator is stable on the top wall's mode
    (wall_mode, as dem.damping.stable_dt on a disk's); inf without a damped mode."""
    if (not _has_damped_mode(cfg) or cfg.top_wall_particles < 1 or top_wall_mass(cfg) <= 0
            or cfg.gamma_t_over_gamma_n < 0):  # fmt: skip
        return math.inf
    rate = wall_mode(cfg)
    return STABLE_DAMPING[cfg.integrator] / rate if rate > 0 else math.inf


def bond_stable_dt(cfg: Config) -> float:
    """A tenth of the half period of a flexible wall's fastest bond mode, pi sqrt(m_w /
    4 k_c) with m_w = M / top_wall_particles (the chain's zone-edge mode): the largest
    dt its bonds allow, as collision_time / 10 for a contact; inf without bonds."""
    if cfg.wall_coupling <= 0 or cfg.top_wall_particles < 1 or top_wall_mass(cfg) <= 0:
        return math.inf
    share = top_wall_mass(cfg) / cfg.top_wall_particles
    return 0.1 * math.pi * math.sqrt(share / (4 * cfg.wall_coupling))


def _round(x: float, *, up: bool) -> float:
    """x > 0 rounded up (or down) at its third significant digit: a bound a message
    names, on its safe side."""
    step = 10.0 ** (math.floor(math.log10(x)) - 2)
    return (math.ceil(x / step) if up else math.floor(x / step)) * step


def _drag_stable_dt(cfg: Config) -> float:
    """The largest dt at which the wall's drag damps its velocity (at c / m_w) within
    DRAG_MARGIN of the integrator's bound; inf without a drag."""
    drag = relax_drag(cfg)
    if drag <= 0 or cfg.integrator not in STABLE_DAMPING or top_wall_mass(cfg) <= 0:
        return math.inf
    return DRAG_MARGIN * STABLE_DAMPING[cfg.integrator] * top_wall_mass(cfg) / drag


def _has_damped_mode(cfg: Config) -> bool:
    """Whether damped_mode(cfg) and the integrator's bound are defined: a known
    integrator and damping, 0 < e < 1, a finite k_n > 0, large_diameter > 0 (validate
    refuses the last two before it reaches the stability check)."""
    return (cfg.integrator in ("gear", "verlet") and cfg.damping in DAMPINGS
            and 0 < cfg.restitution < 1 and 0 < cfg.k_n < math.inf
            and cfg.large_diameter > 0)  # fmt: skip


def damped_mode(cfg: Config) -> float:
    """Rate (1 / tau_c) of the fastest damped contact mode of the cell (dem.damping)."""
    return fastest_contact_mode(cfg.damping, cfg.restitution, cfg.k_n, collision_time(cfg),
                                cfg.gamma_t_over_gamma_n, cfg.large_diameter**2,
                                cfg.wall_rotation == "free")  # fmt: skip


def wall_load(cfg: Config) -> float:
    """The total downward force on the top wall (m d / tau_c^2) that `pressure` stands
    for under its `pressure_reading`: p Lx (per unit length), p (the total), or
    p k_n Lx (p in units of k_n per d, k_n in m / tau_c^2)."""
    if cfg.pressure_reading == "total":
        return cfg.pressure
    if cfg.pressure_reading == "k_n_per_d":
        return cfg.pressure * cfg.k_n * cfg.box_width
    return cfg.pressure * cfg.box_width


def relax_drag(cfg: Config) -> float:
    """Drag coefficient (m / tau_c) on the top wall's y velocity while relaxing: the
    wall's speed under the pressure alone tends to relax_wall_speed (0: none). It decides
    trajectories from outside the engine's kernels: a change of it needs ENGINE_REVISION
    bumped (stickslip.dem)."""
    if cfg.relax_wall_speed <= 0:
        return 0.0
    return wall_load(cfg) / cfg.relax_wall_speed


def top_wall_mass(cfg: Config) -> float:
    """Mass of the top wall (m): top_wall_mass, or its disks' (small disks of mass 1)."""
    return cfg.top_wall_mass or float(cfg.top_wall_particles)


def collision_time(cfg: Config) -> float:
    """Undamped duration of the stiffest (lightest) contact, two small disks: pi/sqrt(2 k_n)."""
    return math.pi / math.sqrt(cfg.k_n / 0.5) if cfg.k_n > 0 else math.inf


def validate(cfg: Config, source: str = "config") -> Config:
    """Return cfg if every value is physical, else raise ConfigError naming the key."""
    for key, ok, message in _checks(cfg):
        if not ok:
            raise ConfigError(f"{source}: '{key}' = {getattr(cfg, key)!r} {message}")
    return cfg
