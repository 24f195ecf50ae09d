"""A flexible top wall (top_wall = "flexible"): each disk its own body with an equal share
of the wall's mass, spring and load, bonded to its neighbours (wall_coupling)."""

import math

import numpy as np
import pytest

from stickslip.cli import main
from stickslip.dem.system import System
from stickslip.measures.pipeline import measure_table
from stickslip.model.config import Config
from stickslip.model.errors import ConfigError
from stickslip.model.frame import SYSTEM, TOP
from stickslip.simulate.replay import replay
from stickslip.simulate.run import simulate
from stickslip.store import open_run

LX, WALL = 8.0, 8  # a spacing of 1 d; an even ring has the alternating (zone-edge) mode


def free_wall(velocities=None, **changes) -> System:
    """One system disk on the floor and the wall's disks far above it (no contact)."""
    cfg = Config(box_width=LX, top_wall_particles=WALL, threads=1, top_wall_mass=4.0,
                 **changes)  # fmt: skip
    top = np.column_stack([(np.arange(WALL) + 0.5) * LX / WALL, np.full(WALL, 40.0)])
    positions = np.vstack([[[1.0, 1.0]], top])
    kind = [SYSTEM] + [TOP] * WALL
    return System(cfg, positions, [0.5] * (WALL + 1), kind, velocities=velocities)


def test_a_flexible_wall_under_equal_forces_moves_as_the_rigid_one():
    """Load, spring and drive shared equally and no contact: every disk of a flexible
    wall feels the rigid wall's acceleration, so it follows the rigid trajectory to
    round-off (bonds or not: the disks never move apart)."""
    walls = {}
    for kind, coupling in (("rigid", 0.0), ("flexible", 0.0), ("flexible", 0.5)):
        s = free_wall(top_wall=kind, wall_coupling=coupling, pressure=0.005, k_s=0.05)
        s.attach_spring(stretch=0.3)
        s.drive_speed = 0.01
        s.advance(3000)
        walls[kind, coupling] = s
    rigid = walls["rigid", 0.0]
    for key in (("flexible", 0.0), ("flexible", 0.5)):
        s = walls[key]
        for field in ("x", "y", "vx", "vy", "ax", "ay", "spring_force", "anchor"):
            assert getattr(s.wall, field) == pytest.approx(getattr(rigid.wall, field),
                                                           rel=1e-12, abs=1e-15)  # fmt: skip
        np.testing.assert_allclose(s.positions, rigid.positions, rtol=1e-12)
    assert rigid.wall.vx > 0.005 and rigid.wall.y < 40.0 - 1.0  # it moved


def test_the_bonds_ring_at_the_chain_frequency():
    """Disks started in the alternating mode (v_y = +-v0, no load, no spring) oscillate at
    omega = 2 sqrt(k_c / m_w), m_w = M / n: y_w = +-(v0 / omega) sin(omega t); the wall's
    mean stays put (the bonds' forces cancel). dt = 0.002: Gear starts with zero third
    and fourth derivatives, an amplitude error of about (omega dt)^2 / 12 (3e-7 here)."""
    k_c, v0 = 0.1, 1e-3
    sign = np.where(np.arange(WALL) % 2 == 0, 1.0, -1.0)
    velocities = np.zeros((WALL + 1, 2))
    velocities[1:, 1] = v0 * sign
    s = free_wall(velocities, top_wall="flexible", wall_coupling=k_c, pressure=0.0, k_s=0.0,
                  dt=0.002)  # fmt: skip
    omega = 2 * math.sqrt(k_c / (4.0 / WALL))
    steps = round(0.25 * 2 * math.pi / omega / s.cfg.dt)  # about a quarter period
    s.advance(steps)
    t = steps * s.cfg.dt
    y = s.positions[1:, 1] - 40.0
    np.testing.assert_allclose(y, sign * v0 / omega * math.sin(omega * t), rtol=1e-6)
    assert abs(s.wall.y - 40.0) < 1e-14 and abs(s.wall.vy) < 1e-15


def test_bonds_are_refused_on_a_rigid_wall_and_past_their_stability_bound():
    with pytest.raises(ConfigError, match="'wall_coupling' = 1.0 bonds the disks of a "
                                          "flexible wall only"):  # fmt: skip
        Config(wall_coupling=1.0)
    # m_w = 1 (32 disks of mass 1): dt <= 0.1 pi sqrt(1 / (4 k_c)), 0.0157 at k_c = 100
    with pytest.raises(ConfigError, match=r"'wall_coupling' = 100.0 is too stiff for dt = "
                                          r"0.02: .* needs dt <= 0.0157"):  # fmt: skip
        Config(top_wall="flexible", wall_coupling=100.0)
    with pytest.raises(ConfigError, match="'top_wall' = 'soft' must be one of 'rigid', "
                                          "'flexible'"):  # fmt: skip
        Config(top_wall="soft")
    Config(top_wall="flexible", wall_coupling=60.0)  # within the bound


TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, prepare_steps=300, discard_steps=100, samples=60,
            checkpoint_every=20, threads=1, top_wall="flexible", wall_coupling=0.2)  # fmt: skip


def test_a_flexible_walls_run_records_its_means_replays_and_measures(tmp_path, capsys):
    """The wall series are the means over its disks (x: of each disk's x less its rest
    offset); its frames replay bit for bit; info, measures and report read its file."""
    path = simulate(Config(**TINY), tmp_path / "run.h5", progress=False)
    with open_run(path) as run:
        top = np.flatnonzero(run.cell.kind == TOP)
        offsets = (np.arange(top.size) + 0.5) * LX / top.size
        frames = [run.frame(k) for k in range(20, 30)]
        for f in frames:
            x, y = f.positions[top, 0], f.positions[top, 1]
            assert np.ptp(y) > 1e-6  # the disks do not share one y
            assert f.wall.y == pytest.approx(y.mean(), abs=1e-12)
            body = x - offsets  # each disk's view of the wall's x, to the period
            body -= LX * np.round((body - f.wall.x + offsets[0]) / LX)
            assert f.wall.x == pytest.approx(body.mean() + offsets[0], abs=1e-10)
            stretch = f.wall.anchor - f.wall.x
            assert f.wall.spring_force == pytest.approx(Config(**TINY).k_s * stretch)
        cell = run.cell
    for old, new in zip(frames, replay(path, 20, 30), strict=True):
        np.testing.assert_array_equal(old.positions, new.positions)
        np.testing.assert_array_equal(old.contacts.fn, new.contacts.fn)
        assert old.wall == new.wall
    table = measure_table(cell, frames)
    assert len(table) == 10 and np.all(np.isfinite(table["Z"]))
    capsys.readouterr()
    assert main(["info", str(path)]) == 0
    assert "top wall   flexible, M = its disks' masses, bonds k_c = 0.2" in capsys.readouterr().out
    assert main(["measures", str(path), "-o", str(tmp_path / "m.csv"), "-q"]) == 0
    assert main(["report", str(path), "-q", "--no-animation"]) == 0
    assert (tmp_path / "run-report" / "index.html").exists()


def test_a_flexible_wall_restores_bit_for_bit():
    cfg = Config(**(TINY | {"samples": 0}))
    a = System.from_config(cfg)
    a.advance(700)
    b = System.from_config(cfg)
    b.restore(a.state())
    a.advance(500)
    b.advance(500)
    np.testing.assert_array_equal(a.gw, b.gw)
    np.testing.assert_array_equal(a.g, b.g)
    assert a.gw.shape == (5, 7, 2) and np.ptp(a.gw[0, :, 1]) > 0  # its disks move apart
