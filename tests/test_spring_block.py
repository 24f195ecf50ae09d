"""The spring-block estimate (stickslip.analysis.spring_block) against a block on a spring
integrated with scipy: static/kinetic Coulomb friction regularised in v, driven at v_s,
its slips found by stickslip.analysis.slips.detect_slips."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

from stickslip.analysis.slips import EVENT_COLUMNS, SlipDetection, detect_slips
from stickslip.analysis.spring_block import (
    ARREST_CUT,
    arrest_summary,
    classify_slips,
    spring_slip,
    unloading_distance,
)

# block and friction: w = sqrt(K_S / M) = 0.1 / tau_c, a half period of 31.4 tau_c;
# F_S - F_K = 0.01: a drop of 0.02, a quasi-static peak of 0.1 d / tau_c
M, K_S, F_S, F_K = 1.0, 1e-2, 0.1, 0.09
V_EPS, V_C = 1e-7, 1e-5  # friction = F_s tanh(v / V_EPS) at rest, F_k from v >> V_C on
DT = 0.02  # sample spacing (tau_c)
DETECT = SlipDetection(v_rough=1e-3, v_fine=1e-4, end_window=1, min_separation=10.0)


def block(v_s, t_end, barrier=math.inf, f0=0.098):
    """(time, x, v_x, spring force) of the block from rest with the spring at f0; from
    x = barrier on, the friction rises by 10 F_s (over 1e-3 d): the material stops it."""
    anchor0 = f0 / K_S

    def rhs(t, y):
        x, v = y
        spring = K_S * (anchor0 + v_s * t - x)
        level = F_K + (F_S - F_K) * math.exp(-abs(v) / V_C)
        if barrier < math.inf:
            level += 10 * F_S * 0.5 * (1 + math.tanh((x - barrier) / 1e-3))
        return [v, (spring - math.tanh(v / V_EPS) * level) / M]

    t = np.arange(0.0, t_end, DT)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0], method="Radau", t_eval=t, rtol=1e-9,
                    atol=1e-12, max_step=1.0)  # fmt: skip
    assert sol.success
    x, v = sol.y
    return t, x, v, K_S * (anchor0 + v_s * t - x)


def slips(v_s, t_end, **kw):
    t, x, v, force = block(v_s, t_end, **kw)
    return detect_slips(t, v, x=x, spring_force=force, params=DETECT).table


def test_formulas_quasi_static_limit_and_drop_identity():
    """v_s -> 0: T = pi sqrt(M / k_s), v_p = Delta_f / (2 sqrt(M k_s)), travel Delta_f / k_s;
    at any v_s the drop k_s (a + R) is the one given, and the spring-arrested travel is at
    least the unloading distance of its peak; drops below v_s sqrt(M k_s) give NaN."""
    est = spring_slip(0.02, K_S, M)
    assert est["duration"] == pytest.approx(math.pi * math.sqrt(M / K_S))
    assert est["peak"] == pytest.approx(0.02 / (2 * math.sqrt(M * K_S)))
    assert est["travel"] == pytest.approx(0.02 / K_S)
    assert est["weakening"] == pytest.approx(0.01)
    for v_s in (1e-4, 1e-2, 0.05, 0.19):  # b = v_s / w up to 0.95 D
        e = spring_slip(0.02, K_S, M, v_s)
        assert K_S * (e["weakening"] / K_S + e["amplitude"]) == pytest.approx(0.02)
        assert e["travel"] >= unloading_distance(e["peak"], K_S, M) * (1 - 1e-12)
    assert np.isnan(spring_slip(0.99 * 0.2 * math.sqrt(M * K_S), K_S, M, 0.2)["duration"])


@pytest.mark.parametrize("v_s", [1e-3, 0.05], ids=["slow", "fast"])
def test_integrated_spring_block_slips_match_the_estimate(v_s):
    """Every slip of the integrated block (spring-arrested by construction) has the
    predicted duration, peak and travel within 5 % (0.4 % here) and is classified
    'spring'. 'fast': v_s / (w a) = 0.5, far from the quasi-static limit (ratio of the
    travel to the unloading distance 1.26)."""
    reload = 2 * (F_S - F_K) / (K_S * v_s)
    table = slips(v_s, (F_S - 0.098) / (K_S * v_s) + reload + 100.0)
    out = classify_slips(table, K_S, M, v_s=v_s)
    done = out[table["ended"]]
    assert len(done) == 2
    for column in ("duration_ratio", "peak_ratio", "travel_ratio"):
        assert np.all(np.abs(done[column] - 1) < 0.05), column
    assert list(done["arrest"]) == ["spring", "spring"]
    assert done["unloading_ratio"].min() >= 1 - 1e-3
    summary = arrest_summary(out)
    assert summary["slips"] == 2 and summary["material_fraction"] == 0.0
    assert summary["spring_duration_ratio"] == pytest.approx(1, abs=0.05)


def test_a_slip_the_material_stops_early_is_material():
    """A friction barrier a tenth of the spring-arrested travel 2 a ahead stops the block
    at the phase phi of its swing where a (1 - cos phi) = 0.2 a: its travel over the
    unloading distance is tan(phi / 2) / 2 = 0.17 (module doc), below the cut:
    'material', and the slip is over in a fifth of the spring's half period."""
    f0 = 0.0999  # above the friction's peak (0.0995): it slides off at once
    a = (f0 - F_K) / K_S
    table = slips(1e-3, 40.0, barrier=0.2 * a, f0=f0)
    out = classify_slips(table, K_S, M, v_s=1e-3)
    assert len(out) == 1 and out["arrest"].iloc[0] == "material"
    phi = math.acos(1 - out["x_advance"].iloc[0] / a)
    assert out["unloading_ratio"].iloc[0] == pytest.approx(math.tan(phi / 2) / 2, rel=0.05)
    assert out["unloading_ratio"].iloc[0] == pytest.approx(0.17, abs=0.01)
    assert out["duration_ratio"].iloc[0] < 0.25


def test_synthetic_table_travel_a_tenth_of_the_unloading_distance_is_material():
    """Travel 0.1 L_u: 'material'; L_u: 'spring'; either side of the cut; an unended slip
    has no arrest; the summary counts the classified ones."""
    peak, k_s, mass = 2e-2, math.pi**2 / 2 / 400, 32.0
    lu = 2 * peak * math.sqrt(mass / k_s)
    ratios = [0.1, 1.0, ARREST_CUT * 0.99, ARREST_CUT * 1.01, np.nan]
    table = pd.DataFrame(np.nan, index=range(5), columns=list(EVENT_COLUMNS))
    table["x_advance"] = [r * lu for r in ratios]
    table["peak_vx"] = [peak] * 4 + [np.nan]
    table["force_drop"] = table["x_advance"] * k_s
    table["duration"] = 12.0
    out = classify_slips(table, k_s, mass)
    assert out["unloading"].iloc[0] == pytest.approx(lu)
    assert list(out["arrest"][:4]) == ["material", "spring", "material", "spring"]
    assert pd.isna(out["arrest"].iloc[4])
    summary = arrest_summary(out)
    assert (summary["slips"], summary["material"]) == (4, 2)
    assert summary["material_fraction"] == 0.5
