"""Evidence for the Gear corrector's first coefficient and its stability with dashpots.

    python validation/gear.py

Gear's five-value predictor-corrector for x'' = a(x, x') (Allen & Tildesley, App. E)
corrects by c = (c0, 3/4, 1, 1/2, 1/12); c0 = 19/120 for forces of positions only and
19/90, Gear's value, when forces depend on velocities. Applied to the linear test
equation x'' = -w0^2 x - c x' one step is a 5x5 matrix (the scheme is linear), so:
1. stability: the largest c dt for which every eigenvalue of that matrix stays inside
   the unit circle, for both c0 (and for velocity Verlet, whose dashpot sees v(t+dt/2));
2. accuracy: the global error at t = 10 of an undamped and of a damped oscillator, and
   its order, for both c0;
3. the clipped head-on collision (the relative coordinate of two disks, which the
   engine's scheme integrates exactly so): restitution and duration against the closed
   form (stickslip.dem.damping) as dt varies, averaged over where in a step the contact
   starts, for both c0.
Prints one table per question; docs/physics.md quotes them.
"""

from __future__ import annotations

import math
from math import comb

import numpy as np

from stickslip.dem.damping import clipped_collision, clipped_damping_ratio

C0 = {"19/120": 19 / 120, "19/90": 19 / 90}
PASCAL = np.array([[comb(j, i) if j >= i else 0 for j in range(5)] for i in range(5)], float)


def gear_matrix(w0_dt: float, c_dt: float, c0: float) -> np.ndarray:
    """One Gear step of x'' = -w0^2 x - c x' on the scaled derivatives (dt = 1)."""
    corr = np.array([-0.5 * w0_dt**2, -0.5 * c_dt, -1.0, 0.0, 0.0])
    return (np.eye(5) + np.outer([c0, 0.75, 1.0, 0.5, 1 / 12], corr)) @ PASCAL


def verlet_matrix(w0_dt: float, c_dt: float) -> np.ndarray:
    """One velocity-Verlet step as the engine takes it on (x, dt v, dt^2/2 a): kick and
    drift, forces at the half-kicked velocity, second kick."""
    kick_drift = np.array([[1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    force = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.5 * w0_dt**2, -0.5 * c_dt, 0.0]])
    second_kick = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    return second_kick @ force @ kick_drift


def stable_damping(step_matrix) -> float:
    """Largest c dt for which step_matrix(c dt) contracts (bisection on the spectral
    radius)."""
    lo, hi = 1e-6, 4.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        radius = np.abs(np.linalg.eigvals(step_matrix(mid))).max()
        lo, hi = (mid, hi) if radius < 1.0 else (lo, mid)
    return lo


def oscillator_error(dt: float, c0: float, zeta: float, w0: float = 1.0, t_end: float = 10.0):
    """|x_gear - x_exact| at t_end for x'' = -w0^2 x - 2 zeta w0 x', x(0) = 1, x'(0) = 0."""
    s = complex(-zeta * w0, w0 * math.sqrt(1 - zeta**2))
    amp = complex(1.0, -zeta / math.sqrt(1 - zeta**2))

    def exact(t, k):
        return (amp * s**k * np.exp(s * t)).real

    g = np.array([dt**k / math.factorial(k) * exact(0.0, k) for k in range(5)])
    n = round(t_end / dt)
    step = gear_matrix(w0 * dt, 2 * zeta * w0 * dt, c0)
    for _ in range(n):
        g = step @ g
    return abs(g[0] - exact(n * dt, 0))


def collision(w0_dt: float, zeta: float, phase: float, c0: float) -> tuple[float, float]:
    """(e, duration in steps) of the clipped collision integrated by Gear, the contact
    starting `phase` of a step after the first prediction (dt = 1, v0 = 1)."""
    g = np.array([phase, -1.0, 0.0, 0.0, 0.0])  # gap and its scaled derivatives
    c = np.array([c0, 0.75, 1.0, 0.5, 1 / 12])
    touching = 0
    while True:
        g = PASCAL @ g
        inside = g[0] < 0.0
        force = max(-(w0_dt**2) * g[0] - 2 * zeta * w0_dt * g[1], 0.0) if inside else 0.0
        g = g + c * (0.5 * force - g[2])
        touching += inside
        if not inside and touching and g[1] > 0:
            return g[1], touching


def main() -> None:
    print("1. largest stable damping rate x dt (x'' = -w0^2 x - c x')")
    print("   w0 dt | Gear 19/120 | Gear 19/90 | Verlet")
    for w0_dt in (0.01, 0.05, 0.1, 0.2):
        row = [
            stable_damping(lambda c, c0=c0, w=w0_dt: gear_matrix(w, c, c0)) for c0 in C0.values()
        ]
        verlet = stable_damping(lambda c, w=w0_dt: verlet_matrix(w, c))
        print(f"   {w0_dt:5.2f} | {row[0]:11.3f} | {row[1]:10.3f} | {verlet:.3f}")
    print("2. global error at t = 10 (w0 = 1) and its order")
    for zeta in (0.0, 0.3):
        for name, c0 in C0.items():
            errors = [oscillator_error(dt, c0, zeta) for dt in (0.08, 0.04, 0.02, 0.01)]
            orders = [math.log2(a / b) for a, b in zip(errors, errors[1:], strict=False)]
            print(f"   zeta {zeta}: c0 {name:6}: errors " + " ".join(f"{e:.2e}" for e in errors)
                  + "; orders " + " ".join(f"{o:.2f}" for o in orders))  # fmt: skip
    print("3. clipped small-small collision, e = 0.5, averaged over 40 contact phases")
    zeta = clipped_damping_ratio(0.5)
    e_exact, w0_duration = clipped_collision(zeta)
    w0 = math.sqrt(math.pi**2 / 2 / 0.5)
    for name, c0 in C0.items():
        for dt in (0.04, 0.02, 0.01, 0.005):
            runs = [collision(w0 * dt, zeta, p, c0) for p in (np.arange(40) + 0.5) / 40]
            e = np.array([r[0] for r in runs])
            duration = np.mean([r[1] for r in runs]) * dt * w0
            print(f"   c0 {name:6} dt {dt:5.3f}: e - e_exact {e.mean() - e_exact:+.1e} "
                  f"(spread {np.ptp(e):.1e}), duration / exact - 1 "
                  f"{duration / w0_duration - 1:+.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
