"""The calibration SPEC file: base config, searched parameters, targets, trial protocol.

Format and meaning of every key: docs/calibration.md. `load_spec` validates everything
it can before a trial runs and raises `SpecError` with one line naming the file and the
key; `trial_config` turns one proposal into the config a trial runs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from stickslip.analysis.slips import SlipDetection
from stickslip.model.config import (
    Config,
    from_dict,
    physics,
    read_study_file,
    stable_dt,
    wall_load,
)
from stickslip.model.config import load as load_config
from stickslip.model.errors import ConfigError, StickslipError

SPEC_KEYS = ("base", "name", "set", "params", "targets", "protocol", "search", "detection")
PARAM_KEYS = ("kind", "bounds", "scale", "choices")
KINDS = ("float", "log-float", "int")
PROTOCOL_KEYS = ("shear", "count", "seeds", "dt", "load", "shear_max", "steady")
# [protocol] load = c: shear at least c times the spring's loading time to the steady
# stick-slip force, LOAD_FRICTION x the wall's load / (k_s v_s) (the effective friction
# measured in the paper cell, 0.28: docs/calibration.md, Study C), at most shear_max
LOAD_FRICTION = 0.3
SEARCH_KEYS = ("trials", "sampler", "seed", "startup", "schedule")
SAMPLERS = ("tpe", "cmaes")
SCHEDULES = ("ordered", "as-completed")
TARGET_KEYS = ("value", "scale")
# statistics compared in log space (they span decades); the others linearly
LOG_STATISTICS = ("rate", "peak_vx", "v_fine", "force_drop", "duration")
LINEAR_STATISTICS = ("y_jump_fraction", "sticking")
# [detection] scale_with_v_s = true: v*_f = v_rough v_s / PAPER_V_S, the paper's 2e-3 at its
# 1.5e-3 (4/3 of the pulling speed), so a faster spring's sliding wall is not counted as
# slipping (docs/calibration.md, Study C)
PAPER_V_S = 1.5e-3
STATISTICS = LOG_STATISTICS + LINEAR_STATISTICS
# parameters that are not config keys, resolved into config keys per trial
DERIVED = ("top_wall_spacing",)
# config keys a trial's protocol sets: neither searched nor fixed in [set]
PROTOCOL_CONFIG = ("prepare_steps", "discard_steps", "samples", "frame_every", "threads", "seed")
CONFIG_KEYS = tuple(f.name for f in dataclasses.fields(Config))


class SpecError(StickslipError, ValueError):
    """An invalid calibration spec: the message names the file and the key."""


@dataclass(frozen=True)
class Param:
    """One searched parameter.

    kind: 'float', 'log-float', 'int' or 'choice'. low, high: bounds of the value, or of
    the multiplier when relative (scale form). choices: the values of a 'choice'.
    """

    name: str
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    relative: bool = False
    choices: tuple = ()

    def distribution(self):
        """The Optuna distribution proposals are drawn from."""
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.kind == "choice":
            return CategoricalDistribution(self.choices)
        if self.kind == "int":
            return IntDistribution(int(self.low), int(self.high))
        return FloatDistribution(float(self.low), float(self.high), log=self.kind == "log-float")

    @property
    def log(self) -> bool:
        return self.kind == "log-float"


@dataclass(frozen=True)
class Target:
    """A target statistic: distance |ln(s / value)| / ln(scale) for log statistics (scale
    a factor > 1), |s - value| / scale for linear ones (scale > 0)."""

    name: str
    value: float
    scale: float

    @property
    def log(self) -> bool:
        return self.name in LOG_STATISTICS


@dataclass(frozen=True)
class Spec:
    """A validated calibration spec (see docs/calibration.md)."""

    path: Path
    name: str
    base: Config  # the base config with [set] applied (config keys only)
    fixed_derived: dict  # derived keys of [set], e.g. top_wall_spacing
    params: tuple[Param, ...]
    targets: tuple[Target, ...]
    shear: float  # tau_c of shearing before counting
    count: float  # tau_c counted
    seeds: tuple[int, ...]
    stable_dt: bool  # [protocol] dt = "stable": the base dt, or the largest stable one
    trials: int
    sampler: str
    seed: int
    startup: int
    schedule: str
    detection: SlipDetection
    scale_with_v_s: bool = False  # [detection]: v*_f scaled with the trial's v_s
    load: float = 0.0  # [protocol]: shear >= load x the spring's loading time (0: off)
    shear_max: float = math.inf  # [protocol]: the longest shear `load` may ask for, tau_c
    steady: bool = False  # [protocol]: score only runs relaxed and steady (steady_wall)

    def fingerprint(self) -> dict:
        """What must not change between a study and its resume (all but `trials`, and
        the base's run options: a trial resumed with another skin is the same trial)."""
        data = {
            "base": physics(self.base),
            "fixed_derived": self.fixed_derived,
            "params": [dataclasses.asdict(p) | {"choices": list(p.choices)} for p in self.params],
            "targets": [dataclasses.asdict(t) for t in self.targets],
            "detection": dataclasses.asdict(self.detection),
        } | ({"scale_with_v_s": True} if self.scale_with_v_s else {})
        # keys added since Studies A and B, in their fingerprints only when set
        data |= {k: getattr(self, k) for k, off in (("load", 0.0), ("shear_max", math.inf),
                                                    ("steady", False))
                 if getattr(self, k) != off}  # fmt: skip
        keys = ("shear", "count", "sampler", "seed", "startup", "schedule")
        return data | {k: getattr(self, k) for k in keys} | {"seeds": list(self.seeds)}


# ----------------------------------------------------------------------------- reading


def _fail(path, message: str) -> SpecError:
    return SpecError(f"{path}: {message}")


def _table(path, data: Mapping, key: str, known: tuple | None = None) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise _fail(path, f"'{key}' must be a table")
    for sub in value if known is not None else ():
        if sub not in known:
            raise _fail(path, f"unknown key '{key}.{sub}' (known: {', '.join(known)})")
    return value


def _read(path: Path) -> dict:
    return read_study_file(path, "spec", SPEC_KEYS, SpecError)


def _number(path, where: str, value, integer: bool = False):
    ok = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not ok:
        kind = "an integer" if integer else "a number"
        raise _fail(path, f"{where} must be {kind}, got {value!r}")
    if not integer and not math.isfinite(value):
        raise _fail(path, f"{where} must be finite, got {value!r}")
    return value


def _base(path: Path, data: dict) -> tuple[Config, dict]:
    """The base config with the config keys of [set] applied, and [set]'s derived keys."""
    base_spec = data["base"]
    if base_spec.endswith(".toml") and not Path(base_spec).is_absolute():
        base_spec = str(path.parent / base_spec)
    fixed = _table(path, data, "set")
    derived = {k: v for k, v in fixed.items() if k in DERIVED}
    plain = {k: v for k, v in fixed.items() if k not in DERIVED}
    for key in plain:
        if key in PROTOCOL_CONFIG:
            raise _fail(path, f"[set] '{key}' is set by the trial protocol ([protocol])")
    try:
        base = from_dict(plain, load_config(base_spec), source=f"{path} [set]")
    except ConfigError as exc:
        raise SpecError(str(exc)) from None
    for key, value in derived.items():
        _number(path, f"[set] '{key}'", value)
        _check_derived(path, f"[set] '{key}'", base, {key: value})
    return base, derived


# ----------------------------------------------------------------------------- params


def _param_kind(path, name: str, entry: dict) -> str:
    if "choices" in entry:
        for key in ("kind", "bounds", "scale"):
            if key in entry:
                raise _fail(path, f"[params.{name}] '{key}' cannot go with 'choices'")
        return "choice"
    kind = entry.get("kind", "float")
    if kind not in KINDS:
        raise _fail(path, f"[params.{name}] kind '{kind}' unknown (choose from {', '.join(KINDS)} "
                          "or give 'choices')")  # fmt: skip
    return kind


def _field_type(name: str) -> str:
    return "float" if name in DERIVED else Config.__dataclass_fields__[name].type


def _bounds(path, name: str, entry: dict, kind: str) -> tuple[str, list]:
    forms = [k for k in ("bounds", "scale") if k in entry]
    if len(forms) != 1:
        raise _fail(path, f"[params.{name}] needs exactly one of 'bounds', 'scale' or 'choices'")
    form = forms[0]
    where = f"[params.{name}] {form}"
    values = entry[form]
    if not isinstance(values, list) or len(values) != 2:
        raise _fail(path, f"{where} must be [low, high]")
    low, high = (_number(path, where, v, integer=kind == "int" and form == "bounds")
                 for v in values)  # fmt: skip
    if not low < high:
        raise _fail(path, f"{where} [{low}, {high}] is empty (need low < high)")
    if (kind == "log-float" or form == "scale") and not low > 0:
        raise _fail(path, f"{where} must be positive (log-float or scale), got {low}")
    return form, [low, high]


def _param(path, name: str, entry, base: Config, fixed_derived: dict, middles: dict,
           dt_cap: float | None) -> Param:  # fmt: skip
    if name not in CONFIG_KEYS and name not in DERIVED:
        raise _fail(path, f"unknown parameter '{name}' (a config key, or one of: "
                          f"{', '.join(DERIVED)})")  # fmt: skip
    if name in PROTOCOL_CONFIG:
        raise _fail(path, f"[params] '{name}' is set by the trial protocol ([protocol])")
    if name in fixed_derived:
        raise _fail(path, f"'{name}' is both in [set] and in [params]")
    if not isinstance(entry, dict):
        raise _fail(path, f"[params.{name}] must be a table")
    for key in entry:
        if key not in PARAM_KEYS:
            raise _fail(path, f"unknown key 'params.{name}.{key}' (known: {', '.join(PARAM_KEYS)})")
    kind = _param_kind(path, name, entry)
    if kind == "choice":
        choices = entry["choices"]
        if not isinstance(choices, list) or not choices:
            raise _fail(path, f"[params.{name}] choices must be a non-empty list")
        if len(set(map(repr, choices))) != len(choices):
            raise _fail(path, f"[params.{name}] choices repeat a value")
        param = Param(name, kind, choices=tuple(choices))
        ends = [{name: c} for c in choices]
    else:
        ftype = _field_type(name)
        relative = "scale" in entry
        if ftype == "str" or (kind == "int") != (ftype == "int" and not relative):
            need = {"str": "'choices'", "int": "kind 'int' (or a 'scale', a float kind)"}.get(
                ftype, "kind 'float'/'log-float'")  # fmt: skip
            raise _fail(path, f"[params.{name}] is a {ftype} key: use {need}")
        form, (low, high) = _bounds(path, name, entry, kind)
        param = Param(name, kind, low, high, relative=form == "scale")
        if param.relative and name in DERIVED:
            raise _fail(path, f"[params.{name}] use 'bounds' (no base value to scale)")
        try:
            ends = [{name: resolve_value(param, v, base)} for v in (low, high)]
        except ConfigError as exc:
            raise _fail(path, f"[params.{name}] {str(exc).split(': ', 1)[-1]}") from None
    for end in ends:
        _check_derived(path, f"[params.{name}]", base, fixed_derived | middles | end, dt_cap)
    return param


def _check_derived(path, where: str, base: Config, values: dict,
                   dt_cap: float | None = None) -> None:  # fmt: skip
    """A config built from `values` on `base` must be valid (a bound or a choice; with
    dt_cap, at the stable dt of apply_values)."""
    try:
        apply_values(base, values, dt_cap)
    except ConfigError as exc:
        raise _fail(path, f"{where}: {str(exc).split(': ', 1)[-1]}") from None


def _params(path, data: dict, base: Config, fixed_derived: dict,
            dt_cap: float | None) -> tuple[Param, ...]:  # fmt: skip
    table = _table(path, data, "params")
    if not table:
        raise _fail(path, "[params] is empty: name at least one parameter to search")
    fixed = _table(path, data, "set")
    for name in table:
        if name in fixed:
            raise _fail(path, f"'{name}' is both in [set] and in [params]")
    # a bound is checked with the searched derived keys at the middle of their bounds (a
    # narrow box needs fewer top-wall disks: top_wall_spacing decides how many)
    middles = {name: sum(entry["bounds"]) / 2 for name, entry in table.items()
               if name in DERIVED and _pair_of_numbers(entry)}  # fmt: skip
    return tuple(_param(path, name, entry, base, fixed_derived, middles, dt_cap)
                 for name, entry in table.items())  # fmt: skip


def _pair_of_numbers(entry) -> bool:
    """Whether a [params] entry has bounds = [low, high] of two numbers."""
    b = entry.get("bounds") if isinstance(entry, dict) else None
    return isinstance(b, list) and len(b) == 2 and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in b)  # fmt: skip


# ----------------------------------------------------------------------------- the rest


def _targets(path, data: dict) -> tuple[Target, ...]:
    table = _table(path, data, "targets")
    if not table:
        raise _fail(path, "[targets] is empty: name at least one statistic")
    targets = []
    for name, entry in table.items():
        if name not in STATISTICS:
            raise _fail(path, f"unknown statistic '{name}' (known: {', '.join(STATISTICS)})")
        if not isinstance(entry, dict) or set(entry) != set(TARGET_KEYS):
            raise _fail(path, f"[targets] '{name}' must be {{ value = ..., scale = ... }}")
        value = _number(path, f"[targets] '{name}' value", entry["value"])
        scale = _number(path, f"[targets] '{name}' scale", entry["scale"])
        log = name in LOG_STATISTICS
        if log and not value > 0:
            raise _fail(path, f"[targets] '{name}' value must be > 0 (compared in log space)")
        if not scale > (1 if log else 0):
            need = "a factor > 1 (log statistic)" if log else "> 0"
            raise _fail(path, f"[targets] '{name}' scale must be {need}, got {scale}")
        targets.append(Target(name, float(value), float(scale)))
    return tuple(targets)


def _protocol(path, data: dict, base: Config) -> dict:
    """[protocol] as Spec fields: shear, count, seeds, stable_dt, and load, shear_max and
    steady where given."""
    table = _table(path, data, "protocol", PROTOCOL_KEYS)
    if table.get("dt", "base") not in ("base", "stable"):
        raise _fail(path, "[protocol] 'dt' must be \"base\" or \"stable\"")
    for key in ("shear", "count"):
        if key not in table:
            raise _fail(path, f"[protocol] '{key}' is missing (tau_c)")
    shear = _number(path, "[protocol] 'shear'", table["shear"])
    count = _number(path, "[protocol] 'count'", table["count"])
    if shear < 0 or not count > 0:
        raise _fail(path, "[protocol] needs 'shear' >= 0 and 'count' > 0 (tau_c)")
    seeds = table.get("seeds", [base.seed])
    if not isinstance(seeds, list) or not seeds:
        raise _fail(path, "[protocol] 'seeds' must be a non-empty list of integers")
    seeds = [_number(path, "[protocol] 'seeds'", s, integer=True) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise _fail(path, "[protocol] 'seeds' repeat a value")
    out = {"shear": float(shear), "count": float(count), "seeds": tuple(seeds),
           "stable_dt": table.get("dt") == "stable"}  # fmt: skip
    for key in ("load", "shear_max"):
        if key in table:
            out[key] = float(_number(path, f"[protocol] '{key}'", table[key]))
            if not out[key] > 0:
                raise _fail(path, f"[protocol] '{key}' must be > 0, got {table[key]}")
    if "steady" in table:
        if not isinstance(table["steady"], bool):
            raise _fail(path, "[protocol] 'steady' must be true or false")
        out["steady"] = table["steady"]
    return out


def _search(path, data: dict, params: tuple[Param, ...]) -> dict:
    table = _table(path, data, "search", SEARCH_KEYS)
    out = {"trials": table.get("trials", 20), "sampler": table.get("sampler", "tpe"),
           "seed": table.get("seed", 1), "startup": table.get("startup", 10),
           "schedule": table.get("schedule", "ordered")}  # fmt: skip
    for key in ("trials", "seed", "startup"):
        _number(path, f"[search] '{key}'", out[key], integer=True)
    if out["trials"] < 1 or out["startup"] < 0:
        raise _fail(path, "[search] needs 'trials' >= 1 and 'startup' >= 0")
    if out["sampler"] not in SAMPLERS:
        raise _fail(path, f"[search] sampler '{out['sampler']}' unknown "
                          f"(choose from {', '.join(SAMPLERS)})")  # fmt: skip
    if out["schedule"] not in SCHEDULES:
        raise _fail(path, f"[search] schedule '{out['schedule']}' unknown "
                          f"(choose from {', '.join(SCHEDULES)})")  # fmt: skip
    if out["sampler"] == "cmaes":
        if len(params) < 2:
            raise _fail(path, "[search] sampler 'cmaes' needs at least two parameters")
        for p in params:
            if p.kind == "choice":
                raise _fail(path, f"[search] sampler 'cmaes' needs continuous parameters; "
                                  f"'{p.name}' is a list of choices")  # fmt: skip
    return out


def _detection(path, data: dict) -> tuple[SlipDetection, bool]:
    table = dict(_table(path, data, "detection"))
    scale = table.pop("scale_with_v_s", False)
    if not isinstance(scale, bool):
        raise _fail(path, "[detection] 'scale_with_v_s' must be true or false")
    try:
        return SlipDetection(**table), scale
    except TypeError as exc:
        raise _fail(path, f"[detection]: {exc}") from None
    except ValueError as exc:
        raise _fail(path, f"[detection] {exc}") from None


def load_spec(spec_toml) -> Spec:
    """A validated Spec from a SPEC.toml file (raises SpecError naming the key)."""
    path = Path(spec_toml)
    data = _read(path)
    base, fixed_derived = _base(path, data)
    protocol = _protocol(path, data, base)
    stable, seeds = protocol["stable_dt"], protocol["seeds"]
    # dt = "stable": a bound is checked at the dt its trial runs at (see apply_values)
    params = _params(path, data, base, fixed_derived, base.dt if stable else None)
    search = _search(path, data, params)
    detection, scale = _detection(path, data)
    spec = Spec(path=path, name=str(data.get("name", path.stem)), base=base,
                fixed_derived=fixed_derived, params=params, targets=_targets(path, data),
                detection=detection, scale_with_v_s=scale, **protocol, **search)  # fmt: skip
    for seed in seeds:  # the protocol itself must give a valid config
        try:
            trial_config(spec, {p.name: _middle(p) for p in params}, seed)
        except ConfigError as exc:
            raise _fail(path, f"[protocol]: {str(exc).split(': ', 1)[-1]}") from None
    return spec


def _middle(p: Param):
    if p.kind == "choice":
        return p.choices[0]
    mid = math.sqrt(p.low * p.high) if p.log else (p.low + p.high) / 2
    return round(mid) if p.kind == "int" else mid


def example_text() -> str:
    """The commented example spec printed by `stickslip calibrate --example`."""
    return resources.files("stickslip.calibrate").joinpath("example.toml").read_text()


# ----------------------------------------------------------------------------- trials


def resolve_value(param: Param, value, cfg: Config):
    """The config value of a proposal: itself, or (scale form) the multiplier times the
    key's value in ``cfg``, rounded for an integer key; top_wall_mass = 0 there means the
    sum of its disks' masses."""
    if not param.relative:
        return value
    reference = getattr(cfg, param.name)
    if param.name == "top_wall_mass" and reference == 0:
        reference = float(cfg.top_wall_particles)  # each wall disk is a small disk, mass m
    if reference == 0:
        raise ConfigError(f"'{param.name}': scale: the base value is 0, so a multiple of it "
                          "means nothing; use 'bounds'")  # fmt: skip
    return round(value * reference) if _field_type(param.name) == "int" else value * reference


def apply_values(cfg: Config, values: Mapping, dt_cap: float | None = None) -> Config:
    """``cfg`` with config keys and derived keys (top_wall_spacing: top_wall_particles =
    round(box_width / spacing), with the new box_width) applied at once (wall_coupling
    is 0 on a rigid wall: a searched coupling applies to flexible walls only); with dt_cap (a
    spec's dt = "stable"), dt = min(dt_cap, config.stable_dt of the result), so the
    values are checked at the dt they run at. ConfigError if the result is invalid."""
    plain = {k: v for k, v in values.items() if k not in DERIVED}
    if plain.get("top_wall", cfg.top_wall) == "rigid" and "wall_coupling" in plain:
        plain["wall_coupling"] = 0.0  # bonds a flexible wall's disks: none on a rigid one
    if "top_wall_spacing" in values:
        width = plain.get("box_width", cfg.box_width)
        plain["top_wall_particles"] = max(1, round(width / values["top_wall_spacing"]))
    if dt_cap is not None:
        plain["dt"] = min(dt_cap, _stable_dt_with(cfg, plain))
    return from_dict(plain, cfg, source="trial")


def _stable_dt_with(cfg: Config, plain: dict) -> float:
    """config.stable_dt of ``cfg`` with the config keys ``plain`` (whatever its dt); inf
    if a key is unknown or a value of the wrong type (from_dict then names it)."""
    try:
        return stable_dt(Config.unchecked(**(cfg.to_dict() | plain)))
    except ConfigError:
        return math.inf


def trial_config(spec: Spec, proposal: Mapping, seed: int) -> Config:
    """The config of one run of a trial: the base with [set], the proposal's plain and
    derived values, then its scale-form values (relative to the config so far), then the
    protocol (with dt = "stable", dt = min(base dt, the largest dt the integrator is
    stable at with the trial's damping); prepare_steps = shear_time / dt, no discard,
    samples = count / (dt sample_every), one stored frame, threads = 1, the seed).
    ConfigError if the combination is invalid."""
    by_name = {p.name: p for p in spec.params}
    direct = {k: v for k, v in proposal.items() if not by_name[k].relative}
    dt_cap = spec.base.dt if spec.stable_dt else None  # the stable dt of each step's values
    cfg = apply_values(spec.base, spec.fixed_derived | direct, dt_cap)
    scaled = {k: resolve_value(by_name[k], v, cfg) for k, v in proposal.items()
              if by_name[k].relative}  # fmt: skip
    cfg = apply_values(cfg, scaled, dt_cap)
    samples = max(1, round(spec.count / (cfg.dt * cfg.sample_every)))
    return cfg.replace(prepare_steps=round(shear_time(spec, cfg) / cfg.dt), discard_steps=0,
                       samples=samples, frame_every=samples, threads=1, seed=seed)  # fmt: skip


def loading_time(spec: Spec, cfg: Config) -> float:
    """spec.load times the tau_c a fresh spring takes to load to the steady stick-slip
    force, LOAD_FRICTION x wall_load / (k_s v_s); 0 without `load` (or a spring)."""
    if spec.load <= 0 or cfg.k_s * cfg.v_s <= 0:
        return 0.0
    return spec.load * LOAD_FRICTION * wall_load(cfg) / (cfg.k_s * cfg.v_s)


def shear_time(spec: Spec, cfg: Config) -> float:
    """tau_c a trial shears before counting: the spec's shear, or `loading_time` if
    longer, but at most shear_max."""
    return max(spec.shear, min(spec.shear_max, loading_time(spec, cfg)))


def unloaded(spec: Spec, cfg: Config) -> bool:
    """Whether shear_max cut a trial's shear short of its `loading_time`."""
    return loading_time(spec, cfg) > spec.shear_max


def detection_for(spec: Spec, cfg: Config) -> SlipDetection:
    """The slip detection of a trial's run: the spec's, v*_f scaled with its v_s when
    the spec says so (scale_with_v_s; PAPER_V_S)."""
    if not spec.scale_with_v_s:
        return spec.detection
    return dataclasses.replace(spec.detection,
                               v_rough=spec.detection.v_rough * cfg.v_s / PAPER_V_S)  # fmt: skip


def counted_time(cfg: Config) -> float:
    """tau_c of production a config records (the counting window of a trial)."""
    return cfg.samples * cfg.sample_every * cfg.dt
