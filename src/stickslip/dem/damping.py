"""Normal damping gamma_n from the restitution coefficient e (the `damping` conventions).

A head-on collision of a linear spring-dashpot whose force is clipped at zero,
    m_eff x'' = -k_n x - gamma_n m_eff x'    while k_n x + gamma_n m_eff x' > 0,
then free flight, depends only on the damping ratio zeta = gamma_n / (2 sqrt(k_n/m_eff)).
Its restitution e(zeta) and duration follow from the closed-form solution
x(t) = v0 (exp(s1 t) - exp(s2 t)) / (s1 - s2), s1,2 = w0 (-zeta +- sqrt(zeta^2 - 1)),
(complex for zeta < 1), up to the moment t_f the force vanishes.

Conventions (gamma_n = g0 + g1 sqrt(k_n / m_eff), see dem.contact):
- "clipped": g1 = 2 zeta with e(zeta) = e: every pair type (any m_eff, wall pairs
  included) rebounds with exactly e;
- "exact": g1 = 2 zeta of the unclipped dashpot, -ln e / sqrt(pi^2 + ln^2 e) (e exactly
  without the clipping, larger with it);
- "kondic": g0 = -2 ln(e) / tau_c, one gamma_n for every pair;
- "none": no dashpot.
"""

from __future__ import annotations

import cmath
import math
from functools import lru_cache

DAMPINGS = ("clipped", "exact", "kondic", "none")


def clipped_collision(zeta: float) -> tuple[float, float]:
    """(e, w0 * duration) of a head-on collision with the clipped dashpot of ratio zeta.

    The duration runs from first touch until the overlap closes again (force-free flight
    after t_f included); w0 = sqrt(k_n / m_eff)."""
    if zeta < 0:
        raise ValueError(f"damping ratio must be >= 0, got {zeta}")
    z = zeta if abs(zeta - 1.0) > 1e-7 else 1.0 + 1e-7  # the closed form is 0/0 at 1
    root = cmath.sqrt(z * z - 1.0)
    s1, s2 = -z + root, -z - root

    def overlap(t):
        return ((cmath.exp(s1 * t) - cmath.exp(s2 * t)) / (s1 - s2)).real

    def rate(t):
        return ((s1 * cmath.exp(s1 * t) - s2 * cmath.exp(s2 * t)) / (s1 - s2)).real

    def force(t):  # k x + gamma m x' in units of m_eff w0 v0
        return overlap(t) + 2.0 * z * rate(t)

    if z == 0.0:
        return 1.0, math.pi
    from scipy.optimize import brentq  # here: importing the config stays light

    t = 1e-3
    while force(t) > 0.0:
        t *= 1.25
    t_f = brentq(force, t / 1.25, t, xtol=1e-15, rtol=1e-15)
    v_out = -rate(t_f)
    return v_out, t_f + overlap(t_f) / v_out


@lru_cache(maxsize=64)
def clipped_damping_ratio(e: float) -> float:
    """The damping ratio zeta whose clipped collision rebounds with restitution e."""
    if not 0.0 < e < 1.0:
        raise ValueError(f"restitution must lie in (0, 1), got {e}")
    from scipy.optimize import brentq

    hi = 1.0
    while clipped_collision(hi)[0] > e:
        hi *= 2.0
    return brentq(lambda z: clipped_collision(z)[0] - e, 0.0, hi, xtol=1e-15, rtol=1e-15)


def unclipped_damping_ratio(e: float) -> float:
    """The damping ratio of an unclipped linear dashpot with restitution e."""
    log_e = math.log(e)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def gamma_coefficients(damping: str, e: float, tau_c: float) -> tuple[float, float]:
    """(g0, g1) of gamma_n = g0 + g1 sqrt(k_n / m_eff) for a convention (module doc);
    tau_c: the undamped small-small collision time."""
    if damping == "clipped":
        return 0.0, 2.0 * clipped_damping_ratio(e)
    if damping == "exact":
        return 0.0, 2.0 * unclipped_damping_ratio(e)
    if damping == "kondic":
        return -2.0 * math.log(e) / tau_c, 0.0
    if damping == "none":
        return 0.0, 0.0
    raise ValueError(f"unknown damping {damping!r} (choose from {', '.join(DAMPINGS)})")


# Linear stability of the integrators for a damped mode x'' = -w0^2 x - c x' at the
# contact stiffness of the cell (w0 dt < 0.1): Gear's five-value corrector contracts for
# c dt < 0.30 (either c0; validation/gear.py), velocity Verlet for c dt < 2.
STABLE_DAMPING = {"gear": 0.30, "verlet": 2.0}
MODE_CONTACTS = 3  # contacts damping one mode of a disk together (docs/physics.md)


def fastest_contact_mode(damping: str, e: float, k_n: float, tau_c: float, gt_ratio: float,
                         large_mass: float, free_wall: bool) -> float:  # fmt: skip
    """Rate (1/tau_c) of the fastest damped relative mode of one contact, over the pair
    types of the cell (small m = 1, large m = large_mass, wall disks small): the normal
    mode damps at gamma_n, the tangential one with both spins at gamma_t m_eff (1/m_i +
    R_i^2/I_i + 1/m_j + R_j^2/I_j) = 3 gamma_t (a locked wall disk adds nothing, a free
    one 2 gamma_t m_i / m_w)."""
    g0, g1 = gamma_coefficients(damping, e, tau_c)
    fastest = 0.0
    for m_i in (1.0, large_mass):
        partners = [(m_i * m_j / (m_i + m_j), 3.0) for m_j in (1.0, large_mass)]
        partners.append((m_i, 3.0 + (2.0 * m_i if free_wall else 0.0)))  # wall disk m = 1
        for m_eff, tangential in partners:
            gamma_n = g0 + g1 * math.sqrt(k_n / m_eff)
            fastest = max(fastest, gamma_n, tangential * gt_ratio * gamma_n)
    return fastest


def stable_dt(integrator: str, fastest_mode: float) -> float:
    """Largest dt at which the integrator stays stable with this damping (inf if none)."""
    rate = MODE_CONTACTS * fastest_mode
    return STABLE_DAMPING[integrator] / rate if rate > 0 else math.inf
