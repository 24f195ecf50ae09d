"""The LAMMPS backend: the same contact law, the same drive, a run file the analysis reads."""

import sys

import numpy as np
import pytest

from stickslip.backends import lammps as backend
from stickslip.dem.system import System
from stickslip.forecast.measuring import strided_measures
from stickslip.info import describe
from stickslip.model.config import Config, load, load_preset
from stickslip.model.errors import StickslipError
from stickslip.model.frame import TOP
from stickslip.simulate.run import engine_class, simulate
from stickslip.store import open_run

needs_lammps = pytest.mark.skipif(
    not backend.available(), reason="LAMMPS not installed (pip install 'stickslip[lammps]')"
)


@pytest.fixture(scope="module")
def bed():
    """The demo cell compressed by our engine, with random velocities and spins."""
    cfg = load("demo").replace(threads=1)
    system = System.from_config(cfg)
    system.advance(6000)
    rng = np.random.default_rng(7)
    n = system.cell.n_system
    velocities, omega = system.velocities, system.omega
    velocities[:n] = rng.normal(0.0, 0.02, (n, 2))
    omega[:n] = rng.normal(0.0, 0.05, n)
    return cfg, system.positions, system.cell.radii, system.cell.kind, velocities, omega


def both_engines(cfg, positions, radii, kind, velocities, omega):
    args = (cfg, positions, radii, kind)
    return (System(*args, velocities=velocities, omega=omega),
            backend.LammpsSystem(*args, velocities=velocities, omega=omega))  # fmt: skip


def zero_history_law(cfg, *state):
    """Our contact law (dem.contact) on a state with zero histories and no history
    increment: the contacts our engine evaluates there without the tangential spring
    (k_t = 0 leaves F_t = -gamma_t m_eff v_t, clipped at the Coulomb limit, and F_n as it is)."""
    return System(cfg.replace(k_t_over_k_n=0.0), *state[:3], velocities=state[3],
                  omega=state[4]).contacts()  # fmt: skip


@needs_lammps
@pytest.mark.parametrize("damping", ["clipped", "kondic", "exact"])
def test_contact_forces_at_step_0_equal_ours(bed, damping):
    cfg, *state = bed
    # a heavy top wall: LAMMPS's dashpot uses m_i M / (m_i + M) for it, ours m_i
    ours, theirs = both_engines(cfg.replace(damping=damping, top_wall_mass=1e12), *state)
    a, b = ours.frame().contacts, theirs.frame().contacts
    np.testing.assert_array_equal(a.i, b.i)
    np.testing.assert_array_equal(a.j, b.j)
    assert b.is_wall.sum() > 5 and len(b) > 200
    np.testing.assert_allclose(b.fn, a.fn, rtol=1e-10, atol=1e-14)
    # tangential: LAMMPS's step 0 adds nothing to the (zero) history, ours adds v_t dt,
    # so compare with our law at zero history; where the dashpot alone exceeds mu F_n,
    # LAMMPS sets F_t = 0 for a zero history, our law puts F_t on the Coulomb limit
    law = zero_history_law(cfg.replace(damping=damping, top_wall_mass=1e12), *state)
    np.testing.assert_array_equal(law.i, b.i)
    np.testing.assert_array_equal(law.j, b.j)
    np.testing.assert_array_equal(law.fn, a.fn)  # the normal force knows nothing of k_t
    fn0, ft0 = law.fn, law.ft
    mu = np.where(b.is_wall, cfg.mu_wall, cfg.mu)
    at_limit = np.abs(ft0) == mu * fn0
    assert 10 < at_limit.sum() < len(b) - 10
    np.testing.assert_allclose(b.ft[~at_limit], ft0[~at_limit], rtol=1e-10, atol=1e-14)
    assert np.all(np.abs(b.ft[at_limit]) <= 1e-12 * np.maximum(b.fn[at_limit], 1e-300))


@needs_lammps
def test_a_drag_or_no_friction_set_on_a_made_system_is_refused(bed):
    cfg, *state = bed
    system = backend.LammpsSystem(cfg, *state)
    system.wall_drag = 0.0  # none: what the protocol sets while shearing
    assert system.wall_drag == 0.0
    with pytest.raises(StickslipError, match="wall_drag = 1.5 is not supported by --engine"):
        system.wall_drag = 1.5
    with pytest.raises(StickslipError, match="preparation = 'frictionless' is not supported"):
        system.set_friction(False)
    system.set_friction(True)  # friction as configured: accepted
    system.close()


@needs_lammps
def test_both_engines_satisfy_the_engine_protocol(bed):
    """The run protocol calls either without asking which: ours also checkpoints and
    records in place, LAMMPS does neither, and each says so through its flags."""
    from stickslip.model.engine import CheckpointingEngine, Engine, RecordingEngine

    ours, theirs = both_engines(*bed)
    try:
        assert isinstance(ours, RecordingEngine) and isinstance(theirs, Engine)
        assert (ours.can_checkpoint, ours.records_in_place) == (True, True)
        assert (theirs.can_checkpoint, theirs.records_in_place) == (False, False)
        assert not isinstance(theirs, CheckpointingEngine)
        assert ours.is_root and theirs.is_root  # one process: each is its own root
        assert ours.version != theirs.version and theirs.version.startswith("lammps ")
        # the protocol picks the class by --engine and asks it what config it runs
        assert engine_class("stickslip") is type(ours) and engine_class("lammps") is type(theirs)
        cfg = load_preset("demo")
        assert ours.config_for(cfg) is cfg
        assert (theirs.config_for(cfg).frame_every, theirs.config_for(cfg).integrator) == (
            1, "verlet")  # fmt: skip
        with pytest.raises(StickslipError, match="unknown engine 'nope' .*stickslip, lammps"):
            engine_class("nope")
    finally:
        theirs.close()


@needs_lammps
def test_stored_contacts_are_the_forces_lammps_applied(bed):
    cfg, *state = bed
    system = backend.LammpsSystem(cfg, *state)
    system.attach_spring()
    system.drive_speed = 0.05  # stretch the spring within the test
    system.advance(40)
    system.advance(60)
    frame = system.frame()
    c, pos = frame.contacts, frame.positions
    d = pos[c.i] - pos[c.j]
    d[:, 0] -= cfg.box_width * np.round(d[:, 0] / cfg.box_width)
    n = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    on_i = c.fn[:, None] * n + c.ft[:, None] * np.column_stack([-n[:, 1], n[:, 0]])
    total = np.zeros_like(pos)
    np.add.at(total, c.i, on_i)
    np.add.at(total, c.j, -on_i)
    applied, n = system.system_forces, system.cell.n_system
    assert applied.shape == (n, 2)
    scale = np.abs(applied).max()
    np.testing.assert_allclose(total[:n], applied, atol=1e-12 * scale)
    wall, top = frame.wall, system.cell.kind == TOP
    assert wall.anchor - wall.x > 1e-3  # the spring pulls
    force_x = total[top, 0].sum() + cfg.k_s * (wall.anchor - wall.x)
    force_y = total[top, 1].sum() - cfg.pressure * cfg.box_width
    mass = system.cell.masses[top].sum()
    np.testing.assert_allclose([wall.ax, wall.ay], np.array([force_x, force_y]) / mass, rtol=1e-9)


@needs_lammps
def test_sampling_changes_the_trajectory_at_round_off_only(bed):
    cfg, *state = bed
    a, b = (backend.LammpsSystem(cfg, *state) for _ in range(2))
    a.advance(90)
    for _ in range(3):
        b.advance(30)
        b.frame()
        b.energies()
    fa, fb = a.frame(), b.frame()
    # pair granular's single() (behind compute pair/local) re-applies the Coulomb rescale to
    # the history of sliding contacts: a round-off change, nothing more
    np.testing.assert_allclose(fb.positions, fa.positions, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(fa.contacts.j, fb.contacts.j)
    np.testing.assert_allclose(fb.contacts.ft, fa.contacts.ft, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fb.wall.spring_force, fa.wall.spring_force, rtol=1e-12)


@needs_lammps
def test_demo_run_file_reads_like_ours(tmp_path):
    from stickslip.analysis.runs import measure_windows, run_events
    from stickslip.measures.pipeline import measure_table

    short = dict(prepare_steps=3000, discard_steps=500, samples=400)  # relax as the preset
    cfg = load("demo").replace(threads=1, **short)
    path = simulate(cfg, tmp_path / "run.h5", progress=False, engine="lammps")
    with open_run(path) as run:
        assert run.versions["engine"].startswith("lammps 20")
        assert run.frame_every == 1 and run.n_frames == run.n_samples == 400
        assert [p["name"] for p in run.phases] == ["relax", "prepare", "discard", "production"]
        wall, steps = run.wall, run.wall["step"]
        assert np.all(np.diff(steps) == 10)
        travel = cfg.v_s * cfg.dt * (steps[-1] - steps[0])
        np.testing.assert_allclose(wall["anchor"][-1] - wall["anchor"][0], travel, rtol=1e-9)
        assert np.ptp(wall["x"]) > 1e-3 and np.ptp(wall["y"]) > 1e-4  # the wall moves
        assert wall["spring_force"][-1] > wall["spring_force"][0] + 0.5 * cfg.k_s * travel
        frame = run.frame(-1)
        assert len(frame.contacts) > 300 and frame.contacts.is_wall.any()
        full = measure_table(run.cell, run.frames())
    assert len(run_events(path).table.columns) > 0
    table = measure_windows(path, onsets=[300], window=20)
    rows = list(range(280, 301))
    assert table.dropna(subset=["Z"]).index.tolist() == rows
    np.testing.assert_array_equal(table.loc[rows].to_numpy(), full.loc[rows].to_numpy())
    assert "engine     lammps" in describe(path)
    strided = strided_measures(path, 50)  # the forecast's table, from the stored frames
    np.testing.assert_array_equal(strided["W2B0"], full.loc[strided["sample"], "W2B0"])
    for engine, says in (("lammps", "cannot resume a run"), ("stickslip", "cannot be resumed")):
        with pytest.raises(StickslipError, match=says):
            simulate(cfg, path, resume=True, progress=False, engine=engine)
    with pytest.raises(StickslipError, match="wall_rotation"):
        backend.LammpsSystem.from_config(cfg.replace(wall_rotation="free"))
    for key, value in (("relax_wall_speed", 0.05), ("preparation", "frictionless"),
                       ("top_wall", "flexible")):
        with pytest.raises(StickslipError, match=f"{key} = .* is not supported by --engine"):
            simulate(cfg.replace(**{key: value}), tmp_path / "refused.h5", progress=False,
                     engine="lammps")  # fmt: skip
        assert not (tmp_path / "refused.h5").exists()  # refused before the file is made


def test_missing_lammps_says_how_to_install(monkeypatch):
    backend.load_lammps.cache_clear()
    monkeypatch.setitem(sys.modules, "lammps", None)  # import lammps raises ImportError
    try:
        with pytest.raises(StickslipError, match=r"pip install 'stickslip\[lammps\]'"):
            backend.load_lammps()
        assert not backend.available()
    finally:
        backend.load_lammps.cache_clear()


def test_overdamped_clipped_dashpot_is_refused_for_lammps():
    from stickslip.backends.lammps import pair_commands

    assert "coeff_restitution" in pair_commands(Config(restitution=0.2, dt=0.008))[1]
    with pytest.raises(StickslipError, match="overdamped"):
        pair_commands(Config(restitution=0.1, dt=0.008))  # zeta = 1.24
