import numpy as np
import pytest

from measure_fixtures import make_cell, make_frame
from stickslip.measures import broken_contacts, coordination, friction_measures
from stickslip.model.frame import BOTTOM, SYSTEM, TOP

KIND = [SYSTEM] * 4 + [BOTTOM, TOP]
POS = np.zeros((6, 2))


@pytest.fixture
def cell():
    return make_cell([0.5] * 6, KIND, mu=0.7)


@pytest.fixture
def frame_a(cell):
    rows = [
        (0, 1, 2.0, 1.4),  # |ft|/fn = 0.7     mobile
        (1, 2, 1.0, -0.2),  # 0.2               non-mobile
        (0, 2, 4.0, -2.798),  # 0.6995 > 0.699  mobile (sign of ft irrelevant)
        (1, 3, 2.0, 1.397),  # 0.6985 < 0.699   non-mobile
        (2, 3, 0.0, 0.0),  # fn = 0: no ratio, but a contact
        (0, 4, 10.0, 20.0),  # wall contacts: ignored
        (3, 5, 1.0, 2.0),
    ]
    return make_frame(cell, POS, rows)


@pytest.fixture
def frame_b(cell):
    rows = [(0, 1, 2.5, 0.0), (1, 2, 1.0, 0.0), (0, 3, 1.0, 0.0), (1, 4, 3.0, 0.0)]
    return make_frame(cell, POS, rows)


def test_coordination(cell, frame_a, frame_b):
    assert coordination(cell, frame_a) == 2.5  # 2 * 5 contacts / 4 particles
    assert coordination(cell, frame_b) == 1.5


def test_friction_ratio_and_rmn(cell, frame_a):
    ft_fn, rmn = friction_measures(cell, frame_a)
    assert ft_fn == pytest.approx((0.7 + 0.2 + 0.6995 + 0.6985) / 4, rel=1e-12)
    assert rmn == 1.0  # 2 mobile / 2 non-mobile


def test_rmn_counts(cell):
    rows = [(0, 1, 1.0, 0.7), (0, 2, 1.0, 0.7), (0, 3, 1.0, 0.7), (1, 2, 1.0, 0.1)]
    assert friction_measures(cell, make_frame(cell, POS, rows))[1] == 3.0
    all_mobile = make_frame(cell, POS, rows[:3])
    assert np.isnan(friction_measures(cell, all_mobile)[1])
    empty = make_frame(cell, POS, [(0, 4, 1.0, 0.0)])
    ft_fn, rmn = friction_measures(cell, empty)
    assert np.isnan(ft_fn) and np.isnan(rmn)


def test_broken_contacts(cell, frame_a, frame_b):
    # broken: (0,2) fn 4, (1,3) fn 2, (2,3) fn 0 out of 5; the wall contacts do not count
    r_bc, f_bc = broken_contacts(cell, frame_a, frame_b)
    assert r_bc == 3 / 5
    assert f_bc == pytest.approx(2.0, rel=1e-15)


def test_broken_contacts_none_and_new(cell, frame_a, frame_b):
    # b -> a: (0,3) is broken, the others survive; new contacts never count
    r_bc, f_bc = broken_contacts(cell, frame_b, frame_a)
    assert (r_bc, f_bc) == (1 / 3, 1.0)
    r_bc, f_bc = broken_contacts(cell, frame_a, frame_a)  # none broke: f_bc is undefined
    assert r_bc == 0.0 and np.isnan(f_bc)
    empty = make_frame(cell, POS, [])
    r_bc, f_bc = broken_contacts(cell, empty, frame_a)
    assert np.isnan(r_bc) and np.isnan(f_bc)
