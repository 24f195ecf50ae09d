"""The time-step loop of the sheared cell (numba kernel; no I/O, no Python objects).

One step: predict particles and top wall, place the wall's particles on the wall; stop
for a neighbour-list rebuild if anything moved more than skin/2 since the last one; pair
forces at the prediction; top-wall force = contacts + spring - pressure (a flexible
wall's: each disk's share, and its bonds to its neighbours); gather and
correct (free-rotating wall disks, if any, get their spins integrated the same way).
A pass over the pairs (gather, contact law, largest overlap) and one over the
particles (accelerations, correction, next prediction) run block by block. With several
threads the loop runs in one parallel region on a team (dem.team), one member a thread:
each pass's blocks are shared out and the members meet at a barrier after it; member 0
also moves the wall, spins and clock. A region a pass would cost about 3 us each on two
threads, a tenth of a step of the paper cell.
The callers (dem.system.System.advance, and through dem.record.produce System.record) do

    while steps remain:
        status = advance(...)          # runs until done, rebuild needed, or blow-up
        if status == REBUILD: rebuild lists at the predicted positions, resume mid-step
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from stickslip.dem.contact import (
    DT,
    LX,
    OMEGA,
    VX,
    VY,
    X,
    Y,
    body_force,
    pair_forces,
    particle_force,
)
from stickslip.dem.integrate import (
    correct,
    correct_rows,
    derivative_rows,
    predict,
    predict_rows,
)
from stickslip.dem.space import min_image, wrap
from stickslip.dem.team import SYNC_SLOTS, barrier, rendezvous
from stickslip.dem.threads import block_share

OK, REBUILD, OVERLAP, NOT_FINITE, ESCAPED = range(5)

# drive vector: pressure force p*Lx, spring k_s, anchor speed v_s, top-wall mass
P_FORCE, K_S, V_S, WALL_MASS = range(4)
# clock vector: time, spring anchor x
TIME, ANCHOR = range(2)
# limits vector: largest overlap, skin, lowest y, highest y above the top wall
MAX_OVERLAP, SKIN, Y_LOW, Y_MARGIN = range(4)


@njit(cache=True, nogil=True)
def place_wall(gw, pos, vel, first_top, top_off, lx, dt):
    """Top-wall particles on their bodies: positions (x wrapped) and velocities. A rigid
    wall is one body (gw[:, 0]); a flexible one a body a disk (gw[:, w]), whose x is the
    wall's as that disk sees it (its own x less its rest offset top_off[w])."""
    flexible = gw.shape[1] > 1
    for w in range(top_off.shape[0]):
        q = first_top + w
        b = w if flexible else 0
        pos[q, 0] = wrap(gw[0, b, 0] + top_off[w], lx)
        pos[q, 1] = gw[0, b, 1]
        vel[q, 0] = gw[1, b, 0] / dt
        vel[q, 1] = gw[1, b, 1] / dt


@njit(inline="always")
def _place(i, g, rows, ref_pos, lx, inv_dt):
    """Wrap particle i's x into [0, lx) in g, copy its prediction to its row (X, Y, VX,
    VY, OMEGA: what dem.system's pos, vel and omg view); its squared displacement since
    the last rebuild."""
    x = g[0, i, 0]
    if x < 0.0 or x >= lx:
        x = wrap(x, lx)
        g[0, i, 0] = x
    y = g[0, i, 1]
    rows[i, X] = x
    rows[i, Y] = y
    rows[i, VX] = g[1, i, 0] * inv_dt
    rows[i, VY] = g[1, i, 1] * inv_dt
    rows[i, OMEGA] = g[1, i, 2] * inv_dt
    dx = min_image(x - ref_pos[i, 0], lx)
    dy = y - ref_pos[i, 1]
    return dx * dx + dy * dy


@njit(inline="always")
def _accelerations(i, start, tstart, tlist, forces, radius, inv_mass, inv_inertia):
    """(F_x/m, F_y/m, torque/I) of system particle i."""
    sx, sy, st = particle_force(i, start, tstart, tlist, forces)
    return sx * inv_mass[i], sy * inv_mass[i], st * (-radius[i] * inv_inertia[i])


@njit(cache=True, nogil=True)
def gather_accelerations(start, tstart, tlist, forces, radius, inv_mass, inv_inertia, acc):
    """acc[i] = (F_x/m, F_y/m, torque/I) of every system particle."""
    for i in range(acc.shape[0]):
        acc[i, 0], acc[i, 1], acc[i, 2] = _accelerations(
            i, start, tstart, tlist, forces, radius, inv_mass, inv_inertia
        )


PARTICLE_BLOCK = 256  # about this many particles a block of the particle pass (even_blocks)


@njit(cache=True, nogil=True)
def correct_and_predict(g, start, tstart, tlist, forces, radius, inv_mass, inv_inertia,
                        acc, dt, gear, correcting, predicting, rows, ref_pos, lx, member,
                        members):  # fmt: skip
    """One pass over the system particles (member of members: that share of the blocks;
    0 of 1 for all), block by block (`particle_block`):
    (correcting) the accelerations from the pair forces into acc and the correction;
    (predicting) the next step's
    prediction and its placement in the particles' rows. Element by element the same
    arithmetic as a gather, a correction, a prediction and a placement in turn (so bit
    for bit the same). Returns the largest squared displacement of the prediction (0
    without)."""
    worst = 0.0
    first, end, size = block_share(g.shape[1], PARTICLE_BLOCK, member, members)
    for b in range(first, end):
        worst = max(worst, particle_block(b * size, size, g, start, tstart, tlist, forces,
                                          radius, inv_mass, inv_inertia, acc, dt, gear,
                                          correcting, predicting, rows, ref_pos, lx))  # fmt: skip
    return worst


@njit(inline="always")
def particle_block(lo, size, g, start, tstart, tlist, forces, radius, inv_mass,
                   inv_inertia, acc, dt, gear, correcting, predicting, rows, ref_pos,
                   lx):  # fmt: skip
    """`correct_and_predict` on the particles lo..lo+size-1 (cut at the last): the
    largest squared displacement of their prediction (0 without)."""
    n = g.shape[1]
    lo = min(lo, n)
    hi = min(lo + size, n)
    deriv = derivative_rows(g, lo, hi)
    if correcting:
        for i in range(lo, hi):
            acc[i, 0], acc[i, 1], acc[i, 2] = _accelerations(
                i, start, tstart, tlist, forces, radius, inv_mass, inv_inertia
            )
        correct_rows(deriv, acc.reshape(-1)[3 * lo : 3 * hi], 0.5 * dt * dt, gear,
                     predicting)  # fmt: skip
    elif predicting:
        predict_rows(deriv, gear)
    block_worst = 0.0
    if predicting:
        inv_dt = 1.0 / dt
        for i in range(lo, hi):
            block_worst = max(block_worst, _place(i, g, rows, ref_pos, lx, inv_dt))
    return block_worst


@njit(cache=True, nogil=True)
def wall_spin_accelerations(n_sys, tstart, tlist, ft, radius, inv_inertia, acc_s):
    """acc_s[w] = torque / I of wall disk n_sys + w (every one is pj of its pairs)."""
    for w in range(acc_s.shape[0]):
        q = n_sys + w
        st = 0.0
        for m in range(tstart[q], tstart[q + 1]):
            st += ft[tlist[m]]
        acc_s[w, 0] = st * (-radius[q] * inv_inertia[w])


@njit(cache=True, nogil=True)
def check_state(g, gw, limits):
    """(particle, status) of the first non-finite or escaped particle; (-1, OK) if fine."""
    top = gw[0, :, 1].max() + limits[Y_MARGIN] if gw.shape[1] > 0 else np.inf
    if _all_fine(g, limits[Y_LOW], top):
        return -1, OK
    for i in range(g.shape[1]):
        for d in range(3):
            if not math.isfinite(g[0, i, d]) or not math.isfinite(g[1, i, d]):
                return i, NOT_FINITE
        if g[0, i, 1] < limits[Y_LOW] or g[0, i, 1] > top:
            return i, ESCAPED
    return -1, OK


@njit(cache=True, nogil=True)
def _all_fine(g, y_low, y_high):
    """True if positions and velocities are finite and every y lies in [y_low, y_high]
    (a fast vectorised test; check_state finds the culprit)."""
    x, v = g[0].reshape(-1), g[1].reshape(-1)
    fine = 0
    for k in range(x.shape[0]):
        fine += (abs(x[k]) < math.inf) & (abs(v[k]) < math.inf)
    lowest, highest = math.inf, -math.inf
    for i in range(g.shape[1]):
        lowest = min(lowest, g[0, i, 1])
        highest = max(highest, g[0, i, 1])
    return fine == x.shape[0] and lowest >= y_low and highest <= y_high


class Arrays(NamedTuple):
    """Every array the step loop reads or writes (see dem.system.System for meanings)."""

    g: np.ndarray  # (5, n_sys, 3) scaled derivatives of x, y, theta
    gw: np.ndarray  # (5, bodies, 2) the top wall's: 1 body (rigid), n_top (flexible), 0
    pos: np.ndarray  # (n, 2) positions at the last prediction, x wrapped
    vel: np.ndarray  # (n, 2)
    omg: np.ndarray  # (n,)
    radius: np.ndarray  # (n,)
    mass: np.ndarray  # (n,)
    inv_mass: np.ndarray  # (n_sys,)
    inv_inertia: np.ndarray  # (n_sys,)
    top_off: np.ndarray  # (n_top,) x of the top-wall disks relative to the wall
    pi: np.ndarray  # (P,) pair list, sorted by (i, j)
    pj: np.ndarray
    rows: np.ndarray  # (n, 8) a particle's x, y, vx, vy, w, R, m: pos, vel, ... are views
    coef: np.ndarray  # (3, P) what depends on the pair alone (dem.contact.pair_coefficients)
    work: np.ndarray  # (N_WORK, P) the pair loop's scratch
    start: np.ndarray  # (n_sys + 1,) pairs of i: start[i]..start[i+1]
    tstart: np.ndarray  # (n + 1,) pairs with pj == q: tlist[tstart[q]..tstart[q+1]]
    tlist: np.ndarray
    hist: np.ndarray  # (P,) tangential histories
    ref_pos: np.ndarray  # (n_sys, 2) positions at the last rebuild
    ref_wall: np.ndarray  # (2 bodies,) the wall bodies' positions at the last rebuild
    par: np.ndarray  # contact parameters (dem.contact)
    drive: np.ndarray  # P_FORCE, K_S, V_S, WALL_MASS
    clock: np.ndarray  # TIME, ANCHOR
    limits: np.ndarray  # MAX_OVERLAP, SKIN, Y_LOW, Y_MARGIN
    # (1,) drag coefficient on the top wall's y velocity (force per d / tau_c): a setting
    # of the protocol while relaxing (relax_wall_speed), not part of the state; 0: none
    drag: np.ndarray
    # (1,) stiffness of a flexible wall's bonds between neighbouring disks (m / tau_c^2):
    # a setting (wall_coupling), like drag
    coupling: np.ndarray
    # (P,) outputs of the last force evaluation (and `forces` below)
    fn: np.ndarray
    ft: np.ndarray
    touch: np.ndarray  # (P,) uint8: the pair overlapped in the last force evaluation
    forces: np.ndarray  # (P, 4) fx, fy, ft, a row a pair (dem.contact.FX, FY, FT)
    acc: np.ndarray  # (n_sys, 3) work array
    acc_w: np.ndarray  # (bodies, 2) work array
    gs: np.ndarray  # (5, n_wall or 0, 1) spins of free-rotating wall disks
    acc_s: np.ndarray  # (n_wall or 0, 1) work array
    inv_inertia_wall: np.ndarray  # (n_wall or 0,)
    step: np.ndarray  # (1,) int64 step counter


@njit(cache=True, nogil=True)
def _forces(a, hist):
    """Pair forces (updating `hist`), then the accelerations of every particle into a.acc
    and of the top wall into a.acc_w (serial kernels). Returns the largest overlap."""
    deepest = _pair_and_wall_forces(a, hist)
    gather_accelerations(a.start, a.tstart, a.tlist, a.forces, a.radius, a.inv_mass,
                         a.inv_inertia, a.acc)  # fmt: skip
    return deepest


@njit(cache=True, nogil=True)
def _particle_pass(a, gear, correcting, predicting, member, members):
    """`correct_and_predict` on the system particles (member's share of members)."""
    return correct_and_predict(a.g, a.start, a.tstart, a.tlist, a.forces, a.radius,
                               a.inv_mass, a.inv_inertia, a.acc, a.par[DT], gear,
                               correcting, predicting, a.rows, a.ref_pos, a.par[LX],
                               member, members)  # fmt: skip


@njit(cache=True, nogil=True)
def _pair_and_wall_forces(a, hist):
    """Pair forces (updating `hist`), the spin accelerations of free wall disks and the
    top wall's acceleration a.acc_w; the particles' accelerations are left to the
    caller. Returns the largest overlap."""
    deepest = _pair_pass(a, hist, 0, 1)
    _wall_accelerations(a)
    return deepest


@njit(cache=True, nogil=True)
def _pair_pass(a, hist, member, members):
    """`contact.pair_forces` on member's share of members of the pairs (updating hist):
    their largest overlap."""
    return pair_forces(a.rows, a.coef, a.g.shape[1], a.pi, a.pj, hist, a.par, a.work,
                       a.fn, a.ft, a.touch, a.forces, member, members)  # fmt: skip


@njit(cache=True, nogil=True)
def _wall_accelerations(a):
    """From the pair forces: the spin accelerations of free wall disks (a.acc_s) and the
    top wall's acceleration (a.acc_w): contacts, spring, pressure and drag."""
    n_sys = a.g.shape[1]
    if a.gs.shape[1] > 0:
        wall_spin_accelerations(
            n_sys, a.tstart, a.tlist, a.ft, a.radius, a.inv_inertia_wall, a.acc_s
        )
    if a.gw.shape[1] > 1:
        _flexible_wall_accelerations(a)
    elif a.top_off.shape[0] > 0:
        first_top = a.pos.shape[0] - a.top_off.shape[0]
        wx, wy = body_force(first_top, a.pos.shape[0], a.tstart, a.tlist, a.forces)
        drive, m_w = a.drive, a.drive[WALL_MASS]
        a.acc_w[0, 0] = (wx + drive[K_S] * (a.clock[ANCHOR] - a.gw[0, 0, 0])) / m_w
        fy = wy - drive[P_FORCE]
        if a.drag[0] != 0.0:
            fy -= a.drag[0] * a.gw[1, 0, 1] / a.par[DT]
        a.acc_w[0, 1] = fy / m_w


@njit(cache=True, nogil=True)
def _flexible_wall_accelerations(a):
    """a.acc_w of a flexible wall: each disk its own body with an equal share of the
    wall's spring, load, mass and drag, its contacts, and a bond of stiffness a.coupling
    to each neighbour (a ring, periodic in x) on their relative displacement from rest."""
    n_w = a.gw.shape[1]
    first_top = a.pos.shape[0] - n_w
    drive, gw, k_c = a.drive, a.gw, a.coupling[0]
    k_w, p_w = drive[K_S] / n_w, drive[P_FORCE] / n_w
    m_w, c_w = drive[WALL_MASS] / n_w, a.drag[0] / n_w
    for w in range(n_w):
        left, right = (w - 1) % n_w, (w + 1) % n_w
        fx, fy = body_force(first_top + w, first_top + w + 1, a.tstart, a.tlist, a.forces)
        x, y = gw[0, w, 0], gw[0, w, 1]
        fx += k_w * (a.clock[ANCHOR] - x) + k_c * (gw[0, left, 0] + gw[0, right, 0] - 2.0 * x)
        fy += k_c * (gw[0, left, 1] + gw[0, right, 1] - 2.0 * y) - p_w
        if c_w != 0.0:
            fy -= c_w * gw[1, w, 1] / a.par[DT]
        a.acc_w[w, 0] = fx / m_w
        a.acc_w[w, 1] = fy / m_w


@njit(cache=True, nogil=True)
def _predict(a, gear, particles_done):
    """Predict the particles (unless `particles_done`: the last correction predicted
    them), then the bodies (`_predict_bodies`); the largest squared displacement since
    the rebuild (without the particles' when done: the caller has it)."""
    worst = 0.0
    if not particles_done:
        worst = _particle_pass(a, gear, False, True, 0, 1)
    return max(worst, _predict_bodies(a, gear))


@njit(cache=True, nogil=True)
def _predict_bodies(a, gear):
    """Predict the clock, the top wall (placing its disks) and the free wall spins; the
    wall's squared displacement since the rebuild (0 without a wall)."""
    dt, lx = a.par[DT], a.par[LX]
    worst = 0.0
    a.clock[TIME] += dt
    a.clock[ANCHOR] += a.drive[V_S] * dt
    if a.top_off.shape[0] > 0:
        predict(a.gw, gear)
        first_top = a.pos.shape[0] - a.top_off.shape[0]
        place_wall(a.gw, a.pos, a.vel, first_top, a.top_off, lx, dt)
        gw, ref = a.gw, a.ref_wall
        worst = (gw[0, 0, 0] - ref[0]) ** 2 + (gw[0, 0, 1] - ref[1]) ** 2
        for b in range(1, gw.shape[1]):  # the other disks of a flexible wall
            dx, dy = gw[0, b, 0] - ref[2 * b], gw[0, b, 1] - ref[2 * b + 1]
            worst = max(worst, dx**2 + dy**2)
    if a.gs.shape[1] > 0:
        predict(a.gs, gear)
        n_sys = a.g.shape[1]
        for w in range(a.gs.shape[1]):
            a.omg[n_sys + w] = a.gs[1, w, 0] / dt
    return worst


@njit(cache=True, nogil=True)
def advance(n_steps, mid_step, gear, threads, a):
    """Advance up to n_steps steps. Returns (status, steps_done, particle).

    mid_step: the prediction of the first step was already made (after a rebuild);
    threads: the kernels' thread count (numba's setting, dem.threads.set_threads). With
    several, the loop runs on a team of threads in one parallel region (`_team_advance`),
    or on this one if the team does not come together; the bits are the same either way.
    a.step and a.clock are updated in place.
    """
    if threads > 1 and n_steps > 0:
        status, done = _team_advance(n_steps, mid_step, gear, threads, a)
        if status != NO_TEAM:
            return _finish(status, done, a)
    return _serial_advance(n_steps, mid_step, gear, a)


@njit(cache=True, nogil=True)
def _serial_advance(n_steps, mid_step, gear, a):
    """`advance` on this thread."""
    half_skin2 = (0.5 * a.limits[SKIN]) ** 2
    dt = a.par[DT]
    done = 0
    ahead = -1.0  # the particles' displacement when the last correction predicted them
    while done < n_steps:
        if not mid_step:
            worst = max(ahead, _predict(a, gear, ahead >= 0.0))
            if worst > half_skin2:
                return _finish(REBUILD, done, a)
        mid_step = False
        if _pair_and_wall_forces(a, a.hist) > a.limits[MAX_OVERLAP]:
            return _finish(OVERLAP, done, a)
        correct(a.gw, a.acc_w, dt, gear)
        correct(a.gs, a.acc_s, dt, gear)
        # the next step's particle prediction rides on this correction, but never past
        # the last step of the call: the state between calls is at a step's end
        last = done + 1 == n_steps
        ahead = _particle_pass(a, gear, True, not last, 0, 1)
        if last:
            ahead = -1.0
        a.step[0] += 1
        done += 1
    return _finish(OK, done, a)


@njit(cache=True, nogil=True)
def _finish(status, done, a):
    """`advance`'s return of a loop that stopped with status after `done` steps."""
    if status == OVERLAP:
        return OVERLAP, done, _deepest(a.pos, a.radius, a.pi, a.pj, a.par[LX])
    if status == REBUILD:
        return REBUILD, done, -1
    bad, status = check_state(a.g, a.gw, a.limits)
    return status, done, bad


NO_TEAM = -1  # _team_advance's status when its members did not all run at once


@njit(cache=True, nogil=True)
def _team_advance(n_steps, mid_step, gear, threads, a):
    """`advance`'s loop in one parallel region, a member a thread (dem.team): returns
    (status, steps done) with status OK (all done), REBUILD, OVERLAP or NO_TEAM (nothing
    done: run the loop on this thread)."""
    sync = np.zeros(SYNC_SLOTS, np.int64)
    worst = np.zeros(threads + 1)  # each member's largest displacement, then the wall's
    deepest = np.zeros(threads)  # each member's largest overlap
    result = np.zeros(2, np.int64)
    _team(n_steps, mid_step, gear, threads, a, sync, worst, deepest, result)
    return result[0], result[1]


@njit(parallel=True, cache=True, nogil=True)
def _team(n_steps, mid_step, gear, threads, a, sync, worst, deepest, result):
    for t in prange(threads):  # (one type for t: numba types the loop twice)
        _member(np.int64(t), threads, n_steps, mid_step, gear, a, sync, worst, deepest,
                result)  # fmt: skip


@njit(cache=True, nogil=True)
def _member(t, size, n_steps, mid_step, gear, a, sync, worst, deepest, result):
    """Member t of `size`: `advance`'s loop, every pass on the member's share of the
    blocks, member 0 also the wall, spins and clock; the members meet after each pass
    and take every decision on what all of them wrote before it. Member 0 writes
    (status, steps done) into result."""
    if not rendezvous(sync, size):
        result[0] = NO_TEAM
        return
    half_skin2 = (0.5 * a.limits[SKIN]) ** 2
    dt = a.par[DT]
    done = 0
    status = OK
    ahead = False  # the last correction predicted the particles and member 0 the bodies
    while done < n_steps:
        if not mid_step:
            if not ahead:
                worst[t] = _particle_pass(a, gear, False, True, t, size)
                if t == 0:
                    worst[size] = _predict_bodies(a, gear)
                barrier(sync, size)
            if _largest(worst) > half_skin2:
                status = REBUILD
                break
        mid_step = False
        deepest[t] = _pair_pass(a, a.hist, t, size)
        barrier(sync, size)
        if t == 0:
            _wall_accelerations(a)
        if _largest(deepest) > a.limits[MAX_OVERLAP]:
            status = OVERLAP
            break
        if t == 0:
            correct(a.gw, a.acc_w, dt, gear)
            correct(a.gs, a.acc_s, dt, gear)
        last = done + 1 == n_steps
        worst[t] = _particle_pass(a, gear, True, not last, t, size)
        if t == 0:
            worst[size] = 0.0 if last else _predict_bodies(a, gear)
            a.step[0] += 1
        ahead = not last
        done += 1
        barrier(sync, size)
    if t == 0:
        result[0], result[1] = status, done


@njit(inline="always")
def _largest(values):
    """max(...max(values[0], values[1])..., values[-1]): a NaN after the first is passed
    over, as the serial loop's max(particles, wall) passes over a NaN wall."""
    largest = values[0]
    for k in range(1, values.shape[0]):
        largest = max(largest, values[k])
    return largest


@njit(cache=True, nogil=True)
def set_accelerations(a):
    """Store dt^2/2 a of the current state in g[2] and gw[2] (histories untouched)."""
    h = 0.5 * a.par[DT] ** 2
    _forces(a, a.hist.copy())
    a.g[2] = h * a.acc
    a.gw[2] = h * a.acc_w
    a.gs[2] = h * a.acc_s


@njit(cache=True, nogil=True)
def _deepest(pos, radius, pi, pj, lx):
    best = -1
    deepest = 0.0
    for k in range(pi.shape[0]):
        dx = min_image(pos[pi[k], 0] - pos[pj[k], 0], lx)
        dy = pos[pi[k], 1] - pos[pj[k], 1]
        delta = radius[pi[k]] + radius[pj[k]] - math.sqrt(dx * dx + dy * dy)
        if delta > deepest:
            deepest = delta
            best = pi[k]
    return best
