import numpy as np
import pytest

from measure_fixtures import make_cell, make_frame, make_wall
from stickslip.measures import (
    cauchy_stress,
    cell_area,
    energies,
    kinetic_energy,
    potential_energy,
    speed_stats,
)
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

# system 0, 1 (R = 0.5), 2 (R = 0.625); bottom wall 3, 4 at y = 0; top wall 5 at y = 4
KIND = [SYSTEM, SYSTEM, SYSTEM, BOTTOM, BOTTOM, TOP]
RADII = [0.5, 0.5, 0.625, 0.5, 0.5, 0.5]
WALL = make_wall(y=4.0)  # A = 10 * (4 - 0) = 40


@pytest.fixture
def cell():
    return make_cell(RADII, KIND, box_width=10.0, k_n=100.0)


def _frame(cell, pos, rows, **kw):
    full = np.array(list(pos) + [(2.0, 0.0), (6.0, 0.0), (5.0, 4.0)])
    return make_frame(cell, full, rows, wall=WALL, **kw)


def test_area(cell):
    f = _frame(cell, [(1, 1), (3, 1), (5, 1)], [])
    assert cell_area(cell, f) == 40.0


def test_two_disks_pressed_along_x(cell):
    # 0 at x=2.0, 1 at x=2.9: overlap 0.1, fn = k_n * 0.1 = 10, n = (-1, 0).
    # per particle: r = (+-0.5, 0), F = (-+10, 0): F_x r_x = -5 each, sum over 2 particles
    # and the symmetric pair gives 2 * (-5 - 5) = -20; sigma_xx = -20 / (2 A) = -0.25
    f = _frame(cell, [(2.0, 1.0), (2.9, 1.0), (7.0, 2.0)], [(0, 1, 10.0, 0.0), (1, 3, 99.0, 9)])
    assert cauchy_stress(cell, f) == pytest.approx((-0.25, 0.0, 0.0, -0.0), abs=1e-15)


def test_tangential_force_gives_shear(cell):
    # i = 1 at (5, 2), j = 2 at (5, 0.9): n = (0, 1), t = (-1, 0), F_i = (-3, 10)
    # particle 1: r = (0, -0.5), F = (-3, 10); particle 2: r = (0, 0.625), F = (3, -10)
    # sum of F_x r_y + F_y r_x = 1.5 + 1.875 = 3.375; of 2 F_y r_y = -10 - 12.5 = -22.5
    f = _frame(cell, [(1.0, 1.0), (5.0, 2.0), (5.0, 0.9)], [(1, 2, 10.0, 3.0)])
    sxx, sxy, syx, syy = cauchy_stress(cell, f)
    assert sxx == pytest.approx(0.0, abs=1e-15)
    assert sxy == syx == pytest.approx(3.375 / 80)
    assert syy == pytest.approx(-22.5 / 80)


def test_stress_across_periodic_boundary(cell):
    inside = _frame(cell, [(4.0, 1.0), (4.9, 1.0), (7.0, 2.0)], [(0, 1, 10.0, 2.0)])
    across = _frame(cell, [(9.6, 1.0), (0.5, 1.0), (7.0, 2.0)], [(0, 1, 10.0, 2.0)])
    np.testing.assert_allclose(cauchy_stress(cell, across), cauchy_stress(cell, inside))
    # the pair (0 at 9.6, 1 at 0.5) has n = (-1, 0) by minimum image, as the pair inside
    assert cauchy_stress(cell, inside)[0] == pytest.approx(-0.25)


def test_speed_and_kinetic_energy(cell):
    v = [(3.0, 4.0), (0.0, 0.0), (1.0, 0.0), (50.0, 0.0), (0.0, 0.0), (9.0, 9.0)]
    f = _frame(cell, [(1, 1), (3, 1), (5, 1)], [], velocities=v)
    v_mean, v_std = speed_stats(cell, f)
    assert v_mean == pytest.approx(2.0)
    assert v_std == pytest.approx(np.sqrt((9 + 4 + 1) / 3))
    # masses (2R)^2: 1, 1, 1.5625
    assert kinetic_energy(cell, f) == pytest.approx(0.5 * (25 + 1.5625))


def test_potential_energy_and_ratio(cell):
    # (0,1): overlap 0.1; (1,2): R 0.5 + 0.625 at distance 1.0, overlap 0.125;
    # wall contact (2,3) and a listed non-overlapping pair (0,2) add nothing
    pos = [(9.7, 1.0), (0.6, 1.0), (1.6, 1.0)]
    rows = [(0, 1, 1.0, 0.0), (1, 2, 1.0, 0.0), (0, 2, 0.0, 0.0), (2, 3, 5.0, 0.0)]
    v = np.zeros((6, 2))
    v[0] = (1.0, 0.0)
    f = _frame(cell, pos, rows, velocities=v)
    ep = 0.5 * 100.0 * (0.1**2 + 0.125**2)
    assert potential_energy(cell, f) == pytest.approx(ep)
    ek, ep2, ratio = energies(cell, f)
    assert (ek, ep2) == pytest.approx((0.5, ep))
    assert ratio == pytest.approx(0.5 / ep)
    still = _frame(cell, pos, [])
    assert np.isnan(energies(cell, still)[2])
