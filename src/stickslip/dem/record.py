"""What a production sample records, written by compiled code (numba kernels; no I/O).

wall_state       the top wall's x, y, v_x, v_y, a_x, a_y, spring force and anchor (a
                 flexible wall's: the means over its disks)
kinematics_into  positions, velocities, spins of every particle into given arrays
touching_into    the touching pairs and their forces into given contact columns
produce          sample after sample: advance sample_every steps, write the sample's wall
                 row and, every frame_every-th sample, its frame into `Buffers`; returns
                 when the samples are done, the buffers are full, or the step loop stops
                 (rebuild or blow-up). The caller (dem.system.System.record) rebuilds and
                 calls again, so a sample is written exactly as one step loop makes it.
energies         E_k of the system disks and E_p of their contacts (the relaxation's test)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from stickslip.dem import step
from stickslip.dem.contact import DT, LX
from stickslip.dem.space import min_image, wrap

FULL = 5  # a status beside dem.step's: the buffers cannot take the next sample

# fill: what a Buffers holds (wall rows, frames, contacts)
ROWS, FRAMES, CONTACTS = range(3)
# at: the progress of one produce request (samples done, steps into the next sample,
# number of the next sample in the run)
DONE, INTO, SAMPLE = range(3)


class Buffers(NamedTuple):
    """Preallocated arrays that produce() writes into (S wall rows, F frames, C contacts)."""

    wall_step: np.ndarray  # (S,) int64
    wall: np.ndarray  # (9, S) float64: time (tau_c), x, y (d), vx, vy (d / tau_c),
    #                   ax, ay (d / tau_c^2), spring_force (m d / tau_c^2), anchor (d)
    step: np.ndarray  # (F,) int64
    time: np.ndarray  # (F,) float64, tau_c
    sample: np.ndarray  # (F,) int64: the frame's sample number in the run
    position: np.ndarray  # (F, n, 2) float64, d
    velocity: np.ndarray  # (F, n, 2) float32 or float64, d / tau_c
    omega: np.ndarray  # (F, n) float32 or float64, 1 / tau_c
    n_contacts: np.ndarray  # (F,) int64: contacts of each frame, in order
    i: np.ndarray  # (C,) int32
    j: np.ndarray  # (C,) int32
    fn: np.ndarray  # (C,) float64, m d / tau_c^2
    ft: np.ndarray  # (C,) float64, m d / tau_c^2
    is_wall: np.ndarray  # (C,) uint8: j is a wall particle


@njit(cache=True, nogil=True)
def wall_state(gw, clock, drive, dt):
    """(x, y, v_x, v_y, a_x, a_y, spring force, anchor) of the top wall; NaN kinematics
    and zero force for a cell without one."""
    if gw.shape[1] == 0:
        return math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, 0.0, 0.0
    x, y = _body_mean(gw, 0, 0), _body_mean(gw, 0, 1)
    anchor = clock[step.ANCHOR]
    return (x, y, _body_mean(gw, 1, 0) / dt, _body_mean(gw, 1, 1) / dt,
            _body_mean(gw, 2, 0) * 2 / dt**2, _body_mean(gw, 2, 1) * 2 / dt**2,
            drive[step.K_S] * (anchor - x), anchor)  # fmt: skip


@njit(inline="always")
def _body_mean(gw, k, d):
    """Mean of gw[k, :, d] over the wall's bodies (one: that value, bit for bit)."""
    total = gw[k, 0, d]
    for b in range(1, gw.shape[1]):
        total += gw[k, b, d]
    return total / gw.shape[1]


@njit(cache=True, nogil=True)
def kinematics_into(g, gw, gs, pos, top_off, dt, lx, positions, velocities, omega):
    """Positions (x wrapped into [0, lx)), velocities and angular velocities of every
    particle from the integrator state (dem.step.Arrays); fixed particles keep their
    place in pos."""
    n, n_sys, inv_dt = pos.shape[0], g.shape[1], 1.0 / dt
    for i in range(n_sys):
        positions[i, 0] = wrap(g[0, i, 0], lx)
        positions[i, 1] = g[0, i, 1]
        velocities[i, 0] = g[1, i, 0] * inv_dt
        velocities[i, 1] = g[1, i, 1] * inv_dt
        omega[i] = g[1, i, 2] * inv_dt
    for q in range(n_sys, n):  # wall disks: fixed ones keep their place in pos
        positions[q, 0] = wrap(pos[q, 0], lx)
        positions[q, 1] = pos[q, 1]
        velocities[q, 0] = 0.0
        velocities[q, 1] = 0.0
        omega[q] = gs[1, q - n_sys, 0] / dt if q - n_sys < gs.shape[1] else 0.0
    step.place_wall(gw, positions, velocities, n - top_off.shape[0], top_off, lx, dt)


@njit(cache=True, nogil=True)
def touching_into(a, i, j, fn, ft, is_wall, start):
    """Write the listed pairs that overlapped in the last force evaluation, with its
    forces, from index `start` on (room for every listed pair needed); returns how many."""
    pi, pj, touch, n_sys = a.pi, a.pj, a.touch, a.g.shape[1]
    m = start
    for k in range(pi.shape[0]):  # branch-free: every pair is written, the touching kept
        q = pj[k]
        i[m], j[m], fn[m], ft[m], is_wall[m] = pi[k], q, a.fn[k], a.ft[k], q >= n_sys
        m += touch[k]
    return m - start


@njit(cache=True, nogil=True)
def produce(n_samples, every, frame_every, mid_step, gear, threads, a, out, fill, at):
    """Run samples until at[DONE] == n_samples, writing each into `out` at `fill`.

    Returns (status, particle): step.OK when done, FULL when `out` cannot take the next
    sample (its steps are then already made: call again with room), or the step loop's
    status (REBUILD: rebuild and call again with mid_step; a blow-up). `fill` and `at`
    are updated in place.
    """
    dt = a.par[DT]
    while at[DONE] < n_samples:
        if at[INTO] < every:
            status, done, bad = step.advance(every - at[INTO], mid_step, gear, threads, a)
            mid_step = False
            at[INTO] += done
            if status != step.OK:
                return status, bad
        is_frame = at[SAMPLE] % frame_every == 0
        row, f, c = fill[ROWS], fill[FRAMES], fill[CONTACTS]
        if row == out.wall_step.shape[0] or (is_frame and (
                f == out.step.shape[0] or c + a.pi.shape[0] > out.i.shape[0])):  # fmt: skip
            return FULL, -1
        out.wall_step[row] = a.step[0]
        out.wall[0, row] = a.clock[step.TIME]
        state = wall_state(a.gw, a.clock, a.drive, dt)
        for col in range(8):
            out.wall[col + 1, row] = state[col]
        if is_frame:
            out.step[f], out.time[f], out.sample[f] = a.step[0], a.clock[step.TIME], at[SAMPLE]
            kinematics_into(a.g, a.gw, a.gs, a.pos, a.top_off, dt, a.par[LX],
                            out.position[f], out.velocity[f], out.omega[f])  # fmt: skip
            m = touching_into(a, out.i, out.j, out.fn, out.ft, out.is_wall, c)
            out.n_contacts[f] = m
            fill[FRAMES] += 1
            fill[CONTACTS] += m
        fill[ROWS] += 1
        at[DONE] += 1
        at[SAMPLE] += 1
        at[INTO] = 0
    return step.OK, -1


@njit(cache=True, nogil=True)
def energies(g, mass, pos, radius, pi, pj, n_sys, dt, lx, kn):
    """(E_k, E_p): translational kinetic energy of the system disks (velocities from the
    Gear/Verlet arrays g[1] / dt) and k_n delta^2 / 2 over their listed system pairs."""
    ek = 0.0
    for i in range(n_sys):
        ek += 0.5 * mass[i] * (g[1, i, 0] ** 2 + g[1, i, 1] ** 2) / dt**2
    ep = 0.0
    for k in range(pi.shape[0]):
        if pj[k] >= n_sys:
            continue
        dx = min_image(pos[pi[k], 0] - pos[pj[k], 0], lx)
        dy = pos[pi[k], 1] - pos[pj[k], 1]
        delta = radius[pi[k]] + radius[pj[k]] - math.sqrt(dx * dx + dy * dy)
        if delta > 0:
            ep += 0.5 * kn * delta * delta
    return ek, ep
