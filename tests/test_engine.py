"""Physics of the DEM engine against analytic cases and conservation laws."""

import math
import os

import numba
import numpy as np
import pytest

from stickslip.dem.damping import gamma_coefficients
from stickslip.dem.neighbors import MAX_HALF_NEIGHBORS
from stickslip.dem.packing import random_placement
from stickslip.dem.system import System
from stickslip.dem.threads import usable_cores
from stickslip.model.config import Config, collision_time, relax_drag
from stickslip.model.errors import ConfigError, InstabilityError, StickslipError
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

LX = 20.0
WALL = 16  # top-wall disks for a box LX wide: a spacing of 1.25 d


def pair_system(x, v, omega=(0.0, 0.0), radii=(0.5, 0.5), kinds=(SYSTEM, SYSTEM), *,
                checked=True, **cfg):  # fmt: skip
    """Disks at x with velocities v; ``checked=False`` skips the config's physical checks."""
    make = Config if checked else Config.unchecked
    cfg = make(box_width=LX, top_wall_particles=WALL, threads=1, **cfg)
    return System(
        cfg,
        np.asarray(x, float),
        np.asarray(radii),
        np.asarray(kinds),
        velocities=np.asarray(v, float),
        omega=np.asarray(omega),
    )


def clipped_dashpot(k, m, gamma, v0):
    """Restitution and overlap duration of a linear spring-dashpot whose force is clipped
    at zero: analytic solution of m x'' = -k x - gamma m x' until k x + gamma m x' = 0,
    then free flight until the overlap x returns to 0."""
    w0, beta = math.sqrt(k / m), gamma / 2
    w = math.sqrt(w0**2 - beta**2)
    t_f = (math.pi - math.atan2(2 * beta * w, w0**2 - 2 * beta**2)) / w
    x = v0 / w * math.exp(-beta * t_f) * math.sin(w * t_f)
    xdot = v0 * math.exp(-beta * t_f) * (math.cos(w * t_f) - beta / w * math.sin(w * t_f))
    return -xdot / v0, t_f + x / -xdot


def collide(damping, radii=(0.5, 0.5), dt=1e-3):
    v0 = 0.1
    s = pair_system(
        [[5.0, 5.0], [5.02 + sum(radii), 5.0]],
        [[v0, 0.0], [-v0, 0.0]],
        radii=radii,
        damping=damping,
        dt=dt,
    )
    steps_in_contact = 0
    for _ in range(4000):
        s.advance(1)
        steps_in_contact += len(s.contacts()) > 0
    v = s.velocities
    return (v[0, 0] - v[1, 0]) / (-2 * v0), steps_in_contact * dt, s


@pytest.mark.parametrize("damping", ["clipped", "kondic", "exact"])
@pytest.mark.parametrize("radii", [(0.5, 0.5), (0.5, 0.625)])
def test_binary_collision_restitution_and_duration(damping, radii):
    e, duration, s = collide(damping, radii)
    m = (2 * np.asarray(radii)) ** 2
    m_eff = m[0] * m[1] / m.sum()
    k = s.cfg.k_n
    g0, g1 = gamma_coefficients(s.cfg.damping, s.cfg.restitution, collision_time(s.cfg))
    e_exact, t_exact = clipped_dashpot(k, m_eff, g0 + g1 * math.sqrt(k / m_eff), 0.2)
    assert e == pytest.approx(e_exact, rel=1e-2)
    assert duration == pytest.approx(t_exact, rel=1e-2)


@pytest.mark.parametrize("radii", [(0.5, 0.5), (0.5, 0.625)])
def test_kondic_damping_is_two_ln_e_over_tau_c(radii):
    """One gamma_n = -2 ln(e) / tau_c for every pair, whatever its effective mass."""
    cfg = Config(box_width=LX, top_wall_particles=WALL, threads=1, damping="kondic")
    # two small disks: undamped contact lasts exactly tau_c = 1
    assert collision_time(cfg) == pytest.approx(1.0)
    assert math.pi / math.sqrt(cfg.k_n / 0.5) == pytest.approx(1.0)
    e, duration, s = collide("kondic", radii)
    m = (2 * np.asarray(radii)) ** 2
    m_eff = m[0] * m[1] / m.sum()
    gamma = -2 * math.log(s.cfg.restitution) / 1.0
    e_exact, t_exact = clipped_dashpot(s.cfg.k_n, m_eff, gamma, 0.2)
    assert e == pytest.approx(e_exact, rel=1e-2)
    assert duration == pytest.approx(t_exact, rel=1e-2)


def test_elastic_collision_duration_is_tau_c():
    e, duration, _ = collide("none")
    assert e == pytest.approx(1.0, abs=1e-4)
    assert duration == pytest.approx(1.0, rel=2e-3)


def oblique(vt, spin=0.0, mu=0.5, **cfg):
    """A small disk hitting a fixed (bottom-wall) disk from above, tangential speed vt."""
    return pair_system(
        [[5.0, 6.01], [5.0, 5.0]],
        [[vt, -0.1], [0.0, 0.0]],
        omega=(spin, 0.0),
        kinds=(SYSTEM, BOTTOM),
        mu_wall=mu,
        dt=1e-3,
        **cfg,
    )


def record(s, steps):
    rows = []
    for _ in range(steps):
        s.advance(1)
        c = s.contacts()
        rows.append((c.fn[0], c.ft[0]) if len(c) else (0.0, 0.0))
    return np.array(rows)


@pytest.mark.parametrize("vt", [0.2, 0.002])
def test_friction_never_exceeds_coulomb(vt):
    rows = record(oblique(vt), 2500)
    touching = rows[:, 0] > 0
    assert touching.sum() > 500
    mu = 0.5
    assert np.all(np.abs(rows[:, 1]) <= mu * rows[:, 0] * (1 + 1e-12))


def test_sliding_and_sticking_regimes():
    mu = 0.5
    fast = record(oblique(0.2), 2500)
    slow = record(oblique(0.002), 2500)

    def on_limit(r):
        return np.isclose(np.abs(r[:, 1]), mu * r[:, 0], rtol=1e-12) & (r[:, 0] > 0)

    assert on_limit(fast).mean() / (fast[:, 0] > 0).mean() > 0.9  # slides throughout
    loaded = slow[:, 0] > 0.1 * slow[:, 0].max()
    assert loaded.sum() > 300
    assert on_limit(slow[loaded]).sum() == 0  # sticks while loaded: inside the cone


def test_sliding_disk_starts_to_roll_forward():
    s = oblique(0.2)
    s.advance(600)
    assert s.omega[0] < 0  # moving in +x over a fixed disk: clockwise spin, rolling in +x
    assert s.velocities[0, 0] < 0.2  # and friction slows the sliding


def test_torque_matches_tangential_impulse():
    """I dw = -R int F_t dt: the spin the integrator produced equals the torque impulse."""
    s = oblique(0.2)
    impulse = record(s, 2500)[:, 1].sum() * s.cfg.dt
    inertia = 0.5 * 1.0 * 0.5**2
    assert inertia * s.omega[0] == pytest.approx(-0.5 * impulse, rel=2e-3)


def test_free_wall_disk_spins_with_the_torque_impulse():
    """wall_rotation = "free": the wall disk keeps its place but spins, I dw_j = -R_j int F_t
    dt, like the system disk's (the torque on both is -R F_t); "locked" keeps it at 0."""
    locked, free = oblique(0.2), oblique(0.2, wall_rotation="free")
    impulse = record(free, 2500)[:, 1].sum() * free.cfg.dt
    record(locked, 2500)
    inertia = 0.5 * 1.0 * 0.5**2
    assert locked.omega[1] == 0.0
    assert inertia * free.omega[1] == pytest.approx(-0.5 * impulse, rel=2e-3)
    assert inertia * free.omega[0] == pytest.approx(-0.5 * impulse, rel=2e-3)
    assert np.array_equal(free.positions[1], locked.positions[1])
    # the spinning wall disk takes up part of the slip: the free disk rolls less
    assert abs(free.omega[0]) < abs(locked.omega[0])


def gas(n=300, seed=3, speed=1.0, **cfg):
    """n disks in a periodic box without walls, velocities and spins ~ 0.1 speed."""
    rng = np.random.default_rng(seed)
    r = np.where(rng.random(n) < 0.25, 0.625, 0.5)
    pos = random_placement(r, LX, 0.0, rng)
    vel = rng.normal(0, 0.1, (n, 2))
    vel -= vel.mean(0)
    omega = rng.normal(0, 0.1, n)
    cfg = Config(**({"box_width": LX, "top_wall_particles": WALL, "threads": 1} | cfg))
    return System(cfg, pos, r, np.zeros(n), velocities=speed * vel, omega=speed * omega)


def momentum(s):
    return (s.cell.masses[:, None] * s.velocities).sum(0)


def energy(s):
    m, r = s.cell.masses, s.cell.radii
    rot = 0.5 * np.sum(0.5 * m * r**2 * s.omega**2)
    return s.energies()[0] + rot + s.energies()[1]


def test_momentum_conserved_in_periodic_box():
    s = gas()
    p0 = momentum(s)
    s.advance(5000)
    assert np.abs(momentum(s) - p0).max() < 1e-12 * len(s.positions)


@pytest.mark.parametrize("integrator", ["gear", "verlet"])
def test_energy_conserved_without_damping_and_friction(integrator):
    """A gas at speeds ~0.03 d/tau_c: about a thousand collisions in 1e4 steps."""
    s = gas(speed=0.3, damping="none", mu=0.0, k_t_over_k_n=0.0, integrator=integrator,
            dt=0.005)  # fmt: skip
    e0 = energy(s)
    collisions = 0
    for _ in range(100):
        s.advance(100)
        collisions += len(s.contacts())
    assert collisions > 500
    assert abs(energy(s) - e0) / e0 < 1e-6


def test_static_contact_across_periodic_boundary_is_bitwise_the_same():
    across = pair_system([[0.25, 5.0], [LX - 0.5, 5.25]], np.zeros((2, 2)))
    middle = pair_system([[10.25, 5.0], [9.5, 5.25]], np.zeros((2, 2)))
    a, b = across.contacts(), middle.contacts()  # forces of the starting positions
    assert len(a) == 1 and a.fn[0] > 0
    assert (a.fn[0], a.ft[0]) == (b.fn[0], b.ft[0])
    np.testing.assert_array_equal(across.accelerations, middle.accelerations)
    assert np.all(across.accelerations[:, :2] != 0)  # pushed apart along the normal


def test_contact_across_periodic_boundary_equals_contact_in_middle():
    v = [[0.03, -0.01], [-0.02, 0.015]]
    across = pair_system([[0.25, 5.0], [LX - 0.5, 5.25]], v, omega=(0.1, -0.2))
    middle = pair_system([[10.25, 5.0], [9.5, 5.25]], v, omega=(0.1, -0.2))
    for steps in (1, 10):
        across.advance(steps)
        middle.advance(steps)
        a, b = across.contacts(), middle.contacts()
        assert len(a) == len(b) == 1
        assert a.fn[0] == pytest.approx(b.fn[0], rel=1e-12, abs=0)
        assert a.ft[0] == pytest.approx(b.ft[0], rel=1e-12, abs=0)


def assert_same_trajectory(runs, steps, every):
    """Advance both runs `steps` in chunks of `every`: after each, the same bits of every
    particle's kinematics and acceleration and of every contact and its forces."""
    a, b = runs
    for _ in range(steps // every):
        a.advance(every)
        b.advance(every)
        for name in ("positions", "velocities", "omega", "accelerations"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        ca, cb = a.contacts(), b.contacts()
        assert len(ca) > 0  # colliding
        for name in ("i", "j", "fn", "ft"):
            np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name), err_msg=name)


def test_neighbour_lists_do_not_change_the_trajectory():
    """Histories survive rebuilds: a tiny skin (constant rebuilds) gives the same bits."""
    runs = [gas(skin=skin) for skin in (0.02, 0.6)]
    assert runs[0].max_contacts < runs[1].max_contacts  # the lists do differ
    assert_same_trajectory(runs, 3000, 500)


def skin_runs(tmp_path, first, then):
    """The datasets of a tiny run stopped under skin `first` and resumed under `then`
    (or, then None, run whole under `first`): name -> array."""
    from stickslip.simulate.run import checkpoint_path, simulate
    from test_run import _interrupted, all_datasets, tiny

    path = tmp_path / f"skin-{first}-{then}.h5"
    if then is None:
        simulate(tiny(samples=60, skin=first), path, progress=False)
    else:
        _interrupted(tiny(samples=60, skin=first), path, 25)
        assert checkpoint_path(path).exists()
        simulate(tiny(samples=60, skin=then), path, resume=True, progress=False)
    return path, all_datasets(path)


def assert_same_run(a: dict, b: dict) -> None:
    """The same bits in every dataset but the snapshots (whose pair lists the skin sets)."""
    assert a.keys() == b.keys()
    for name in a:
        if not name.startswith("snapshots/"):
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_the_skin_is_a_run_option(tmp_path):
    """Runs that differ only in the skin are one run: through the whole protocol they
    store the same bits (all but the snapshots' pair lists), and the measure rows one
    recorded in production serve the other."""
    import pandas as pd

    from stickslip.forecast.measuring import strided_measures

    narrow, a = skin_runs(tmp_path, 0.05, None)
    wide, b = skin_runs(tmp_path, 0.3, None)
    assert_same_run(a, b)
    lists = [n for n in a if n.startswith("snapshots/")]
    assert any(a[n].shape != b[n].shape or np.any(a[n] != b[n]) for n in lists)  # it acted
    rows = strided_measures(narrow, 10)  # the rows recorded beside the narrow run
    assert rows["sample"].tolist() == list(range(0, 60, 10))
    narrow.with_name(narrow.name + ".rows.npz").replace(wide.with_name(wide.name + ".rows.npz"))
    pd.testing.assert_frame_equal(strided_measures(wide, 10), rows, check_exact=True)


@pytest.mark.parametrize("first,then", [
    (0.3, 0.05),
    (0.05, 0.3),  # the resume rebuilds the narrower skin's pair list
])  # fmt: skip
def test_a_run_resumes_under_another_skin_to_the_same_bits(tmp_path, first, then):
    """The resume accepts another skin (a run option) and goes on with the same bits."""
    _, whole = skin_runs(tmp_path, first, None)
    _, resumed = skin_runs(tmp_path, first, then)
    assert_same_run(whole, resumed)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity here")
def test_engine_threads_never_exceed_the_cores_the_process_may_use():
    from stickslip.dem.threads import PARALLEL_FROM, engine_threads

    allowed = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(allowed)})  # as under taskset or a batch system's CPU set
        assert engine_threads(0, PARALLEL_FROM) == 1  # numba would start one per CPU
        assert engine_threads(2, PARALLEL_FROM) == 1
    finally:
        os.sched_setaffinity(0, allowed)


@pytest.mark.parametrize("threads", [1, 2, 3, 8])
def test_even_blocks_cover_every_item_once_with_equal_work_per_thread(threads):
    from stickslip.dem.threads import even_blocks

    for n in (0, 1, 5, 511, 512, 513, 5445, 21740):
        count, size = even_blocks(n, 512, threads)
        assert count % threads == 0 and size >= 1
        bounds = [(min(b * size, n), min(b * size + size, n)) for b in range(count)]
        covered = np.concatenate([np.arange(lo, hi) for lo, hi in bounds])
        np.testing.assert_array_equal(covered, np.arange(n))  # in order, none twice
        # numba's static split gives each thread a run of count / threads blocks: their
        # work differs by less than a block (11 blocks on 2 threads: by a whole one)
        runs = np.split(np.arange(count), threads)
        work = [sum(bounds[b][1] - bounds[b][0] for b in run) for run in runs]
        assert max(work) - min(work) < size or n < size * threads, (n, work)


@pytest.mark.skipif(
    min(numba.config.NUMBA_NUM_THREADS, usable_cores()) < 2,
    reason="one core for the engine here: two threads would run as one",
)
def test_threads_do_not_change_the_trajectory():
    from stickslip.dem.contact import PAIR_BLOCK
    from stickslip.dem.step import PARTICLE_BLOCK

    runs = [gas(n=2500, threads=t, skin=0.3) for t in (1, 2)]
    # the threads share blocks of pairs and of particles: several of each here (the wide
    # skin lists more pairs)
    assert runs[0].n_sys > 4 * PARTICLE_BLOCK and runs[0].max_contacts > PAIR_BLOCK
    assert_same_trajectory(runs, 2000, 500)


def test_pair_list_matches_brute_force():
    s = gas()
    s.advance(100)
    pos, r = s.positions, s.cell.radii
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= LX * np.round(d[..., 0] / LX)
    close = np.hypot(d[..., 0], d[..., 1]) < r[:, None] + r[None, :] + s.cfg.skin
    i, j = np.nonzero(np.triu(close, 1))
    listed = set(zip(*(pair.tolist() for pair in s.pairs), strict=True))
    assert len(listed) == s.max_contacts
    assert 0 < s.displacement_since_rebuild <= s.cfg.skin / 2
    overlap = np.triu(np.hypot(d[..., 0], d[..., 1]) < r + r[:, None], 1)
    touching = set(zip(*np.nonzero(overlap), strict=True))
    assert touching <= listed  # every touching pair is in the list
    assert len(listed) <= len(i) + 50  # and the list is no wider than the skin allows


def clump(n, seed=0):
    """n small disks in a 0.3 d square: every pair within the list cutoff."""
    rng = np.random.default_rng(seed)
    pos = 10.0 + 0.3 * rng.random((n, 2))
    return pair_system(pos, np.zeros((n, 2)), omega=np.zeros(n), radii=np.full(n, 0.5),
                       kinds=np.full(n, SYSTEM))  # fmt: skip


def test_neighbour_list_full_to_the_limit_lists_every_pair():
    """Disk 0 of a clump of MAX_HALF_NEIGHBORS + 1 has exactly that many partners of a
    larger index: the list is full, not overflowing, and holds every pair."""
    n = MAX_HALF_NEIGHBORS + 1
    s = clump(n)
    assert s.max_contacts == n * (n - 1) // 2
    assert len(s.contacts()) == n * (n - 1) // 2  # all of them overlap


@pytest.mark.parametrize("extra", [1, 5])
def test_neighbour_list_overflow_is_an_instability_naming_how_many(extra):
    """With MAX_HALF_NEIGHBORS + 1 + extra disks in a clump, disks 0 .. extra - 1 have
    more partners of a larger index than the list holds: refused, counted, one line."""
    with pytest.raises(InstabilityError) as err:
        clump(MAX_HALF_NEIGHBORS + 1 + extra)
    message = str(err.value)
    assert f"step 0: {extra} particles have too many neighbours" in message
    assert isinstance(err.value, StickslipError) and "\n" not in message


def oscillator_error(dt, integrator):
    """Error at t = 2 pi of a free top wall on the spring (a harmonic oscillator)."""
    cfg = Config(
        box_width=LX,
        top_wall_particles=WALL,
        threads=1,
        dt=dt,
        integrator=integrator,
        pressure=0.0,
        k_s=1.0,
        top_wall_mass=1.0,
        damping="none",  # no contacts: the light wall's damping bound does not apply
    )
    x = np.array([[1.0, 1.0], [3.0, 30.0]])
    s = System(cfg, x, [0.5, 0.5], [SYSTEM, TOP])
    s.attach_spring(stretch=1.0)  # the anchor one unit ahead: x(t) = x0 + 1 - cos t
    s.set_accelerations()  # exact start: second derivative 1 (the spring's pull), fourth -1
    assert s.wall.spring_force == 1.0 and s.wall.ax == pytest.approx(1.0, rel=1e-15)
    if integrator == "gear":
        s.set_wall_derivative(4, (-1.0, 0.0))
    n = round(2 * math.pi / dt)
    s.advance(n)
    t = n * dt
    return abs(s.wall.x - (3.0 + 1.0 - math.cos(t)))


# The five-value Gear corrector (a fourth-degree Taylor predictor) converges at fifth
# order on this linear problem; velocity Verlet at second order.
@pytest.mark.parametrize("integrator,order", [("gear", 5), ("verlet", 2)])
def test_integrator_order_on_harmonic_oscillator(integrator, order):
    errors = [oscillator_error(dt, integrator) for dt in (0.04, 0.02)]
    measured = math.log2(errors[0] / errors[1])
    assert measured == pytest.approx(order, abs=0.3)


def test_spring_force_is_k_s_times_stretch():
    cfg = Config(box_width=LX, top_wall_particles=WALL, threads=1, pressure=0.0, k_s=0.3,
                 top_wall_mass=2.0)
    s = System(cfg, np.array([[1.0, 1.0], [3.0, 30.0]]), [0.5, 0.5], [SYSTEM, TOP])
    s.attach_spring()
    s.drive_speed = 0.01
    s.advance(500)
    w = s.wall
    assert w.spring_force == pytest.approx(0.3 * (w.anchor - w.x), rel=1e-14)
    assert w.anchor == pytest.approx(3.0 + 0.01 * 500 * cfg.dt, rel=1e-12)
    assert w.ax == pytest.approx(w.spring_force / 2.0, rel=1e-6)


@pytest.mark.parametrize("integrator", ["gear", "verlet"])
def test_wall_drag_gives_the_terminal_descent_of_a_damped_piston(integrator):
    """A free top wall (mass M) under the pressure force F = p Lx and the drag -c v_y:
    v_y(t) = -(F / c) (1 - exp(-c t / M)), y(t) = y0 - (F / c) (t - M/c (1 - exp(-c t/M))),
    the terminal speed F / c; no drag is free fall."""
    cfg = Config(box_width=LX, top_wall_particles=WALL, threads=1, pressure=0.02, k_s=0.0,
                 top_wall_mass=2.0, integrator=integrator, relax_wall_speed=0.05)  # fmt: skip
    force, mass = cfg.pressure * LX, 2.0
    c = relax_drag(cfg)
    assert c == pytest.approx(force / 0.05)
    s = System(cfg, np.array([[1.0, 1.0], [3.0, 300.0]]), [0.5, 0.5], [SYSTEM, TOP])
    s.wall_drag = c
    n = 2000
    s.advance(n)
    t, rate = n * cfg.dt, c / mass  # t = 40 tau_c, 2.9 relaxation times M / c
    v = -(force / c) * (1 - math.exp(-rate * t))
    y = 300.0 - (force / c) * (t - (1 - math.exp(-rate * t)) / rate)
    order = 1e-7 if integrator == "gear" else 1e-4  # Verlet: O(dt^2) in the damped term
    assert s.wall.vy == pytest.approx(v, rel=order)
    assert s.wall.y == pytest.approx(y, rel=order)
    assert -s.wall.vy < 0.05
    assert s.wall.ay == pytest.approx(-force / mass * math.exp(-rate * t), rel=order)
    s.wall_drag = 0.0  # off: free fall from here, a = -F / M
    s.advance(100)
    assert s.wall.ay == pytest.approx(-force / mass, rel=1e-12)


def test_wall_drag_keeps_a_loose_bed_from_being_slammed():
    """Relaxing a fresh (loose) cell at five times the paper's pressure: without the drag
    the falling wall drives the bed into the bottom wall so fast that an overlap exceeds
    max_overlap; with it, the wall never descends faster than relax_wall_speed, and the
    bed settles (E_k / E_p below 1e-3)."""
    cfg = Config(n_particles=60, box_width=8.0, top_wall_particles=7, threads=1,
                 pressure=0.1, relax_wall_speed=0.05)  # fmt: skip
    slammed = System.from_config(cfg)
    with pytest.raises(InstabilityError, match="an overlap larger than max_overlap"):
        slammed.advance(6000)
    s = System.from_config(cfg)
    s.wall_drag = relax_drag(cfg)
    descent, settled = 0.0, False
    for _ in range(2000):  # at most 4e4 steps
        s.advance(20)
        descent = max(descent, -s.wall.vy)
        ek, ep = s.energies()
        if ek < 1e-3 * ep:
            settled = True
            break
    assert settled and 0.03 < descent <= 0.05


@pytest.mark.slow
def test_top_wall_settles_where_contacts_balance_pressure():
    cfg = Config(n_particles=200, box_width=12.0, top_wall_particles=11, threads=1)
    s = System.from_config(cfg)
    for _ in range(200):
        s.advance(1000)
        ek, ep = s.energies()
        if ek < 1e-7 * ep:
            break
    frame = s.frame()
    w, c, pos = frame.wall, frame.contacts, frame.positions
    top = s.cell.kind[c.j] == TOP
    n = pos[c.i] - pos[c.j]
    n[:, 0] -= cfg.box_width * np.round(n[:, 0] / cfg.box_width)
    n /= np.hypot(*n.T)[:, None]
    fy_on_wall = -(c.fn[top] * n[top, 1] + c.ft[top] * n[top, 0]).sum()
    assert fy_on_wall == pytest.approx(cfg.pressure * cfg.box_width, rel=1e-3)
    assert abs(w.vy) < 1e-4


@pytest.mark.parametrize("rescale", ["spring", "spring_dashpot"])
def test_coulomb_rescale_puts_spring_or_spring_plus_dashpot_on_the_limit(rescale):
    """Sliding on the cone: the stored history xi makes k_t xi = -F_t ("spring"), or
    k_t xi + gamma_t m_eff v_t = -F_t ("spring_dashpot", as LAMMPS), v_t the slip speed."""
    s = oblique(0.2, coulomb_rescale=rescale)
    sliding = 0
    for _ in range(600):
        s.advance(1)
        c = s.contacts()
        if not len(c) or not np.isclose(abs(c.ft[0]), 0.5 * c.fn[0], rtol=1e-12):
            continue
        sliding += 1
        kt = s.cfg.k_t
        spring = kt * s.state()["hist"][0]
        if rescale == "spring":
            assert spring == pytest.approx(-c.ft[0], rel=1e-12)
        else:  # a wall pair: m_eff = m_i = 1; n = +y, t = -x: v_t = -(v_x + R w)
            v_t = -(s.velocities[0, 0] + 0.5 * s.omega[0])
            gamma_t = s.cfg.gamma_t_over_gamma_n * gamma_coefficients(
                "clipped", s.cfg.restitution, 1.0)[1] * math.sqrt(s.cfg.k_n)
            assert -c.ft[0] - spring == pytest.approx(gamma_t * v_t, rel=0.05)
    assert sliding > 100


def spin_between_walls(c_dt: float, integrator: str = "gear", steps: int = 1500) -> float:
    """A disk wedged between two fixed wall disks, spinning: the tangential dashpots damp
    theta'' = -(4 k_t/m) theta - 4 gamma_t theta' (I = m R^2/2, two contacts). Returns the
    spin after `steps` over the initial spin, for 4 gamma_t dt = c_dt (dt = 0.02)."""
    gamma_n = -2 * math.log(0.5)  # kondic
    s = pair_system([[5.0, 5.0], [4.01, 5.0], [5.99, 5.0]], np.zeros((3, 2)),
                    omega=(1e-6, 0.0, 0.0), radii=(0.5, 0.5, 0.5),
                    kinds=(SYSTEM, BOTTOM, BOTTOM), damping="kondic", integrator=integrator,
                    gamma_t_over_gamma_n=c_dt / (4 * gamma_n * 0.02), checked=False)  # fmt: skip
    s.advance(steps)
    return abs(s.omega[0]) / 1e-6


def test_gear_is_unstable_past_its_damping_bound():
    """The linear bound of Gear's corrector, c dt < 0.30 (validation/gear.py), holds in the
    engine: a spin mode damped at c dt = 0.28 dies out, at 0.32 it grows; Verlet (bound 2)
    damps both. The config refuses a dt past the bound (docs/physics.md, stability)."""
    assert spin_between_walls(0.28) < 1e-3
    assert spin_between_walls(0.32) > 1e3
    assert spin_between_walls(0.32, "verlet") < 1e-3
    with pytest.raises(ConfigError, match=r"'dt' = 0.02 is too large .* needs dt <= 0.00853"):
        Config().replace(restitution=0.1)
    assert Config().replace(restitution=0.1, dt=0.0085).dt == 0.0085
    assert Config().replace(restitution=0.1, integrator="verlet").integrator == "verlet"
