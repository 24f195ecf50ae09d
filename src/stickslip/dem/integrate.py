"""Time integrators over scaled derivative arrays (numba kernels, one particle at a time).

State g has shape (5, n, d): g[k] = dt^k / k! * d^k q / dt^k for each coordinate q.
Gear's fourth-order (five-value) predictor-corrector for second-order equations
(Allen & Tildesley, Appendix E): predict by the Taylor (Pascal) matrix, evaluate the
acceleration a at the prediction, then correct every g[k] by c_k (dt^2/2 a - g[2]) with
c = (19/120, 3/4, 1, 1/2, 1/12).
Velocity Verlet uses g[0..2] only: g[1] is the half-kicked dt*v when forces are evaluated,
so velocity-dependent forces see v(t + dt/2), as in LAMMPS.
"""

from __future__ import annotations

from numba import njit

GEAR_C0, GEAR_C1, GEAR_C3, GEAR_C4 = 19.0 / 120.0, 0.75, 0.5, 1.0 / 12.0


@njit(inline="always")
def predict(g, i, gear):
    """Predict particle i's scaled derivatives in place (Gear) or half-kick and drift."""
    for d in range(g.shape[2]):
        if gear:
            g0, g1, g2, g3, g4 = g[0, i, d], g[1, i, d], g[2, i, d], g[3, i, d], g[4, i, d]
            g[0, i, d] = g0 + g1 + g2 + g3 + g4
            g[1, i, d] = g1 + 2.0 * g2 + 3.0 * g3 + 4.0 * g4
            g[2, i, d] = g2 + 3.0 * g3 + 6.0 * g4
            g[3, i, d] = g3 + 4.0 * g4
        else:
            g[1, i, d] += g[2, i, d]
            g[0, i, d] += g[1, i, d]


@njit(inline="always")
def correct(g, i, d, acc, half_dt2, gear):
    """Correct coordinate d of particle i with its acceleration acc at the prediction."""
    if gear:
        corr = half_dt2 * acc - g[2, i, d]
        g[0, i, d] += GEAR_C0 * corr
        g[1, i, d] += GEAR_C1 * corr
        g[2, i, d] += corr
        g[3, i, d] += GEAR_C3 * corr
        g[4, i, d] += GEAR_C4 * corr
    else:
        g[2, i, d] = half_dt2 * acc
        g[1, i, d] += g[2, i, d]
