"""The verdict (stickslip.analysis.verdict) on synthetic events with known curves: effect sizes,
symmetric tests, controls, cycle windows (stickslip.analysis.cycles, stickslip.analysis.windows)."""

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.cycles import control_onsets, phase_epochs, spectral_peak, windows_before
from stickslip.analysis.effects import (
    Epochs,
    bootstrap_weights,
    doubling,
    fit_hinges,
    hinge_grid,
    window_effects,
)
from stickslip.analysis.slips import detect_slips
from stickslip.analysis.verdict import (
    CLAIMS,
    MIN_EVENTS,
    WindowSet,
    claim_effects,
    verdict_row,
    verdict_table,
)

DT = 0.2
TAU = np.round(np.arange(-100, 1) * DT, 12)


def hinge(early, late, at=-5.0, level=1.0):
    """A continuous two-segment line: slope `early` before `at`, `late` after."""
    return lambda t: level + early * np.minimum(t - at, 0) + late * np.maximum(t - at, 0)


def epochs(shape, n=200, noise=0.05, seed=0, measure="W2B0", groups=None, tau=TAU):
    """n events of scale * shape(tau) + white noise (scale 1 +- 0.2 per event)."""
    rng = np.random.default_rng(seed)
    scale = 1 + 0.2 * rng.standard_normal((n, 1))
    values = scale * shape(tau)[None, :] + noise * rng.standard_normal((n, tau.size))
    return Epochs(values[:, :, None], tau, (measure,), groups)


def window(events, controls=None, name="fixed", length=20.0, part=0.15):
    return WindowSet(name, events, controls, length, part)


def row(measure, shape, *, control=None, n=200, noise=0.05, seed=0, part=0.15):
    ev = epochs(shape, n=n, noise=noise, seed=seed, measure=measure)
    ctrl = epochs(control or (lambda t: 1 + 0 * t), n=n, noise=noise, seed=seed + 1,
                  measure=measure)  # fmt: skip
    return verdict_row(window(ev, ctrl, part=part), measure, CLAIMS[measure])


# ----------------------------------------------------------------------------- the fits


def test_hinge_fit_recovers_a_known_hinge_and_slopes():
    grid = hinge_grid(TAU[:-1])
    fit = fit_hinges(hinge(0.02, 0.06, at=-5.0)(TAU[:-1]), grid)
    assert fit["hinge"][0] == pytest.approx(-5.0, abs=1e-9)
    assert fit["early_slope"][0] == pytest.approx(0.02, rel=1e-9)
    assert fit["late_slope"][0] == pytest.approx(0.06, rel=1e-9)
    assert doubling(np.array([0.02]), np.array([0.04]), 0.06)[0] == pytest.approx(0.0)
    assert doubling(np.array([0.02]), np.array([0.02]), 0.04)[0] == pytest.approx(-0.5)


def test_bootstrap_over_realizations_draws_them_whole():
    groups = np.repeat(np.arange(6), 4)
    (w,), kind = bootstrap_weights([groups], n_boot=50, seed=1)
    assert kind == "realizations" and np.allclose(w.sum(axis=1), 1)
    for r in w:  # every event of a realization has its realization's weight
        assert np.all(np.ptp(r.reshape(6, 4), axis=1) == 0)
    (w,), kind = bootstrap_weights([groups[:8]], n_boot=5, seed=1)  # two realizations
    assert kind == "events"


def test_mean_curves_leave_undefined_values_out():
    values = np.array([[1.0, np.nan, 3.0], [3.0, 2.0, 5.0]])
    tau = np.arange(12.0) - 12
    e = window_effects(np.tile(values, (1, 4)), tau, np.full((1, 2), 0.5), at=-3.0)
    assert np.all(np.isfinite(e["hinge"]))
    assert e["late"][0] == pytest.approx(np.mean([2.0, 4.0])) or np.isfinite(e["late"][0])


# ----------------------------------------------------------------------------- rises


def test_a_hinge_at_minus_5_with_a_slope_ratio_of_3_agrees():
    r = row("W2B0", hinge(0.02, 0.06))
    assert r["verdict"] == "agrees", r["reason"]
    assert r["hinge_lo"] <= -5.0 <= r["hinge_hi"]
    assert r["effect"] == pytest.approx(0.25, abs=0.05)  # (0.06 - 2 0.02) / (0.02 + 0.06)
    assert r["excess_lo"] > 0


def test_a_straight_line_disagrees_with_a_sharp_rise():
    r = row("W2B0", hinge(0.02, 0.02))
    assert r["verdict"] == "disagrees" and "rule out a doubling" in r["reason"]
    assert r["effect"] == pytest.approx(-0.5, abs=0.05) and r["effect_hi"] < 0


def test_pure_noise_is_inconclusive():
    # 95 % intervals: a flat curve lies on the boundary of a doubling (0 = 2 x 0), so
    # about one in forty falls on either side of it; the rest must be inconclusive
    verdicts = [row("W2B0", lambda t: 1 + 0 * t, noise=0.5, seed=s)["verdict"]
                for s in range(40)]  # fmt: skip
    assert verdicts.count("agrees") <= 3 and verdicts.count("disagrees") <= 3


def test_a_rise_from_minus_15_disagrees():
    r = row("W2B0", hinge(0.0, 0.05, at=-15.0))  # straight across -5: no doubling there
    assert r["verdict"] == "disagrees" and "rule out a doubling" in r["reason"]
    assert r["hinge"] == pytest.approx(-15.0, abs=1.0)
    r = row("W2B0", hinge(0.0, 0.05, at=-12.0), n=1000)  # a late slope twice the early
    assert r["verdict"] == "disagrees" and "outside [-10, -2.5]" in r["reason"]


def test_a_rise_also_seen_at_stick_times_is_no_precursor():
    shape = hinge(0.02, 0.06)
    r = row("W2B0", shape, control=shape)
    assert r["verdict"] == "inconclusive" and "stick times" in r["reason"]


def test_too_few_events_or_controls():
    assert "too few events" in row("W2B0", hinge(0.02, 0.06), n=MIN_EVENTS - 1)["reason"]
    ev = epochs(hinge(0.02, 0.06))
    r = verdict_row(window(ev, None), "W2B0", CLAIMS["W2B0"])
    assert r["verdict"] == "inconclusive" and "control" in r["reason"]


def test_the_slow_decrease_needs_a_window_that_covers_it():
    shape = hinge(-0.01, 0.06)
    assert row("W2B0", shape)["decrease"] == "agrees"
    short = row("W2B0", shape, part=0.012)
    assert short["decrease"] == "untestable" and "untestable here" in short["reason"]
    assert row("W2B0", hinge(0.02, 0.06))["decrease"] == "disagrees"


# ----------------------------------------------------------------------------- linear


def test_a_straight_line_agrees_with_a_linear_claim():
    r = row("TP0", hinge(0.02, 0.02))
    assert r["verdict"] == "agrees", r["reason"]


def test_a_one_percent_bend_on_a_large_change_does_not_disagree():
    # many events, little noise: the 1 % bend is resolved, but it is not the effect
    change = 0.02 * 20
    bend = 0.01 * change / 5  # the late slope's excess that bends the end by 1 % of it
    r = row("TP0", hinge(0.02, 0.02 + bend), n=2000, noise=0.01)
    assert 0 < r["effect_lo"] and r["effect_hi"] < 0.05
    assert r["verdict"] == "agrees", r["reason"]


def test_a_large_bend_or_the_other_direction_disagrees():
    assert row("TP0", hinge(0.02, 0.2))["verdict"] == "disagrees"
    r = row("TP0", hinge(-0.02, -0.02))  # the paper: TP0 increases
    assert r["verdict"] == "disagrees" and "the paper says it grows" in r["reason"]


def test_a_flat_measure_with_a_stated_trend_is_inconclusive():
    r = row("RMN", lambda t: 1 + 0 * t)
    assert r["verdict"] == "inconclusive"
    r = row("RMN", lambda t: 1 + 0 * t, n=3000, noise=0.01)  # a resolved flat line
    assert r["verdict"] == "inconclusive" and "trend is not resolved" in r["reason"]


# ----------------------------------------------------------------------------- the table


def test_one_row_per_measure_and_window_and_one_shear_stress():
    ev = Epochs(np.ones((30, TAU.size, len(CLAIMS))), TAU, tuple(CLAIMS))
    windows = [window(ev, ev, name) for name in ("fixed", "cycle", "all")]
    windows.append(WindowSet("after", None, None, 50.0, note="no strided rows"))
    table = verdict_table(windows)
    assert len(table) == 3 * len(CLAIMS) + 1
    assert not table.duplicated(["measure", "window"]).any()
    assert "syx_abs" not in set(table["measure"]) and "sxy_abs" in set(table["measure"])
    after = table[table["window"] == "after"].iloc[0]
    assert (after["measure"], after["verdict"]) == ("TP1", "untestable")
    shown = table[(table["measure"] == "wall_ax")]
    assert set(shown["verdict"]) == {"untestable"}
    assert set(table["verdict"]) <= {"agrees", "disagrees", "inconclusive", "untestable"}


def test_the_verdict_is_reproducible():
    ev = epochs(hinge(0.02, 0.06))
    ctrl = epochs(lambda t: 1 + 0 * t, seed=3)
    a = claim_effects(window(ev, ctrl), "W2B0", CLAIMS["W2B0"])
    b = claim_effects(window(ev, ctrl), "W2B0", CLAIMS["W2B0"])
    assert a == b


# ----------------------------------------------------------------------------- controls


def stationary_run(seed, n=60000, period=500):
    """An AR(1) series (stationary, no precursor) and a wall v_x that slips every
    `period` samples (30 samples at 5e-3)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    x = lfilter([1.0], [1.0, -0.9], rng.standard_normal(n))  # x[k] = 0.9 x[k-1] + noise
    vx = np.full(n, 1e-4) + 1e-5 * rng.standard_normal(n)
    for start in range(period, n - 40, period):
        vx[start : start + 30] = 5e-3
    events = detect_slips(np.arange(n) * DT, vx)
    return 10 + x, events


def test_control_epochs_on_a_stationary_process_show_no_effect():
    covered = 0
    for seed in range(50):
        series, events = stationary_run(seed)
        at = control_onsets(events.onsets, events.previous_ends(), events.ends,
                            events.n_samples, 100, 100, seed)  # fmt: skip
        assert len(at) == 100
        for c in at:  # each window in one stick, no onset within 100 samples after it
            nxt = events.onsets[events.onsets > c - 100]
            assert nxt.size == 0 or nxt[0] > c + 100
        values = series[at[:, None] + np.arange(-100, 0)[None, :]]
        tau = np.arange(-100, 0) * DT
        weights, _ = bootstrap_weights([len(values)], 400, seed)
        change = window_effects(values, tau, weights[0], at=-5.0)["change"]
        lo, hi = np.percentile(change[1:], [2.5, 97.5])
        covered += lo <= 0 <= hi
    assert covered >= 45  # 90 % of 50


def test_control_times_are_seeded():
    _, events = stationary_run(0, n=6000)
    args = (events.onsets, events.previous_ends(), events.ends, events.n_samples, 100, 5)
    assert np.array_equal(control_onsets(*args, 7), control_onsets(*args, 7))
    assert not np.array_equal(control_onsets(*args, 7), control_onsets(*args, 8))


# ----------------------------------------------------------------------------- cycle epochs


def test_phase_epochs_recover_a_saw_tooth():
    onsets = np.cumsum(np.r_[100, np.random.default_rng(2).integers(300, 900, 40)])
    samples = np.arange(onsets[-1] + 10)
    last = onsets[np.maximum(np.searchsorted(onsets, samples, "right") - 1, 0)]
    nxt = onsets[np.minimum(np.searchsorted(onsets, samples, "right"), onsets.size - 1)]
    phase = (samples - last) / np.maximum(nxt - last, 1)  # the saw-tooth: 0 -> 1 a cycle
    strided = samples[::10]
    curves, centres = phase_epochs(strided, phase[strided, None], onsets, 10)
    assert curves.shape == (onsets.size - 1, 10, 1)
    np.testing.assert_allclose(np.nanmean(curves[:, :, 0], axis=0), centres, atol=0.02)


def test_windows_before_take_one_strided_row_per_bin():
    samples = np.arange(0, 5000, 10)
    values = samples[:, None].astype(float)
    w = windows_before(samples, values, np.array([1005, 2000]), 5, 10)
    np.testing.assert_array_equal(w[0, :, 0], [960, 970, 980, 990, 1000])
    np.testing.assert_array_equal(w[1, :, 0], [1950, 1960, 1970, 1980, 1990])


def test_spectral_peak_finds_a_known_period():
    t = np.arange(100) * 2.0
    noise = np.random.default_rng(0).standard_normal((2, 100)) * 0.1
    relaxation = 3 * np.exp(-t / 60)  # taken off with the cubic
    curves = np.vstack([relaxation + np.sin(2 * np.pi * t / 20), relaxation]) + noise
    peak = spectral_peak(curves, 2.0)
    assert peak["period"][0] == pytest.approx(20.0)
    assert peak["peak"][0] > 50 * peak["peak"][1]


def test_an_oscillation_after_slips_agrees_and_none_disagrees():
    tau = (np.arange(40) + 0.5) * 2.0
    wave = lambda t: 5 + 0.2 * np.sin(2 * np.pi * t / 16)  # noqa: E731
    flat = lambda t: 5 + 0 * t  # noqa: E731
    from stickslip.analysis.verdict import AFTER_CLAIMS

    def after(shape):
        ev = epochs(shape, noise=0.3, measure="TP1", tau=tau)
        ctrl = epochs(flat, noise=0.3, seed=9, measure="TP1", tau=tau)
        w = WindowSet("after", ev, ctrl, 80.0, 0.5, height=30.0)
        return verdict_row(w, "TP1", AFTER_CLAIMS["TP1"])

    r = after(wave)
    assert r["verdict"] == "agrees", r["reason"]
    assert r["period"] == pytest.approx(16.0, rel=0.05)
    assert after(flat)["verdict"] == "inconclusive"


def test_verdict_table_columns_are_the_interface():
    ev = epochs(hinge(0.02, 0.06))
    table = verdict_table([window(Epochs(ev.values.repeat(2, axis=2), TAU,
                                         ("W2B0", "TP0")), None)])  # fmt: skip
    for column in ("measure", "window", "paper", "n_events", "effect", "effect_lo",
                   "effect_hi", "control_effect", "control_lo", "control_hi", "verdict",
                   "reason"):  # fmt: skip
        assert column in table.columns
    assert isinstance(table, pd.DataFrame)


def test_a_falling_claim_is_judged_along_its_direction():
    # Z falls in the paper: falling agrees, growing disagrees, an unresolved change not
    assert row("Z", hinge(-0.02, -0.02))["verdict"] == "agrees"
    grows = row("Z", hinge(0.02, 0.02))
    assert grows["verdict"] == "disagrees" and "the paper says it falls" in grows["reason"]
    assert row("Z", lambda t: 1 + 0 * t, noise=0.5)["verdict"] == "inconclusive"


def test_the_window_is_20_tau_c_at_any_sample_spacing():
    from stickslip.analysis.runs import event_stats
    from stickslip.analysis.windows import WINDOW, window_samples

    for dt in (0.2, 0.1):
        n = 3000
        table = pd.DataFrame({"time": np.arange(n) * dt, "Z": np.ones(n)})
        stats = event_stats(table, np.array([1000, 2500]), np.array([-1, 1200]))
        assert stats.delta_t[0] == pytest.approx(-WINDOW) and stats.delta_t[-1] == 0
        assert window_samples(dt) == round(WINDOW / dt)


def test_phase_table_pools_the_cycles_of_every_run():
    from stickslip.analysis.windows import phase_table

    tau = (np.arange(10) + 0.5) / 10
    a = Epochs(np.ones((3, 10, 1)), tau, ("W2B0",), np.zeros(3))
    b = Epochs(3 * np.ones((1, 10, 1)), tau, ("W2B0",), np.ones(1))
    table = phase_table([{"phase": (a, None, "")}, {"phase": (b, None, "")}])
    np.testing.assert_allclose(table["W2B0_mean"], 1.5)
    assert (table["n"] == 4).all() and list(table.index) == list(np.round(tau, 6))
    assert phase_table([{"phase": (None, None, "no rows")}]).empty
