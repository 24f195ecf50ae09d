"""Time integrators over scaled derivative arrays (numba kernels).

State g has shape (5, n, d): g[k] = dt^k / k! * d^k q / dt^k for each coordinate q.
Gear's fourth-order (five-value) predictor-corrector for second-order equations
(Allen & Tildesley, Appendix E): predict by the Taylor (Pascal) matrix, evaluate the
acceleration a at the prediction, then correct every g[k] by c_k (dt^2/2 a - g[2]) with
c = (19/120, 3/4, 1, 1/2, 1/12).
Velocity Verlet uses g[0..2] only: g[1] is the half-kicked dt*v when forces are evaluated,
so velocity-dependent forces see v(t + dt/2), as in LAMMPS.
The kernels run over the flattened coordinates, one contiguous row per derivative
(`derivative_rows`), so that they vectorise.
"""

from __future__ import annotations

from numba import njit

GEAR_C0, GEAR_C1, GEAR_C3, GEAR_C4 = 19.0 / 120.0, 0.75, 0.5, 1.0 / 12.0


@njit(inline="always")
def derivative_rows(g, lo, hi):
    """g[0..4] of the particles lo..hi-1 of g (5, n, d), each flattened: five contiguous
    views (a loop over them vectorises; one over g[k, i, d] with i from lo does not)."""
    d = g.shape[2]
    a, b = d * lo, d * hi
    return (g[0].reshape(-1)[a:b], g[1].reshape(-1)[a:b], g[2].reshape(-1)[a:b],
            g[3].reshape(-1)[a:b], g[4].reshape(-1)[a:b])  # fmt: skip


@njit(inline="always")
def _gear_predicted(g0, g1, g2, g3, g4):
    """Gear's Taylor (Pascal-matrix) step of one coordinate's g0..g3 (g4 is unchanged)."""
    return (g0 + g1 + g2 + g3 + g4, g1 + 2.0 * g2 + 3.0 * g3 + 4.0 * g4,
            g2 + 3.0 * g3 + 6.0 * g4, g3 + 4.0 * g4)  # fmt: skip


@njit(inline="always")
def _gear_corrected(g0, g1, g2, g3, g4, corr):
    """Gear's correction of one coordinate by corr = dt^2/2 a - g2."""
    return (g0 + GEAR_C0 * corr, g1 + GEAR_C1 * corr, g2 + corr, g3 + GEAR_C3 * corr,
            g4 + GEAR_C4 * corr)  # fmt: skip


@njit(inline="always")
def predict_rows(f, gear):
    """Predict the rows f = derivative_rows(...) in place: Gear's Taylor step, or
    Verlet's half-kick and drift."""
    f0, f1, f2, f3, f4 = f
    if gear:
        for c in range(f0.shape[0]):
            f0[c], f1[c], f2[c], f3[c] = _gear_predicted(f0[c], f1[c], f2[c], f3[c], f4[c])
    else:
        for c in range(f0.shape[0]):
            f1[c] += f2[c]
            f0[c] += f1[c]


@njit(inline="always")
def correct_rows(f, acc, h, gear, then_predict):
    """Correct the rows f with the accelerations acc (flat, same length; h = dt^2 / 2),
    then (then_predict) predict the next step: element by element what a correction and
    then `predict_rows` give, in one pass."""
    f0, f1, f2, f3, f4 = f
    if gear:
        for c in range(f0.shape[0]):
            g0, g1, g2, g3, g4 = _gear_corrected(f0[c], f1[c], f2[c], f3[c], f4[c],
                                                 h * acc[c] - f2[c])  # fmt: skip
            if then_predict:
                g0, g1, g2, g3 = _gear_predicted(g0, g1, g2, g3, g4)
            f0[c], f1[c], f2[c], f3[c], f4[c] = g0, g1, g2, g3, g4
    else:
        for c in range(f0.shape[0]):
            f2[c] = h * acc[c]
            f1[c] += f2[c]
            if then_predict:
                f1[c] += f2[c]
                f0[c] += f1[c]


@njit(cache=True, nogil=True)
def predict(g, gear):
    """Predict all scaled derivatives of g in place (Gear), or half-kick and drift (Verlet)."""
    predict_rows(derivative_rows(g, 0, g.shape[1]), gear)


@njit(cache=True, nogil=True)
def correct(g, acc, dt, gear):
    """Correct the prediction g with the accelerations acc (same shape as g[0])."""
    correct_rows(derivative_rows(g, 0, g.shape[1]), acc.reshape(-1), 0.5 * dt * dt, gear, False)
