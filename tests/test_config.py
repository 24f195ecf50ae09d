"""The config's TOML form: a Config written to TOML and read back is the same, every field."""

import dataclasses
import math
import tomllib

import pytest

from stickslip.config import GROUPS, Config, from_dict, load, load_preset

# every field away from its default (a field the TOML dropped would come back as the
# default), floats with all 17 digits in use, each of the other string choices
CHANGED = dict(
    n_particles=61, large_fraction=0.3, large_diameter=1.3, box_width=9.1,
    top_wall_particles=8, top_wall_mass=3.7, wall_rotation="free", seed=12345,
    k_n=math.pi**2 / 1.9, k_t_over_k_n=5 / 7, restitution=0.55, damping="kondic",
    gamma_t_over_gamma_n=0.4, coulomb_rescale="spring_dashpot", mu=0.6, mu_wall=1.5,
    pressure=0.0225, k_s=math.pi**2 / 2 / 333, v_s=1.7e-3, dt=0.01, integrator="verlet",
    skin=0.15, threads=2, relax_ratio=3e-4, relax_max_steps=12_000, prepare_steps=700,
    discard_steps=70, samples=321, sample_every=7, frame_every=3, checkpoint_every=11,
    max_overlap=0.2, preparation="frictionless",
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
