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

from numba import njit

from stickslip.dem.space import min_image
from stickslip.dem.threads import block_share

# indices into the parameter vector of the kernels
K_N, K_T, G0, G1, GT_RATIO, MU, MU_WALL, DT, LX, RESCALE_DASHPOT = range(10)
N_PARAMS = 10


REACH, DAMP_N, DAMP_T = range(3)  # rows of the per-pair coefficients
N_COEFFICIENTS = 3
X, Y, VX, VY, OMEGA, RADIUS, MASS = range(7)  # columns of a particle's row (dem.system)
# rows of the pair loop's work array: what a pair reads, then its overlap and force on i
DX, DY, DVX, DVY, SPIN, OVERLAP, PAIR_FX, PAIR_FY = range(8)
N_WORK = 8
FX, FY, FT = range(3)  # columns of a pair's force row, 4 wide (one pair, one half line)
N_FORCE_COLUMNS = 4


@njit(cache=True, nogil=True)
def pair_coefficients(pi, pj, radius, mass, n_sys, par, coef):
    """What depends on pair k alone, into coef[:, k]: REACH = R_i + R_j, DAMP_N =
    gamma_n m_eff, DAMP_T = (gamma_t / gamma_n) gamma_n m_eff (m_eff = m_i for a wall
    pair; gamma_n from the damping convention's g0 + g1 sqrt(k_n / m_eff)). Computed once
    per pair list with the expressions a step would evaluate, so forces are the same bits."""
    kn, g0, g1 = par[K_N], par[G0], par[G1]
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        meff = mass[i] if j >= n_sys else mass[i] * mass[j] / (mass[i] + mass[j])
        gamma_n = g0 + g1 * math.sqrt(kn / meff) if g1 != 0.0 else g0
        coef[REACH, k] = radius[i] + radius[j]
        coef[DAMP_N, k] = gamma_n * meff
        coef[DAMP_T, k] = par[GT_RATIO] * gamma_n * meff


PAIR_BLOCK = 512  # about this many pairs a block of the pair loop (threads.even_blocks)


# "numpy" errors (in every kernel that inlines pair_block): a division by zero gives inf
# (then NaN forces, caught as a blow-up) instead of a check in the loop that would keep it
# from vectorising
@njit(cache=True, nogil=True, error_model="numpy")
def pair_forces(rows, coef, n_sys, pi, pj, hist, par, work, fn, ft, touch, forces,
                member, members):  # fmt: skip
    """Forces of every listed pair; updates the histories xi. Returns the largest overlap.

    rows: (n, 8) the particles' rows (X, Y, VX, VY, OMEGA, RADIUS, ...; dem.system);
    coef: (N_COEFFICIENTS, P) `pair_coefficients`; pi, pj, hist: (P,); par: parameter
    vector; work: (N_WORK, P) scratch; outputs fn, ft: (P,), touch (P,) uint8: 1 if the
    pair overlaps (a pair not touching gets zero forces and xi = 0), and forces (P,
    N_FORCE_COLUMNS): the force on i (fx, fy) and ft, a row a pair, for the particles'
    sums (`particle_force`, which reads a pair's three in one cache line); member of
    members: the share of the blocks to compute (0 of 1: all; the step loop's thread
    team shares them out, dem.step).

    Block by block of about PAIR_BLOCK pairs (`pair_block`), two passes:
    the first copies what a pair reads of its two particles into `work` in list order;
    the second, branch-free, computes every pair's law and keeps the results of the
    touching ones, so that it vectorises. Each quantity is the same expression in the
    same order as a pair-by-pair loop evaluates, so the bits are those of one.
    """
    worst = 0.0
    first, end, size = block_share(pi.shape[0], PAIR_BLOCK, member, members)
    for b in range(first, end):
        worst = max(worst, pair_block(b * size, size, rows, coef, n_sys, pi, pj, hist, par,
                                      work, fn, ft, touch, forces))  # fmt: skip
    return worst


@njit(inline="always")
def pair_block(lo, size, rows, coef, n_sys, pi, pj, hist, par, work, fn, ft, touch, forces):
    """`pair_forces` on the block of pairs lo..lo+size-1 (cut at the list's end): its
    largest overlap."""
    n_pairs = pi.shape[0]
    lo = min(lo, n_pairs)
    hi = min(lo + size, n_pairs)
    w = (work[DX, lo:hi], work[DY, lo:hi], work[DVX, lo:hi], work[DVY, lo:hi],
         work[SPIN, lo:hi], work[OVERLAP, lo:hi], work[PAIR_FX, lo:hi],
         work[PAIR_FY, lo:hi])  # fmt: skip
    _gather_pairs(rows, pi[lo:hi], pj[lo:hi], par[LX], w)
    outputs = (hist[lo:hi], fn[lo:hi], ft[lo:hi], touch[lo:hi])
    _contact_law(w, coef[REACH, lo:hi], coef[DAMP_N, lo:hi], coef[DAMP_T, lo:hi],
                 pj[lo:hi], n_sys, par, outputs)  # fmt: skip
    overlap = w[OVERLAP]
    block_worst = 0.0
    for k in range(hi - lo):
        block_worst = max(block_worst, overlap[k])
    fx, fy = w[PAIR_FX], w[PAIR_FY]
    for k in range(hi - lo):
        forces[lo + k, FX] = fx[k]
        forces[lo + k, FY] = fy[k]
        forces[lo + k, FT] = ft[lo + k]
    return block_worst


@njit(inline="always")
def _gather_pairs(rows, pi, pj, lx, w):
    """What pairs pi[k], pj[k] read of their particles' rows, into the work rows w."""
    dx, dy, dvx, dvy, spin = w[DX], w[DY], w[DVX], w[DVY], w[SPIN]
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx[k] = min_image(rows[i, X] - rows[j, X], lx)
        dy[k] = rows[i, Y] - rows[j, Y]
        dvx[k] = rows[i, VX] - rows[j, VX]
        dvy[k] = rows[i, VY] - rows[j, VY]
        spin[k] = rows[i, RADIUS] * rows[i, OMEGA] + rows[j, RADIUS] * rows[j, OMEGA]


@njit(inline="always")
def _contact_law(w, reach_k, damp_n_k, damp_t_k, pj, n_sys, par, outputs):
    """The contact law of the pairs gathered into the work rows w (module docstring);
    a pair with pj >= n_sys touches a wall particle (friction mu_wall). Writes w[OVERLAP],
    the force on i into w[PAIR_FX], w[PAIR_FY], and outputs (hist, fn, ft, touch),
    updating hist."""
    kn, kt, dt = par[K_N], par[K_T], par[DT]
    mu, mu_wall, rescale = par[MU], par[MU_WALL], par[RESCALE_DASHPOT]
    hist, fn, ft, touch = outputs
    overlap, fx, fy = w[OVERLAP], w[PAIR_FX], w[PAIR_FY]
    for k in range(reach_k.shape[0]):
        dx, dy, dvx, dvy = w[DX][k], w[DY][k], w[DVX][k], w[DVY][k]
        reach = reach_k[k]
        r2 = dx * dx + dy * dy
        on = r2 < reach * reach  # a NaN distance is no contact: a blow-up stays local
        r = math.sqrt(r2)
        inv_r = 1.0 / r
        nx = dx * inv_r
        ny = dy * inv_r
        vn = dvx * nx + dvy * ny
        vt = -dvx * ny + dvy * nx - w[SPIN][k]
        f_n = max(kn * (reach - r) - damp_n_k[k] * vn, 0.0)
        xi = hist[k] + vt * dt
        damp_t = damp_t_k[k] * vt
        f_t = -kt * xi - damp_t
        limit = (mu_wall if pj[k] >= n_sys else mu) * f_n
        slides = abs(f_t) > limit
        f_c = math.copysign(limit, f_t)
        on_limit = f_c + damp_t if rescale != 0.0 else f_c  # what the spring holds
        xi_c = 0.0 if kt <= 0 else -on_limit / kt  # one division (-x/k is -(x/k) exactly)
        f_t = f_c if slides else f_t
        xi = xi_c if slides else xi
        touch[k] = on
        overlap[k] = reach - r if on else 0.0
        fx[k] = f_n * nx - f_t * ny if on else 0.0
        fy[k] = f_n * ny + f_t * nx if on else 0.0
        fn[k] = f_n if on else 0.0
        ft[k] = f_t if on else 0.0
        hist[k] = xi if on else 0.0


@njit(inline="always")
def particle_force(q, start, tstart, tlist, forces):
    """(F_x, F_y, sum of F_t) on particle q from the pairs' force rows, summed over its
    pairs in a fixed order. The torque on q is -R_q times the returned sum of F_t.
    """
    sx = 0.0
    sy = 0.0
    st = 0.0
    for k in range(start[q], start[q + 1]):
        sx += forces[k, FX]
        sy += forces[k, FY]
        st += forces[k, FT]
    for m in range(tstart[q], tstart[q + 1]):
        k = tlist[m]
        sx -= forces[k, FX]
        sy -= forces[k, FY]
        st += forces[k, FT]
    return sx, sy, st


@njit(cache=True, nogil=True)
def body_force(first, last, tstart, tlist, forces):
    """Total contact force (x, y) on the particles first..last-1 (all are pj of their pairs)."""
    sx = 0.0
    sy = 0.0
    for q in range(first, last):
        for m in range(tstart[q], tstart[q + 1]):
            sx -= forces[tlist[m], FX]
            sy -= forces[tlist[m], FY]
    return sx, sy
