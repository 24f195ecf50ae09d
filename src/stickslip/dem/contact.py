"""Contact forces: linear spring-dashpot normal force, Cundall-Strack tangential spring.

For a pair (i, j): n = (r_i - r_j)/|r_i - r_j| (minimum image in x), t = (-n_y, n_x),
overlap delta = R_i + R_j - |r_i - r_j|, relative velocities
    v_n = (v_i - v_j).n,    v_t = (v_i - v_j).t - (R_i w_i + R_j w_j).
    F_n = max(0, k_n delta - gamma_n m_eff v_n)
    xi <- xi + v_t dt,   F_t* = -k_t xi - gamma_t m_eff v_t,
    |F_t*| > mu F_n:  F_t = mu F_n sign(F_t*), xi = -F_t / k_t (the spring sits on the limit)
The force on i is F_n n + F_t t, its torque -R_i F_t; j gets the opposite force and the
torque -R_j F_t. m_eff = m_i m_j/(m_i + m_j), or m_i when j is a wall particle.
gamma_n = g0 + g1 sqrt(k_n / m_eff): g1 = 0 for the Kondic convention, g0 = 0 for exact e.
"""

from __future__ import annotations

import math

from numba import njit, prange

from stickslip.dem.space import min_image

# indices into the parameter vector of the kernels
K_N, K_T, G0, G1, GT_RATIO, MU, MU_WALL, DT, LX = range(9)
N_PARAMS = 9


@njit(parallel=True, cache=True, nogil=True)
def pair_forces(pos, vel, omg, radius, mass, n_sys, pi, pj, hist, par, fx, fy, fn, ft):
    """Forces of every listed pair; updates the histories xi. Returns the largest overlap.

    pos, vel: (n, 2); omg, radius, mass: (n,); pi, pj, hist: (P,); par: parameter vector;
    outputs fx, fy (force on i), fn, ft: (P,). Pairs not touching get zero force and xi = 0.
    """
    kn, kt, g0, g1 = par[K_N], par[K_T], par[G0], par[G1]
    gt_ratio, dt, lx = par[GT_RATIO], par[DT], par[LX]
    mu, mu_wall = par[MU], par[MU_WALL]
    inv_kt = 1.0 / kt if kt > 0 else 0.0
    worst = 0.0
    for k in prange(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx = min_image(pos[i, 0] - pos[j, 0], lx)
        dy = pos[i, 1] - pos[j, 1]
        reach = radius[i] + radius[j]
        r2 = dx * dx + dy * dy
        if r2 >= reach * reach:
            hist[k] = 0.0
            fx[k] = 0.0
            fy[k] = 0.0
            fn[k] = 0.0
            ft[k] = 0.0
            continue
        r = math.sqrt(r2)
        inv_r = 1.0 / r
        nx = dx * inv_r
        ny = dy * inv_r
        delta = reach - r
        worst = max(worst, delta)
        wall = j >= n_sys
        meff = mass[i] if wall else mass[i] * mass[j] / (mass[i] + mass[j])
        gamma_n = g0 + g1 * math.sqrt(kn / meff) if g1 != 0.0 else g0
        dvx = vel[i, 0] - vel[j, 0]
        dvy = vel[i, 1] - vel[j, 1]
        vn = dvx * nx + dvy * ny
        vt = -dvx * ny + dvy * nx - (radius[i] * omg[i] + radius[j] * omg[j])
        f_n = max(kn * delta - gamma_n * meff * vn, 0.0)
        xi = hist[k] + vt * dt
        f_t = -kt * xi - gt_ratio * gamma_n * meff * vt
        limit = (mu_wall if wall else mu) * f_n
        if abs(f_t) > limit:
            f_t = math.copysign(limit, f_t)
            xi = -f_t * inv_kt
        hist[k] = xi
        fx[k] = f_n * nx - f_t * ny
        fy[k] = f_n * ny + f_t * nx
        fn[k] = f_n
        ft[k] = f_t
    return worst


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
