"""The restitution conventions (stickslip.dem.damping) against independent solutions and
the engine's own collisions at the production time step."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stickslip.dem.damping import (
    clipped_collision,
    clipped_damping_ratio,
    gamma_coefficients,
    unclipped_damping_ratio,
)
from stickslip.dem.system import System
from stickslip.model.config import Config
from stickslip.model.frame import BOTTOM, SYSTEM


def ode_collision(zeta: float) -> tuple[float, float]:
    """(e, w0 * duration) of the clipped collision by numerical integration (w0 = 1)."""

    def rhs(t, y):  # y = (overlap, overlap rate); force k x + gamma m x' clipped at 0
        return [y[1], -max(y[0] + 2 * zeta * y[1], 0.0)]

    def overlap_closes(t, y):
        return y[0]

    overlap_closes.terminal, overlap_closes.direction = True, -1
    sol = solve_ivp(rhs, (0, 100), [0.0, 1.0], events=overlap_closes, rtol=1e-11,
                    atol=1e-13, max_step=1e-3, first_step=1e-6)  # fmt: skip
    return -sol.y_events[0][0][1], sol.t_events[0][0]


@pytest.mark.parametrize("zeta", [0.05, 0.2553, 0.6, 0.999, 1.0, 1.3, 3.0])
def test_closed_form_collision_equals_numerical_integration(zeta):
    e, duration = clipped_collision(zeta)
    e_ode, duration_ode = ode_collision(zeta)
    assert e == pytest.approx(e_ode, rel=1e-6)
    assert duration == pytest.approx(duration_ode, rel=1e-5)


def test_critical_damping_rebounds_with_e_to_the_minus_two():
    # x = t exp(-t): the force x + 2 x' vanishes at t = 2, where x' = -exp(-2)
    assert clipped_collision(1.0)[0] == pytest.approx(math.exp(-2.0), rel=1e-6)
    assert clipped_collision(0.0) == (1.0, math.pi)


@pytest.mark.parametrize("e", [0.1, 0.3, 0.5, 0.9])
def test_clipped_ratio_inverts_the_collision(e):
    assert clipped_collision(clipped_damping_ratio(e))[0] == pytest.approx(e, rel=1e-12)


def test_clipping_needs_more_damping_than_the_unclipped_formula():
    # without the clipping the dashpot's pull at the end brings e down: 0.5 -> 0.55
    assert clipped_collision(unclipped_damping_ratio(0.5))[0] == pytest.approx(0.5503, abs=1e-4)
    assert clipped_damping_ratio(0.5) > unclipped_damping_ratio(0.5)


def test_bad_values_are_refused():
    with pytest.raises(ValueError, match="restitution"):
        clipped_damping_ratio(1.0)
    with pytest.raises(ValueError, match="unknown damping"):
        gamma_coefficients("viscous", 0.5, 1.0)


PAIRS = {  # radii, is the second a (fixed) wall disk
    "small-small": ((0.5, 0.5), False),
    "small-large": ((0.5, 0.625), False),
    "large-large": ((0.625, 0.625), False),
    "small-wall": ((0.5, 0.5), True),
    "large-wall": ((0.625, 0.5), True),
}


def engine_restitution(radii, wall, phase, dt=0.02, e=0.5, damping="clipped", v0=0.1):
    """Restitution of a head-on collision as the engine integrates it; the contact starts
    `phase` of a step after the first force evaluation."""
    v = [[v0, 0.0], [0.0 if wall else -v0, 0.0]]
    closing = v[0][0] - v[1][0]
    cfg = Config(box_width=20.0, top_wall_particles=16, threads=1, dt=dt, restitution=e,
                 damping=damping)
    x = [[5.0, 5.0], [5.0 + sum(radii) + closing * dt * phase, 5.0]]
    s = System(cfg, np.array(x), np.array(radii), np.array((SYSTEM, BOTTOM if wall else SYSTEM)),
               velocities=np.array(v))  # fmt: skip
    s.advance(int(8 / dt))
    u = s.velocities
    return (u[1, 0] - u[0, 0]) / closing


@pytest.mark.parametrize("pair", list(PAIRS))
def test_every_pair_type_rebounds_with_e_at_the_production_dt(pair):
    """The paper's constant e = 0.5 for every pair type, wall pairs included, at dt = 0.02:
    exact on average over where in a step the contact starts, within 1.6 % for any one
    (the dashpot switches on inside a step: a first-order effect of dt)."""
    radii, wall = PAIRS[pair]
    e = np.array([engine_restitution(radii, wall, p) for p in (np.arange(10) + 0.5) / 10])
    assert e.mean() == pytest.approx(0.5, rel=1e-3)
    assert np.abs(e / 0.5 - 1).max() < 0.016


@pytest.mark.parametrize("e_target", [0.1, 0.9])
def test_strong_and_weak_damping_rebound_with_e(e_target):
    e = [engine_restitution((0.5, 0.625), False, p, dt=0.002, e=e_target) for p in (0.25, 0.75)]
    assert np.mean(e) == pytest.approx(e_target, rel=2e-3)


def test_kondic_convention_gives_a_different_e_per_pair_type():
    """One gamma_n for every pair (Kovalcinova et al.): e depends on m_eff."""
    e = {p: engine_restitution(*PAIRS[p], 0.5, damping="kondic") for p in PAIRS}
    assert e["small-small"] > e["large-large"] > e["small-wall"] > e["large-wall"]
    assert e["large-wall"] < 0.4
