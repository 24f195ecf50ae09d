"""Time integrators over scaled derivative arrays (numba kernels).

State g has shape (5, n, d): g[k] = dt^k / k! * d^k q / dt^k for each coordinate q.
Gear's fourth-order (five-value) predictor-corrector for second-order equations
(Allen & Tildesley, Appendix E): predict by the Taylor (Pascal) matrix, evaluate the
acceleration a at the prediction, then correct every g[k] by c_k (dt^2/2 a - g[2]) with
c = (19/120, 3/4, 1, 1/2, 1/12).
Velocity Verlet uses g[0..2] only: g[1] is the half-kicked dt*v when forces are evaluated,
so velocity-dependent forces see v(t + dt/2), as in LAMMPS.
The kernels run over the flattened coordinates, so they vectorise.
"""

from __future__ import annotations

from numba import njit, prange

GEAR_C0, GEAR_C1, GEAR_C3, GEAR_C4 = 19.0 / 120.0, 0.75, 0.5, 1.0 / 12.0


@njit(inline="always")
def predict_at(f, c, gear):
    """Predict column c of the flat scaled derivatives f (5, m) in place: Gear's Taylor
    step, or Verlet's half-kick and drift."""
    if gear:
        g0, g1, g2, g3, g4 = f[0, c], f[1, c], f[2, c], f[3, c], f[4, c]
        f[0, c] = g0 + g1 + g2 + g3 + g4
        f[1, c] = g1 + 2.0 * g2 + 3.0 * g3 + 4.0 * g4
        f[2, c] = g2 + 3.0 * g3 + 6.0 * g4
        f[3, c] = g3 + 4.0 * g4
    else:
        f[1, c] += f[2, c]
        f[0, c] += f[1, c]


@njit(inline="always")
def correct_at(f, c, acc, h, gear):
    """Correct column c of f with the acceleration acc (h = dt^2 / 2)."""
    if gear:
        corr = h * acc - f[2, c]
        f[0, c] += GEAR_C0 * corr
        f[1, c] += GEAR_C1 * corr
        f[2, c] += corr
        f[3, c] += GEAR_C3 * corr
        f[4, c] += GEAR_C4 * corr
    else:
        f[2, c] = h * acc
        f[1, c] += f[2, c]


def _predict(g, gear):
    """Predict all scaled derivatives in place (Gear), or half-kick and drift (Verlet)."""
    f = g.reshape(5, -1)
    for c in prange(f.shape[1]):
        predict_at(f, c, gear)


def _correct(g, acc, dt, gear):
    """Correct the prediction with the accelerations acc (same shape as g[0])."""
    f = g.reshape(5, -1)
    a = acc.reshape(-1)
    h = 0.5 * dt * dt
    for c in prange(f.shape[1]):
        correct_at(f, c, a[c], h, gear)


# the particles' versions run in parallel; the top wall's (two coordinates) do not
predict = njit(parallel=True, cache=True, nogil=True)(_predict)
correct = njit(parallel=True, cache=True, nogil=True)(_correct)
predict_serial = njit(cache=True, nogil=True)(_predict)
correct_serial = njit(cache=True, nogil=True)(_correct)
