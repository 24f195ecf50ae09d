"""The time-step loop of the sheared cell (numba kernel; no I/O, no Python objects).

One step: predict particles and top wall, place the wall's particles on the wall; stop
for a neighbour-list rebuild if anything moved more than skin/2 since the last one; pair
forces at the prediction; top-wall force = contacts + spring - pressure; gather and
correct. Three parallel loops a step. The caller (dem.system.System.advance) does

    while steps remain:
        status = advance(...)          # runs until done, rebuild needed, or blow-up
        if status == REBUILD: rebuild lists at the predicted positions, resume mid-step
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from stickslip.dem.contact import DT, LX, body_force, pair_forces, particle_force
from stickslip.dem.integrate import correct, correct_serial, predict, predict_serial

OK, REBUILD, OVERLAP, NOT_FINITE, ESCAPED = range(5)

# drive vector: pressure force p*Lx, spring k_s, anchor speed v_s, top-wall mass
P_FORCE, K_S, V_S, WALL_MASS = range(4)
# clock vector: time, spring anchor x
TIME, ANCHOR = range(2)
# limits vector: largest overlap, skin, lowest y, highest y above the top wall
MAX_OVERLAP, SKIN, Y_LOW, Y_MARGIN = range(4)


@njit(inline="always")
def _wrap(x, lx):
    return x - lx * math.floor(x / lx)


@njit(inline="always")
def _min_image(dx, half, lx):
    if dx > half:
        return dx - lx
    if dx < -half:
        return dx + lx
    return dx


@njit(cache=True, nogil=True)
def place_wall(gw, pos, vel, first_top, top_off, lx, dt):
    """Top-wall particles on the rigid wall: positions (x wrapped) and velocities."""
    for w in range(top_off.shape[0]):
        q = first_top + w
        pos[q, 0] = _wrap(gw[0, 0, 0] + top_off[w], lx)
        pos[q, 1] = gw[0, 0, 1]
        vel[q, 0] = gw[1, 0, 0] / dt
        vel[q, 1] = gw[1, 0, 1] / dt


@njit(parallel=True, cache=True, nogil=True)
def place_particles(g, pos, vel, omg, ref_pos, lx, dt):
    """Wrap x into [0, lx) in g, copy the prediction to pos/vel/omg; the largest squared
    displacement since the last rebuild."""
    half = 0.5 * lx
    inv_dt = 1.0 / dt
    worst = 0.0
    for i in prange(g.shape[1]):
        x = g[0, i, 0]
        if x < 0.0 or x >= lx:
            x = _wrap(x, lx)
            g[0, i, 0] = x
        pos[i, 0] = x
        pos[i, 1] = g[0, i, 1]
        vel[i, 0] = g[1, i, 0] * inv_dt
        vel[i, 1] = g[1, i, 1] * inv_dt
        omg[i] = g[1, i, 2] * inv_dt
        dx = _min_image(x - ref_pos[i, 0], half, lx)
        dy = pos[i, 1] - ref_pos[i, 1]
        worst = max(worst, dx * dx + dy * dy)
    return worst


@njit(parallel=True, cache=True, nogil=True)
def gather_accelerations(start, tstart, tlist, fx, fy, ft, radius, inv_mass, inv_inertia, acc):
    """acc[i] = (F_x/m, F_y/m, torque/I) of every system particle."""
    for i in prange(acc.shape[0]):
        sx, sy, st = particle_force(i, start, tstart, tlist, fx, fy, ft)
        acc[i, 0] = sx * inv_mass[i]
        acc[i, 1] = sy * inv_mass[i]
        acc[i, 2] = -radius[i] * st * inv_inertia[i]


@njit(cache=True, nogil=True)
def check_state(g, gw, limits):
    """(particle, status) of the first non-finite or escaped particle; (-1, OK) if fine."""
    top = gw[0, 0, 1] + limits[Y_MARGIN] if gw.shape[1] > 0 else np.inf
    for i in range(g.shape[1]):
        for d in range(3):
            if not math.isfinite(g[0, i, d]) or not math.isfinite(g[1, i, d]):
                return i, NOT_FINITE
        if g[0, i, 1] < limits[Y_LOW] or g[0, i, 1] > top:
            return i, ESCAPED
    return -1, OK


@njit(cache=True, nogil=True)
def advance(
    n_steps,
    mid_step,
    gear,
    g,
    gw,
    pos,
    vel,
    omg,
    radius,
    mass,
    inv_mass,
    inv_inertia,
    n_sys,
    first_top,
    top_off,
    pi,
    pj,
    start,
    tstart,
    tlist,
    hist,
    ref_pos,
    ref_wall,
    par,
    drive,
    clock,
    limits,
    fx,
    fy,
    fn,
    ft,
    acc,
    acc_w,
    step,
):
    """Advance up to n_steps steps. Returns (status, steps_done, particle).

    mid_step: the prediction of the first step was already made (after a rebuild).
    step: (1,) int64 step counter, clock: (TIME, ANCHOR), both updated in place;
    acc (n_sys, 3), acc_w (n_walls, 2): work arrays.
    """
    dt, lx = par[DT], par[LX]
    half_skin2 = (0.5 * limits[SKIN]) ** 2
    has_wall = top_off.shape[0] > 0
    done = 0
    while done < n_steps:
        if not mid_step:
            predict(g, gear)
            worst = place_particles(g, pos, vel, omg, ref_pos, lx, dt)
            clock[TIME] += dt
            clock[ANCHOR] += drive[V_S] * dt
            if has_wall:
                predict_serial(gw, gear)
                place_wall(gw, pos, vel, first_top, top_off, lx, dt)
                shift = (gw[0, 0, 0] - ref_wall[0]) ** 2 + (gw[0, 0, 1] - ref_wall[1]) ** 2
                worst = max(worst, shift)
            if worst > half_skin2:
                return REBUILD, done, -1
        mid_step = False
        deepest = pair_forces(pos, vel, omg, radius, mass, n_sys, pi, pj, hist, par, fx, fy, fn, ft)
        if deepest > limits[MAX_OVERLAP]:
            return OVERLAP, done, _deepest(pos, radius, pi, pj, lx)
        if has_wall:
            wx, wy = body_force(first_top, pos.shape[0], tstart, tlist, fx, fy)
            m_w = drive[WALL_MASS]
            acc_w[0, 0] = (wx + drive[K_S] * (clock[ANCHOR] - gw[0, 0, 0])) / m_w
            acc_w[0, 1] = (wy - drive[P_FORCE]) / m_w
            correct_serial(gw, acc_w, dt, gear)
        gather_accelerations(start, tstart, tlist, fx, fy, ft, radius, inv_mass, inv_inertia, acc)
        correct(g, acc, dt, gear)
        step[0] += 1
        done += 1
    bad, status = check_state(g, gw, limits)
    return status, done, bad


@njit(cache=True, nogil=True)
def set_accelerations(
    g,
    gw,
    pos,
    vel,
    omg,
    radius,
    mass,
    inv_mass,
    inv_inertia,
    n_sys,
    first_top,
    pi,
    pj,
    start,
    tstart,
    tlist,
    hist,
    par,
    drive,
    clock,
    fx,
    fy,
    fn,
    ft,
):
    """Store dt^2/2 a of the current state in g[2] and gw[2] (histories untouched)."""
    h = 0.5 * par[DT] ** 2
    pair_forces(pos, vel, omg, radius, mass, n_sys, pi, pj, hist.copy(), par, fx, fy, fn, ft)
    for i in range(n_sys):
        sx, sy, st = particle_force(i, start, tstart, tlist, fx, fy, ft)
        g[2, i, 0] = h * sx * inv_mass[i]
        g[2, i, 1] = h * sy * inv_mass[i]
        g[2, i, 2] = -h * radius[i] * st * inv_inertia[i]
    if gw.shape[1] > 0:
        wx, wy = body_force(first_top, pos.shape[0], tstart, tlist, fx, fy)
        gw[2, 0, 0] = h * (wx + drive[K_S] * (clock[ANCHOR] - gw[0, 0, 0])) / drive[WALL_MASS]
        gw[2, 0, 1] = h * (wy - drive[P_FORCE]) / drive[WALL_MASS]


@njit(cache=True, nogil=True)
def _deepest(pos, radius, pi, pj, lx):
    best = -1
    deepest = 0.0
    for k in range(pi.shape[0]):
        dx = pos[pi[k], 0] - pos[pj[k], 0]
        dx -= lx * round(dx / lx)
        dy = pos[pi[k], 1] - pos[pj[k], 1]
        delta = radius[pi[k]] + radius[pj[k]] - math.sqrt(dx * dx + dy * dy)
        if delta > deepest:
            deepest = delta
            best = pi[k]
    return best
