"""The step loop's thread team (dem.team): its barrier, its rendezvous that gives up
together, and the step loop on it, which gives the bits of one thread."""

import re

import h5py
import numba
import numpy as np
import pytest
from numba import njit, prange

from stickslip.dem import step
from stickslip.dem.system import System
from stickslip.dem.team import ARRIVED, POISON, SYNC_SLOTS, barrier, rendezvous
from stickslip.model.errors import InstabilityError
from stickslip.simulate.run import simulate
from test_engine import gas
from test_run import tiny

two_threads = pytest.mark.skipif(
    numba.config.NUMBA_NUM_THREADS < 2, reason="numba runs one thread on this machine"
)


@njit(parallel=True, cache=True)
def _relay(sync, rounds, seen):
    """Two members pass a count back and forth: in round r, member t writes r into its
    slot, meets the other, and reads the other's slot, which must hold r too."""
    slots = np.zeros(2, np.int64)
    for t in prange(2):
        if rendezvous(sync, 2):
            for r in range(1, rounds + 1):
                slots[t] = r
                barrier(sync, 2)
                seen[t] += slots[1 - t] == r
                barrier(sync, 2)  # nobody writes the next round before both have read
        else:
            seen[t] = -1


@two_threads
def test_barrier_shows_each_member_what_the_other_wrote_before_it():
    numba.set_num_threads(2)
    _relay(np.zeros(SYNC_SLOTS, np.int64), 1, np.zeros(2, np.int64))  # threads started
    sync, seen = np.zeros(SYNC_SLOTS, np.int64), np.zeros(2, np.int64)
    _relay(sync, 100_000, seen)
    assert seen.tolist() == [100_000, 100_000]


def test_rendezvous_gives_up_for_every_member_when_they_run_one_after_another():
    """On one thread numba runs the members in turn: the first gives up after its
    patience and poisons the rendezvous, so the second, which would find the count
    complete, gives up too (none goes on alone into a barrier without end)."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        sync, seen = np.zeros(SYNC_SLOTS, np.int64), np.zeros(2, np.int64)
        _relay(sync, 10, seen)
    finally:
        numba.set_num_threads(before)
    assert seen.tolist() == [-1, -1]
    assert sync[ARRIVED] == POISON + 1


@two_threads
def test_the_step_loop_runs_on_the_team():
    s = gas(n=2500, threads=2, skin=0.3)
    s.advance(10)  # sets numba's threads
    status, done = step._team_advance(50, False, True, 2, s._arrays())
    assert status != step.NO_TEAM and done > 0


def test_a_team_that_does_not_come_together_leaves_the_loop_to_this_thread():
    runs = [gas(n=2500, threads=t, skin=0.3) for t in (1, 2)]
    for s in runs:
        s.advance(10)
    numba.set_num_threads(1)  # as when called inside another parallel region
    try:
        a = runs[1]._arrays()
        assert step._team_advance(50, False, True, 2, a) == (step.NO_TEAM, 0)
        for s, threads in zip(runs, (1, 2), strict=True):
            mid, left = False, 200
            while left > 0:  # System.advance with the kernels' thread count forced
                status, done, bad = step.advance(left, mid, True, threads, s._arrays())
                left -= done
                mid = s._handle(status, bad)
    finally:
        numba.set_num_threads(2 if numba.config.NUMBA_NUM_THREADS > 1 else 1)
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    np.testing.assert_array_equal(runs[0].accelerations, runs[1].accelerations)


@two_threads
def test_a_blow_up_on_the_team_stops_at_the_step_and_particle_of_one_thread():
    messages = []
    for threads in (1, 2):
        s = gas(n=2500, speed=10.0, threads=threads)  # blows up a few steps in
        with pytest.raises(InstabilityError) as err:
            s.advance(1000)
        messages.append(str(err.value))
    assert re.match(r"unstable at step [1-9]\d*: an overlap larger than max_overlap", messages[0])
    assert messages[0] == messages[1]


@two_threads
def test_a_sheared_run_on_two_threads_is_the_run_of_one(tmp_path):
    """The whole protocol (relaxation, shear under the spring, production through
    dem.record) with a top wall of free-spinning disks: every dataset of the run file is
    the same on one thread and on the team, which member 0's wall work (with the wall's
    drag while relaxing) and the blocks of a small cell (one short, one empty) would
    break."""
    cfg = tiny(wall_rotation="free", samples=60, relax_wall_speed=0.05)
    team = System.from_config(cfg.replace(threads=2))
    team.advance(5)
    assert step._team_advance(20, False, True, 2, team._arrays())[0] != step.NO_TEAM
    files = [simulate(cfg.replace(threads=t), tmp_path / f"t{t}.h5", progress=False)
             for t in (1, 2)]  # fmt: skip
    data = [datasets(path) for path in files]
    assert data[0].keys() == data[1].keys() and any("wall" in name for name in data[0])
    for name, values in data[0].items():
        np.testing.assert_array_equal(values, data[1][name], err_msg=name)


def datasets(path):
    """Every dataset of a run file but its parameters (which name the thread count)."""
    found = {}

    def grab(name, obj):
        if isinstance(obj, h5py.Dataset) and not name.startswith("parameters"):
            found[name] = obj[()]

    with h5py.File(path, "r") as h5:
        h5.visititems(grab)
    return found
