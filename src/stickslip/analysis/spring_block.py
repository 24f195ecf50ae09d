"""The spring-block estimate of a slip: the top wall as a rigid block of mass M on the
pulling spring k_s whose end moves at v_s (paper Sec. 2), released from static to kinetic
friction. Pure numpy; docs/calibration.md, "The spring-block estimate", quotes it.

Units: length d, mass m, time tau_c; velocity d / tau_c, force m d / tau_c^2, k_s
m / tau_c^2.

The model. The wall rests until the spring force F = k_s (X_anchor - x) reaches the
static friction F_s, then slides against a constant kinetic friction F_k < F_s,
M x'' = F - F_k. About the kinetic equilibrium, u = x - X_anchor + F_k / k_s moves
harmonically, u'' = -w^2 u with w = sqrt(k_s / M), from u(0) = -a, u'(0) = -v_s, where
a = (F_s - F_k) / k_s (the wall at rest at the onset):

    u(t) = -R cos(w t - theta),   R = sqrt(a^2 + b^2),  b = v_s / w,  tan(theta) = b / a
    v_x(t) = v_s + R w sin(w t - theta)

v_x is back at 0 at w t = pi + 2 theta, where the spring force is 2 F_k - F_s < F_s and
the wall sticks again: the spring's unloading arrests the slip. Then

    duration   T = (pi + 2 theta) / w
    peak       v_p = v_s + R w                           (at w t = theta + pi/2)
    drop       Delta_f = F(0) - min F = k_s (a + R)       (min at w t = theta + pi)
    travel     x(T) - x(0) = 2 a + v_s T

and, from a measured drop (D = Delta_f / k_s), a = (D^2 - b^2) / (2 D), R = (D^2 + b^2)
/ (2 D): defined for D > b, a drop above v_s sqrt(M k_s). For v_s -> 0 (b << D, i.e.
v_s << Delta_f / (2 sqrt(M k_s))) the wall swings half a period about the kinetic
equilibrium:

    T = pi sqrt(M / k_s),   v_p = Delta_f / (2 sqrt(M k_s)),   travel = Delta_f / k_s.

The drop is twice the friction's weakening, Delta_f = 2 (F_s - F_k), so the travel is
2 (F_s - F_k) / k_s, which is Delta_f / k_s (not 2 Delta_f / k_s).
Assumptions: a rigid wall (the bed's own elasticity and inertia left out), one constant
kinetic friction over the slip, the wall at rest at the onset, the slip over at the first
return to v_x = 0.

Arrest. A slip's travel and drop alone cannot say what stopped it: F = k_s (X_anchor -
x), so every slip has x_advance >= Delta_f / k_s + v_s (t_min - t_onset) (the wall must
gain Delta_f / k_s on the anchor to unload the spring by Delta_f). What tells them apart
is how far the wall went for the speed it reached. To stop a wall moving at v_p the spring
alone unloads over a swing of amplitude v_p / w, so the spring's unloading distance is

    L_u = 2 v_p / w = 2 v_p sqrt(M / k_s),

the travel of the v_s -> 0 spring-arrested slip of peak v_p. A spring-arrested slip
travels at least L_u at any v_s (its excess is R [2 (cos theta - 1) + (pi - 2 + 2 theta)
sin theta] >= 0). A wall the material stops at phase phi of the swing (v_s -> 0)
travels L_u tan(phi / 2) / 2 if it stops before the peak (phi <= pi/2), L_u (1 - cos
phi) / 2 after it. ARREST_CUT = 0.5 is the slip stopped at the peak, phi = pi/2, where
the spring force is down to the kinetic friction: a wall stopped with less travel than
that stopped while the spring still pulled it on harder than the friction held it, so
the material stopped it ('material'); at or above the cut, 'spring'.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

ARREST_CUT = 0.5  # x_advance / L_u below which a slip is material-arrested (module doc)
SPRING, MATERIAL = "spring", "material"


def spring_slip(force_drop, k_s: float, mass: float, v_s: float = 0.0) -> dict[str, np.ndarray]:
    """The spring-arrested slip (module doc) of spring-force drop `force_drop` (m d /
    tau_c^2) for a wall of `mass` (m) on a spring `k_s` (m / tau_c^2) whose end moves at
    `v_s` (d / tau_c; 0: the quasi-static limit). Returns arrays: duration T (tau_c),
    peak v_p (d / tau_c), travel (d), weakening = F_s - F_k (m d / tau_c^2) and
    amplitude R (d); NaN where the drop is at most v_s sqrt(M k_s) (no slip from rest
    drops so little) or not finite."""
    if not (k_s > 0 and mass > 0 and v_s >= 0):
        raise ValueError(f"need k_s > 0, mass > 0, v_s >= 0; got {k_s}, {mass}, {v_s}")
    w = np.sqrt(k_s / mass)
    big_d = np.asarray(force_drop, dtype=float) / k_s
    b = v_s / w
    ok = np.isfinite(big_d) & (big_d > b)
    d = np.where(ok, big_d, np.nan)
    a = (d * d - b * b) / (2 * d)
    amplitude = (d * d + b * b) / (2 * d)
    duration = (np.pi + 2 * np.arctan2(b, a)) / w
    return {
        "duration": duration,
        "peak": v_s + amplitude * w,
        "travel": 2 * a + v_s * duration,
        "weakening": k_s * a,
        "amplitude": amplitude,
    }


def unloading_distance(peak_vx, k_s: float, mass: float) -> np.ndarray:
    """L_u = 2 v_p sqrt(M / k_s) (d): the spring's unloading distance that stops a wall
    of `mass` (m) moving at `peak_vx` (d / tau_c) on the spring k_s (m / tau_c^2)."""
    if not (k_s > 0 and mass > 0):
        raise ValueError(f"need k_s > 0, mass > 0; got {k_s}, {mass}")
    return 2.0 * np.asarray(peak_vx, dtype=float) * np.sqrt(mass / k_s)


def classify_slips(events_table: pd.DataFrame, k_s: float, mass: float, *, v_s: float = 0.0,
                   cut: float = ARREST_CUT) -> pd.DataFrame:  # fmt: skip
    """Each slip of `events_table` (columns of stickslip.analysis.slips.EVENT_COLUMNS; duration,
    force_drop, x_advance, peak_vx used) against the spring-arrested slip of its drop:
    measured duration, peak_vx, x_advance; predicted duration_pred, peak_pred, travel_pred
    (`spring_slip` at v_s) and their ratios measured / predicted (duration_ratio,
    peak_ratio, travel_ratio); the unloading distance (`unloading_distance` of its peak),
    unloading_ratio = x_advance / unloading, and `arrest`: 'material' below `cut`,
    'spring' at or above it, missing (NA) where a slip has no ratio (not ended). The
    table's index is kept."""
    t = events_table
    pred = spring_slip(t["force_drop"].to_numpy(float), k_s, mass, v_s)
    peak = t["peak_vx"].to_numpy(float)
    travel = t["x_advance"].to_numpy(float)
    unloading = unloading_distance(peak, k_s, mass)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(unloading > 0, travel / unloading, np.nan)
    arrest = np.where(np.isnan(ratio), None, np.where(ratio < cut, MATERIAL, SPRING))
    out = pd.DataFrame(
        {
            "duration": t["duration"].to_numpy(float),
            "duration_pred": pred["duration"],
            "peak_vx": peak,
            "peak_pred": pred["peak"],
            "x_advance": travel,
            "travel_pred": pred["travel"],
            "force_drop": t["force_drop"].to_numpy(float),
            "unloading": unloading,
            "unloading_ratio": ratio,
            "arrest": arrest,
        },
        index=t.index,
    )
    for name, measured in (("duration", "duration"), ("peak", "peak_vx"), ("travel", "x_advance")):
        out[f"{name}_ratio"] = out[measured] / out[f"{name}_pred"]
    return out


def arrest_summary(classified: pd.DataFrame) -> dict[str, float]:
    """Counts of a `classify_slips` table: slips (with an arrest), spring, material,
    material_fraction (NaN without slips), and the medians of measured / predicted
    duration and peak over the spring-arrested ones (NaN without)."""
    arrest = classified["arrest"]
    material = int((arrest == MATERIAL).sum())
    spring = int((arrest == SPRING).sum())
    n = material + spring
    held = classified[arrest == SPRING]
    return {
        "slips": n,
        "spring": spring,
        "material": material,
        "material_fraction": material / n if n else float("nan"),
        "spring_duration_ratio": float(held["duration_ratio"].median()),  # NaN if none
        "spring_peak_ratio": float(held["peak_ratio"].median()),
    }
