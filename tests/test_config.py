"""The config's TOML form: a Config written to TOML and read back is the same, every
field; the largest stable dt the checks accept."""

import dataclasses
import math
import tomllib

import pytest

from stickslip.dem.step import WALL_MASS
from stickslip.dem.system import System
from stickslip.model.config import (
    GROUPS,
    Config,
    from_dict,
    load,
    load_preset,
    stable_dt,
    top_wall_mass,
    wall_load,
)
from stickslip.model.errors import ConfigError

# every field away from its default (a field the TOML dropped would come back as the
# default), floats with all 17 digits in use, each of the other string choices
CHANGED = dict(
    n_particles=61, large_fraction=0.3, large_diameter=1.3, box_width=9.1,
    top_wall_particles=8, top_wall_mass=3.7, wall_rotation="free", seed=12345,
    k_n=math.pi**2 / 1.9, k_t_over_k_n=5 / 7, restitution=0.55, damping="kondic",
    gamma_t_over_gamma_n=0.4, coulomb_rescale="spring_dashpot", mu=0.6, mu_wall=1.5,
    pressure=0.0225, k_s=math.pi**2 / 2 / 333, v_s=1.7e-3, dt=0.01, integrator="verlet",
    skin=0.15, threads=2, relax_ratio=3e-4, relax_max_steps=12_000, relax_wall_speed=0.04,
    prepare_steps=700,
    discard_steps=70, samples=321, sample_every=7, frame_every=3, checkpoint_every=11,
    snapshot_every=5,
    max_overlap=0.2, preparation="frictionless", pressure_reading="k_n_per_d",
    top_wall="flexible", wall_coupling=0.3 * math.pi,
)  # fmt: skip


def test_the_changed_config_changes_every_field():
    default = Config()
    assert set(CHANGED) == {f.name for f in dataclasses.fields(Config)}
    for name, value in CHANGED.items():
        assert value != getattr(default, name), name


@pytest.mark.parametrize("cfg", [Config(), Config(**CHANGED), load_preset("demo"),
                                 load_preset("paper")], ids=["default", "changed", "demo",
                                                             "paper"])  # fmt: skip
def test_toml_round_trip_keeps_every_field_and_its_type(cfg, tmp_path):
    text = cfg.to_toml()
    back = from_dict(tomllib.loads(text))
    assert back == cfg
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    assert load(path) == cfg  # the same through a config file
    for f in dataclasses.fields(Config):
        a, b = getattr(cfg, f.name), getattr(back, f.name)
        assert type(a) is type(b) and a == b, f.name  # 2 stays an int, 2.0 a float
    assert back.to_toml() == text  # and the TOML is stable


def test_toml_groups_every_key_in_its_table():
    data = tomllib.loads(Config(**CHANGED).to_toml())
    assert set(data) == set(GROUPS)
    for group, keys in GROUPS.items():
        assert set(data[group]) == set(keys), group
        for key in keys:
            assert data[group][key] == CHANGED[key], key


@pytest.mark.parametrize("changes", [dict(restitution=0.1), dict(restitution=0.1, damping="kondic"),
                                     dict(restitution=0.2, wall_rotation="free"),
                                     dict(restitution=0.05, integrator="verlet", dt=0.01)],
                         ids=["clipped", "kondic", "free-wall", "verlet"])  # fmt: skip
def test_stable_dt_is_the_largest_dt_the_damping_check_accepts(changes):
    """stable_dt(cfg) passes the integrator's damping check, 1.01 times it does not (the
    message names it), whatever dt cfg has: e = 0.1 with Gear needs dt <= 0.00853."""
    cfg = Config.unchecked(**changes)
    limit = stable_dt(cfg)
    assert 0 < limit < 0.1  # below a tenth of the collision time: this check decides
    assert Config(**(changes | {"dt": limit})).dt == limit
    assert stable_dt(cfg.replace(dt=limit)) == limit
    refused = rf"'dt' = {1.01 * limit!r} is too large for integrator '{cfg.integrator}' with this"
    with pytest.raises(ConfigError, match=refused) as err:
        Config(**(changes | {"dt": 1.01 * limit}))
    assert f"needs dt <= {limit:.3g} (docs/physics.md" in str(err.value)
    if changes == dict(restitution=0.1):
        assert limit == pytest.approx(0.00853, rel=1e-3)


def test_default_dt_is_stable_and_damping_none_is_unbounded():
    assert stable_dt(Config()) >= Config().dt
    assert stable_dt(Config()) == pytest.approx(0.042, rel=0.02)  # docs/physics.md: a margin of 2
    assert stable_dt(Config(damping="none")) == math.inf


def test_relax_wall_speed_is_refused_below_half_the_integrators_bound():
    """The wall's drag p Lx / v damps its velocity at p Lx / (v m_w): with Gear that rate
    times dt may be half the 0.30 bound, so the paper cell (p Lx = 0.7, m_w = 32 disks of
    mass 1, dt = 0.02) needs v >= 0.7 * 0.02 / (0.15 * 32) = 2.917e-3 d/tau_c, and
    stable_dt is the largest dt both checks accept; a negative speed is refused too."""
    assert top_wall_mass(Config()) == System.from_config(Config(n_particles=200, box_width=35.0)
                                                         ).drive[WALL_MASS] == 32.0  # fmt: skip
    assert Config(relax_wall_speed=2.92e-3).relax_wall_speed == 2.92e-3
    with pytest.raises(ConfigError, match=r"'relax_wall_speed' = 0.0029 is too small .* "
                                          r"use >= 0.00292$"):  # fmt: skip
        Config(relax_wall_speed=2.9e-3)
    lighter = dict(top_wall_mass=3.2, relax_wall_speed=2.9e-2)  # a tenth of the mass
    with pytest.raises(ConfigError, match=r"use >= 0.0292$"):
        Config(**lighter)
    assert Config(**(lighter | {"integrator": "verlet"})).integrator == "verlet"  # c dt < 1
    slow = Config.unchecked(relax_wall_speed=2e-3)
    limit = stable_dt(slow)
    assert limit == pytest.approx(0.5 * 0.30 * 32 * 2e-3 / 0.7) and limit < stable_dt(Config())
    assert Config(relax_wall_speed=2e-3, dt=limit).dt == limit
    with pytest.raises(ConfigError, match="'relax_wall_speed' = 0.002 is too small"):
        Config(relax_wall_speed=2e-3, dt=1.01 * limit)
    with pytest.raises(ConfigError, match=r"'relax_wall_speed' = -1.0 must be >= 0"):
        Config(relax_wall_speed=-1.0)


def test_a_top_wall_too_light_for_the_integrator_is_refused_naming_its_bound():
    """A wall disk's share of the wall's mass, m_w = M / 32, is damped by its contact's
    dashpot gamma_n m_i (the large disk's, 1.418 with e = 0.5) at gamma_n m_i / m_w; Gear
    needs that times dt <= 0.30, so the paper cell at dt = 0.02 needs M >= 32 x 0.02 x
    1.418 / 0.30 = 3.025: a wall a tenth of its disks' mass (3.2) is accepted, one just
    below the bound refused in one line naming 'top_wall_mass', the largest stable dt
    and the lightest stable mass; Verlet (bound 2.0) takes it; stable_dt is the wall's
    bound where that is the smaller."""
    from stickslip.dem.damping import clipped_damping_ratio

    cfg = Config()
    large = cfg.large_diameter**2
    dashpot = 2 * clipped_damping_ratio(0.5) * math.sqrt(cfg.k_n / large) * large
    lightest = 32 * 0.02 * dashpot / 0.30
    assert lightest == pytest.approx(3.025, abs=1e-3)
    assert Config(top_wall_mass=3.2).top_wall_mass == 3.2
    assert Config(top_wall_mass=1.001 * lightest).top_wall_mass == 1.001 * lightest
    with pytest.raises(ConfigError) as err:
        Config(top_wall_mass=0.999 * lightest)
    message = str(err.value)
    assert message.startswith(f"config: 'top_wall_mass' = {0.999 * lightest!r} is too light")
    assert "needs dt <= 0.0199 (docs/physics.md" in message
    assert "use top_wall_mass >= 3.03 or integrator = 'verlet'" in message
    assert "\n" not in message
    assert Config(top_wall_mass=0.999 * lightest, integrator="verlet").integrator == "verlet"
    half = Config.unchecked(top_wall_mass=lightest / 2)  # bound halves: dt <= 0.01
    assert stable_dt(half) == pytest.approx(0.01, rel=1e-9) and stable_dt(half) < stable_dt(cfg)
    assert Config(top_wall_mass=lightest / 2, dt=stable_dt(half)).dt == stable_dt(half)
    with pytest.raises(ConfigError, match=r"'top_wall_mass' = 1.51\d* is too light .* needs dt"):
        Config(top_wall_mass=lightest / 2, dt=1.01 * stable_dt(half))
    assert stable_dt(Config(damping="none", top_wall_mass=0.01)) == math.inf  # no dashpot


def test_the_three_readings_of_the_pressure_load_the_wall_as_documented():
    """p per unit length (p Lx), p as the total, p in units of k_n per d (p k_n Lx); the
    engine pushes the wall down by that load, and a bad reading is refused by name."""
    cfg = Config(n_particles=60, box_width=8.0, top_wall_particles=7, pressure=0.02)
    loads = {r: wall_load(cfg.replace(pressure_reading=r)) for r in
             ("per_length", "total", "k_n_per_d")}  # fmt: skip
    assert loads == {"per_length": 0.02 * 8.0, "total": 0.02,
                     "k_n_per_d": 0.02 * cfg.k_n * 8.0}  # fmt: skip
    for reading, force in loads.items():
        system = System.from_config(cfg.replace(pressure_reading=reading))
        assert system.drive[0] == force  # the force the step kernel applies
    bad = "'pressure_reading' = 'per area' must be one of 'per_length'"
    with pytest.raises(ConfigError, match=bad):
        Config(pressure_reading="per area")
