"""Contact forces: linear spring-dashpot normal force, Cundall-Strack tangential spring.

For a pair (i, j): n = (r_i - r_j)/|r_i - r_j| (minimum image in x), t = (-n_y, n_x),
overlap delta = R_i + R_j - |r_i - r_j|, relative velocities
    v_n = (v_i - v_j).n,    v_t = (v_i - v_j).t - (R_i w_i + R_j w_j).
    F_n = max(0, k_n delta - gamma_n m_eff v_n)
    xi <- xi + v_t dt,   F_t* = -k_t xi - gamma_t m_eff v_t,
    |F_t*| > mu F_n:  F_t = mu F_n sign(F_t*), and xi = -F_t / k_t (the spring alone sits
    on the limit) or, with the `spring_dashpot` rescale, xi = -(F_t + gamma_t m_eff v_t)/k_t
    (spring plus dashpot on the limit, as LAMMPS's granular styles do)
The force on i is F_n n + F_t t, its torque -R_i F_t; j gets the opposite force and the
torque -R_j F_t. m_eff = m_i m_j/(m_i + m_j), or m_i when j is a wall particle.
gamma_n = g0 + g1 sqrt(k_n / m_eff): g1 = 0 for the Kondic convention, g0 = 0 for exact e.
"""

from __future__ import annotations

import math

from numba import njit, prange

from stickslip.dem.space import min_image

# indices into the parameter vector of the kernels
K_N, K_T, G0, G1, GT_RATIO, MU, MU_WALL, DT, LX, RESCALE_DASHPOT = range(10)
N_PARAMS = 10


REACH, DAMP_N, DAMP_T = range(3)  # columns of the per-pair coefficients
N_COEFFICIENTS = 3


@njit(cache=True, nogil=True)
def pair_coefficients(pi, pj, radius, mass, n_sys, par, coef):
    """What depends on pair k alone, into coef[k]: REACH = R_i + R_j, DAMP_N =
    gamma_n m_eff, DAMP_T = (gamma_t / gamma_n) gamma_n m_eff (m_eff = m_i for a wall
    pair; gamma_n from the damping convention's g0 + g1 sqrt(k_n / m_eff)). Computed once
    per pair list with the expressions a step would evaluate, so forces are the same bits."""
    kn, g0, g1 = par[K_N], par[G0], par[G1]
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        meff = mass[i] if j >= n_sys else mass[i] * mass[j] / (mass[i] + mass[j])
        gamma_n = g0 + g1 * math.sqrt(kn / meff) if g1 != 0.0 else g0
        coef[k, REACH] = radius[i] + radius[j]
        coef[k, DAMP_N] = gamma_n * meff
        coef[k, DAMP_T] = par[GT_RATIO] * gamma_n * meff


@njit(inline="always")
def _pair(k, pos, vel, omg, radius, coef, n_sys, pi, pj, hist, par):
    """Physics of pair k: (touching, overlap, F_x on i, F_y on i, F_n, F_t, new history
    xi). A pair not touching has overlap 0, zero forces and xi = 0."""
    kn, kt = par[K_N], par[K_T]
    i = pi[k]
    j = pj[k]
    dx = min_image(pos[i, 0] - pos[j, 0], par[LX])
    dy = pos[i, 1] - pos[j, 1]
    reach = coef[k, REACH]
    r2 = dx * dx + dy * dy
    if not r2 < reach * reach:  # a NaN distance is no contact: a blow-up stays local
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r = math.sqrt(r2)
    inv_r = 1.0 / r
    nx = dx * inv_r
    ny = dy * inv_r
    wall = j >= n_sys
    dvx = vel[i, 0] - vel[j, 0]
    dvy = vel[i, 1] - vel[j, 1]
    vn = dvx * nx + dvy * ny
    vt = -dvx * ny + dvy * nx - (radius[i] * omg[i] + radius[j] * omg[j])
    f_n = max(kn * (reach - r) - coef[k, DAMP_N] * vn, 0.0)
    xi = hist[k] + vt * par[DT]
    damp_t = coef[k, DAMP_T] * vt
    f_t = -kt * xi - damp_t
    limit = (par[MU_WALL] if wall else par[MU]) * f_n
    if abs(f_t) > limit:
        f_t = math.copysign(limit, f_t)
        if kt <= 0:
            xi = 0.0
        elif par[RESCALE_DASHPOT] != 0.0:
            xi = -(f_t + damp_t) / kt
        else:
            xi = -f_t / kt
    return True, reach - r, f_n * nx - f_t * ny, f_n * ny + f_t * nx, f_n, f_t, xi


def _pair_forces(pos, vel, omg, radius, coef, n_sys, pi, pj, hist, par, fx, fy, fn, ft, touch):
    """Forces of every listed pair; updates the histories xi. Returns the largest overlap.

    pos, vel: (n, 2); omg, radius: (n,); coef: (P, 3) `pair_coefficients`; pi, pj, hist:
    (P,); par: parameter vector;
    outputs fx, fy (force on i), fn, ft: (P,), touch (P,) uint8: 1 if the pair overlaps.
    """
    worst = 0.0
    for k in prange(pi.shape[0]):
        touch[k], delta, fx[k], fy[k], fn[k], ft[k], hist[k] = _pair(
            k, pos, vel, omg, radius, coef, n_sys, pi, pj, hist, par
        )
        worst = max(worst, delta)
    return worst


# one thread runs the serial build: a parallel region costs about a microsecond even then
pair_forces = njit(parallel=True, cache=True, nogil=True)(_pair_forces)
pair_forces_serial = njit(cache=True, nogil=True)(_pair_forces)


@njit(inline="always")
def particle_force(q, start, tstart, tlist, fx, fy, ft):
    """(F_x, F_y, sum of F_t) on particle q, summed over its pairs in a fixed order.

    The torque on q is -R_q times the returned sum of F_t.
    """
    sx = 0.0
    sy = 0.0
    st = 0.0
    for k in range(start[q], start[q + 1]):
        sx += fx[k]
        sy += fy[k]
        st += ft[k]
    for m in range(tstart[q], tstart[q + 1]):
        k = tlist[m]
        sx -= fx[k]
        sy -= fy[k]
        st += ft[k]
    return sx, sy, st


@njit(cache=True, nogil=True)
def body_force(first, last, tstart, tlist, fx, fy):
    """Total contact force (x, y) on the particles first..last-1 (all are pj of their pairs)."""
    sx = 0.0
    sy = 0.0
    for q in range(first, last):
        for m in range(tstart[q], tstart[q + 1]):
            sx -= fx[tlist[m]]
            sy -= fy[tlist[m]]
    return sx, sy
