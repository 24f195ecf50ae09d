"""Slip detection and superposed-epoch statistics on synthetic series with known answers."""

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.epochs import epoch_average, epoch_derivative
from stickslip.analysis.rise import rise_summary
from stickslip.analysis.slips import EVENT_COLUMNS, SlipDetection, detect_slips

DT = 0.2  # the paper's sampling, tau_c / 5
BASE = 1e-5  # stick-phase v_x (bulk-compression drift)
V_SLIP = 2e-2  # v_x during a slip
PULSE = 15  # samples per slip pulse (3 tau_c)
# With a 15-sample pulse of 2e-2 on a 1e-5 baseline, the mean of the 50 samples before k
# first drops below 2e-3 when only 4 pulse samples remain in them: end = onset + 61.
END_AFTER = 61


def wall_series(n, onsets, *, noise=0.0, seed=0):
    """Stick at BASE (+ Gaussian noise), a PULSE-sample slip at each onset.

    The sample before each onset is set to 0 so that it is below any fine threshold.
    """
    rng = np.random.default_rng(seed)
    v = BASE + noise * rng.standard_normal(n)
    for o in onsets:
        v[o - 1] = 0.0
        v[o : o + PULSE] = V_SLIP
    return np.arange(n) * DT, v


def reference_detect(t, v, v_rough=2e-3, sep=30.0, window=50):
    """Loop-by-loop transcription of Sec. 3.1 (series not starting in a slip)."""
    quiet = v[v < v_rough]
    v_fine = quiet.mean() + quiet.std()
    rough, last = [], None
    for k in range(1, len(v)):
        if v[k] >= v_rough and v[k - 1] < v_rough and (last is None or t[k] - last > sep + 1e-9):
            rough.append(k)
            last = t[k]
    onsets, ends = [], []
    for r in rough:
        j = r
        while j > 0 and v[j - 1] >= v_fine:
            j -= 1
        onsets.append(j)
        end = -1
        for k in range(r + 1, len(v)):
            if v[k] < v_rough and v[max(0, k - window) : k].mean() < v_rough:
                end = k
                break
        ends.append(end)
    return v_fine, rough, onsets, ends


# ---------------------------------------------------------------------------------------
# detection
# ---------------------------------------------------------------------------------------


def test_clean_sawtooth_onsets_ends_and_table():
    onsets = [500, 1200, 2000]
    n = 3000
    t, v = wall_series(n, onsets)
    k = np.arange(n)
    slips_done = sum((k >= o + PULSE).astype(int) for o in onsets)
    # spring force: +1e-3 per sample, loses 0.5 linearly over each pulse
    force = 1.0 + 1e-3 * k - sum(0.5 * np.clip((k - o) / PULSE, 0, 1) for o in onsets)
    # y: +0.05 during each pulse, +0.01 net per slip
    y = 0.01 * slips_done + sum(0.05 * ((k > o) & (k < o + PULSE)) for o in onsets)
    x = np.cumsum(v) * DT

    ev = detect_slips(t, v, x=x, y=y, spring_force=force)
    tab = ev.table
    assert list(tab.columns) == list(EVENT_COLUMNS)
    assert tab["onset"].tolist() == onsets
    assert tab["rough_onset"].tolist() == onsets
    assert tab["end"].tolist() == [o + END_AFTER for o in onsets]
    assert tab["ended"].all() and not tab["onset_clipped"].any()
    quiet = v[v < 2e-3]  # the stick samples and the zeros before the onsets
    assert ev.v_fine == pytest.approx(quiet.mean() + quiet.std(), rel=1e-12)
    assert BASE < ev.v_fine < 2 * BASE
    assert ev.leading_slip_end is None and ev.n_suppressed == 0
    np.testing.assert_allclose(tab["onset_time"], np.array(onsets) * DT)
    np.testing.assert_allclose(tab["duration"], END_AFTER * DT)
    np.testing.assert_allclose(tab["interval"].iloc[1:], [140.0, 160.0])
    assert np.isnan(tab["interval"].iloc[0])
    # minimum force at the pulse end: drop 0.5 minus 15 samples of loading
    np.testing.assert_allclose(tab["force_drop"], 0.5 - PULSE * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(tab["y_jump"], 0.01, rtol=1e-12)
    np.testing.assert_allclose(tab["y_excursion"], 0.05, rtol=1e-12)
    np.testing.assert_allclose(tab["peak_vx"], V_SLIP)
    expected_dx = DT * ((PULSE - 1) * V_SLIP + (END_AFTER - PULSE + 1) * BASE)
    np.testing.assert_allclose(tab["x_advance"], expected_dx, rtol=1e-12)


def test_noisy_series_matches_reference_loop():
    onsets = [700, 1500, 2300, 3300, 4000]
    t, v = wall_series(5000, onsets, noise=3e-5, seed=3)
    ev = detect_slips(t, v)
    v_fine, rough, ref_onsets, ref_ends = reference_detect(t, v)
    assert ev.table["rough_onset"].tolist() == onsets == rough
    assert ev.table["onset"].tolist() == onsets == ref_onsets
    assert ev.table["end"].tolist() == ref_ends
    assert ev.v_fine == pytest.approx(v_fine, rel=1e-12)


def _aftershocks(v, o, starts, amp=4e-3):
    """Three-sample bumps above v_rough at o + s for s in starts."""
    for s in starts:
        v[o + s - 1] = BASE
        v[o + s : o + s + 3] = amp


def test_aftershocks_within_30_tau_c_are_not_events():
    onsets = [500, 1500, 2500]
    t, v = wall_series(3500, onsets, noise=2e-5, seed=1)
    shocks = [25, 60, 100, 150]  # the last exactly 30 tau_c after the onset: not "more"
    for o in onsets:
        _aftershocks(v, o, shocks)
    ev = detect_slips(t, v)
    assert ev.onsets.tolist() == onsets
    assert ev.n_suppressed == len(onsets) * len(shocks)
    _, rough, ref_onsets, ref_ends = reference_detect(t, v)
    assert ev.onsets.tolist() == ref_onsets and ev.ends.tolist() == ref_ends
    # the bump at +60..+62 is above v_rough; at +63 the 50 samples before hold 2 pulse
    # samples and 6 bump samples: mean 1.28e-3 < v_rough, so the slip ends between shocks
    assert ev.ends.tolist() == [o + 63 for o in onsets]


def test_separation_is_onset_to_onset_and_strict():
    o = 500
    t, v = wall_series(2000, [o])
    _aftershocks(v, o, [151])  # 30.2 tau_c after the onset: a new event
    assert detect_slips(t, v).onsets.tolist() == [o, o + 151]
    t, v = wall_series(2000, [o])
    _aftershocks(v, o, [100, 200])  # 200 is 40 tau_c after the onset, 20 after the 100
    ev = detect_slips(t, v)
    assert ev.onsets.tolist() == [o, o + 200]
    assert ev.n_suppressed == 1


def test_creep_moves_onset_back_to_first_sample_above_v_fine():
    onsets = [800, 1600]
    creep = np.linspace(4e-4, 1.6e-3, 7)  # above v_f, below v_rough
    t, v = wall_series(2500, onsets)
    for o in onsets:
        v[o - 8] = 0.0
        v[o - 7 : o] = creep
    ev = detect_slips(t, v)
    quiet = v[v < 2e-3]
    assert ev.v_fine == pytest.approx(quiet.mean() + quiet.std(), rel=1e-12)
    assert ev.v_fine < creep[0]
    assert ev.table["rough_onset"].tolist() == onsets
    assert ev.onsets.tolist() == [o - 7 for o in onsets]
    # an explicit v_f of 1e-3 keeps only the creep samples >= 1e-3
    first_above = int(np.argmax(creep >= 1e-3))
    ev = detect_slips(t, v, params=SlipDetection(v_fine=1e-3))
    assert ev.v_fine == 1e-3
    assert ev.onsets.tolist() == [o - 7 + first_above for o in onsets]


def test_fine_onset_stops_at_last_sample_below_v_fine():
    o = 800
    t, v = wall_series(1500, [o])
    v[o - 10 : o] = 1e-3
    v[o - 4] = 0.0  # a dip below v_f inside the creep
    assert detect_slips(t, v).onsets.tolist() == [o - 3]


def test_slip_not_ended_at_series_end():
    n = 1000
    t, v = wall_series(n, [300])
    v[n - 20 - 1] = 0.0
    v[n - 20 :] = V_SLIP
    y = np.linspace(0.0, 1.0, n)
    ev = detect_slips(t, v, x=y, y=y, spring_force=y)
    tab = ev.table
    assert tab["onset"].tolist() == [300, n - 20]
    assert tab["end"].tolist() == [300 + END_AFTER, -1]
    assert tab["ended"].tolist() == [True, False]
    last = tab.iloc[1]
    for col in ("end_time", "duration", "force_drop", "x_advance", "y_jump", "peak_vx"):
        assert np.isnan(last[col]), col
    assert last["interval"] == pytest.approx((n - 20 - 300) * DT)
    assert ev.previous_ends().tolist() == [-1, 300 + END_AFTER]


def test_no_slips():
    t = np.arange(500) * DT
    v = BASE * (1 + np.sin(np.arange(500)))
    ev = detect_slips(t, v)
    assert len(ev) == 0 and list(ev.table.columns) == list(EVENT_COLUMNS)
    assert ev.v_fine == pytest.approx(v.mean() + v.std(), rel=1e-12)
    assert ev.onsets.size == 0 and ev.previous_ends().size == 0


def test_series_starting_mid_slip():
    t, v = wall_series(1000, [400])
    v[:10] = V_SLIP  # the leading slip: its onset is before the series
    _aftershocks(v, 0, [100])  # 20 tau_c after the series start: not an event
    ev = detect_slips(t, v)
    assert ev.onsets.tolist() == [400]
    # pulse of 10 samples from 0: at k = 56 only 4 of them remain in the 50 before k
    assert ev.leading_slip_end == 56
    assert ev.previous_ends().tolist() == [56]
    assert ev.n_suppressed == 1


@pytest.mark.parametrize(("shock", "events"), [(150, [400]), (151, [151, 400])])
def test_leading_slip_counts_from_series_start(shock, events):
    t, v = wall_series(1000, [400])
    v[:10] = V_SLIP
    _aftershocks(v, 0, [shock])  # 150 samples = 30 tau_c: not more than min_separation
    assert detect_slips(t, v).onsets.tolist() == events


def test_onset_clipped_at_series_start():
    t, v = wall_series(800, [300])
    v[:20] = 1e-3  # creep above v_f from the first sample up to the crossing at 20
    v[20:30] = V_SLIP
    tab = detect_slips(t, v).table
    assert tab["onset"].tolist() == [0, 300]
    assert tab["rough_onset"].tolist() == [20, 300]
    assert tab["onset_clipped"].tolist() == [True, False]


def test_invalid_input_names_the_argument():
    t, v = wall_series(500, [200])
    bad = v.copy()
    bad[42] = np.nan
    with pytest.raises(ValueError, match="vx"):
        detect_slips(t, bad)
    with pytest.raises(ValueError, match="spring_force"):
        detect_slips(t, v, spring_force=bad)
    with pytest.raises(ValueError, match="time"):
        detect_slips(t[::-1], v)
    with pytest.raises(ValueError, match="y"):
        detect_slips(t, v, y=v[:-1])
    with pytest.raises(ValueError, match="v_fine"):
        SlipDetection(v_fine=1e-2)


def test_300k_samples_with_aftershocks_match_the_reference_loop():
    """A long series (the paper's 300k samples): every onset, end and suppressed
    aftershock as in the loop-by-loop transcription of Sec. 3.1. (Its speed is a
    benchmark's business, not a test's.)"""
    onsets = np.arange(1000, 299_000, 700)
    t, v = wall_series(300_000, onsets, noise=2e-5, seed=2)
    for o in onsets:
        _aftershocks(v, o, [30, 80])
    ev = detect_slips(t, v, x=v, y=v, spring_force=v)
    v_fine, rough, ref_onsets, ref_ends = reference_detect(t, v)
    assert ev.onsets.tolist() == onsets.tolist() == ref_onsets
    assert ev.table["rough_onset"].tolist() == rough
    assert ev.ends.tolist() == ref_ends
    assert ev.n_suppressed == 2 * onsets.size
    assert ev.v_fine == pytest.approx(v_fine, rel=1e-12)


# ---------------------------------------------------------------------------------------
# superposed-epoch statistics
# ---------------------------------------------------------------------------------------

RAMP_ONSETS = [300, 700, 1100]
RAMP_SLOPES = [1.0, 2.0, 3.0]


def ramp_table(n=1500, seed=0):
    """Column a = 10 + c_i (Delta t + 20) over each event's window, b = noise, time."""
    a = np.zeros(n)
    for o, c in zip(RAMP_ONSETS, RAMP_SLOPES, strict=True):
        a[o - 100 : o + 1] = 10 + c * DT * np.arange(101)
    b = np.random.default_rng(seed).standard_normal(n)
    return pd.DataFrame({"time": np.arange(n) * DT, "a": a, "b": b})


def test_epoch_average_by_hand_and_by_numpy():
    table = ramp_table()
    st = epoch_average(table, RAMP_ONSETS)
    dts = st.delta_t
    assert dts.size == 101 and dts[0] == -20.0 and dts[-2] == -0.2 and dts[-1] == 0.0
    assert st.measures == ("a", "b") and st.n_used == 3 and st.n_excluded == 0
    assert list(st.frame.columns) == ["a_mean", "a_sem", "b_mean", "b_sem"]
    # slopes 1, 2, 3: mean slope 2, std(ddof=1) 1
    np.testing.assert_allclose(st.mean("a"), 10 + 2 * (dts + 20), rtol=1e-12)
    np.testing.assert_allclose(st.sem("a"), (dts + 20) / np.sqrt(3), rtol=1e-12, atol=1e-12)
    windows = np.stack([table["b"].to_numpy()[o - 100 : o + 1] for o in RAMP_ONSETS])
    np.testing.assert_allclose(st.mean("b"), windows.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(st.sem("b"), windows.std(axis=0, ddof=1) / np.sqrt(3), rtol=1e-12)
    assert (st.counts.to_numpy() == 3).all()


def test_epoch_derivative():
    table = ramp_table()
    st = epoch_average(table, RAMP_ONSETS)
    der = epoch_derivative(st)
    np.testing.assert_allclose(der.mean("a"), 2.0, rtol=1e-9)
    np.testing.assert_allclose(der.sem("a"), 1 / np.sqrt(3), rtol=1e-9)
    # mean of per-event derivatives = np.gradient of the mean curve
    np.testing.assert_allclose(der.mean("b"), np.gradient(st.mean("b").to_numpy(), DT))
    grads = np.gradient(st.values[:, :, 1], DT, axis=1)
    np.testing.assert_allclose(der.sem("b"), grads.std(axis=0, ddof=1) / np.sqrt(3))


def test_exclusion_series_start_and_previous_slip():
    table = ramp_table()
    onsets = [50, 400, 480, 900]
    previous_ends = [-1, 120, 420, 800]  # 900 - 100 == 800: touches, not inside
    st = epoch_average(table, onsets, previous_ends=previous_ends)
    assert st.onsets.tolist() == [400, 900]
    assert st.n_used == 2 and st.n_excluded == 2
    assert st.reasons == {"series_start": 1, "previous_slip": 1}
    assert st.excluded["onset"].tolist() == [50, 480]
    assert st.excluded["reason"].tolist() == ["series_start", "previous_slip"]


def test_exclusion_without_previous_ends_uses_previous_onset():
    st = epoch_average(ramp_table(), [150, 240, 500])
    assert st.onsets.tolist() == [150, 500]
    assert st.reasons == {"previous_slip": 1}


def test_no_exclusion_pads_before_series_start():
    table = ramp_table()
    onsets = [50] + RAMP_ONSETS
    st = epoch_average(table, onsets, exclude_overlap=False, columns=["b"])
    assert st.n_used == 4 and st.n_excluded == 0
    counts = st.counts["b"].to_numpy()
    assert counts[:50].tolist() == [3] * 50 and counts[50:].tolist() == [4] * 51
    b = table["b"].to_numpy()
    assert st.mean("b").iloc[0] == pytest.approx(np.mean([b[o - 100] for o in RAMP_ONSETS]))


def test_epoch_average_from_detected_events():
    onsets = [500, 655, 1200]  # 655: 31 tau_c after 500, window reaches its end 561
    t, v = wall_series(1600, onsets)
    ev = detect_slips(t, v)
    assert ev.onsets.tolist() == onsets
    table = pd.DataFrame({"time": t, "vx": v})
    st = epoch_average(table, ev)
    assert st.onsets.tolist() == [500, 1200]
    assert st.reasons == {"previous_slip": 1}
    np.testing.assert_allclose(st.mean("vx").iloc[-1], V_SLIP)


def test_to_csv_and_dt(tmp_path):
    table = ramp_table()
    st = epoch_average(table, RAMP_ONSETS, window=10, columns=["a"])
    path = tmp_path / "epoch.csv"
    st.to_csv(path)
    back = pd.read_csv(path, index_col="delta_t")
    assert list(back.columns) == ["a_mean", "a_sem"]
    np.testing.assert_allclose(back.index, np.round(np.arange(-10, 1) * DT, 12))
    with pytest.raises(ValueError, match="dt"):
        epoch_average(table.drop(columns="time"), RAMP_ONSETS)
    st = epoch_average(table.drop(columns="time"), RAMP_ONSETS, window=10, dt=0.5)
    assert st.delta_t[0] == -5.0


# ---------------------------------------------------------------------------------------
# rise summary
# ---------------------------------------------------------------------------------------


def curves_table(shapes, n_events=60, seed=5):
    """Events 200 samples apart; each column's window holds scale_i * shape(Delta t)."""
    rng = np.random.default_rng(seed)
    onsets = 150 + 200 * np.arange(n_events)
    n = onsets[-1] + 10
    dts = np.arange(-100, 1) * DT
    cols = {}
    for name, shape in shapes.items():
        col = np.zeros(n)
        for o in onsets:
            scale = 1 + 0.2 * rng.standard_normal()
            col[o - 100 : o + 1] = scale * shape(dts) + 0.05 * rng.standard_normal(101)
        cols[name] = col
    return pd.DataFrame({"time": np.arange(n) * DT, **cols}), onsets


def test_rise_ratio_by_hand():
    st = epoch_average(ramp_table(), RAMP_ONSETS, columns=["a"])
    row = rise_summary(st).loc["a"]
    assert row["early_mean"] == pytest.approx(10.0)
    assert row["late_mean"] == pytest.approx(10 + 2 * 19.8)
    assert row["ratio"] == pytest.approx(4.96)
    # early values are all 10 (no variance): sem(ratio) = sem(late) / 10
    assert row["ratio_sem"] == pytest.approx(19.8 / np.sqrt(3) / 10)
    assert row["shape"] == "linear"


def test_rise_shapes_and_delta_method():
    shapes = {
        "line": lambda d: 2 + 0.1 * (d + 20),
        "parabola": lambda d: 1 + 0.02 * (d + 20) ** 2,
        "exp_up": lambda d: 1 + np.exp(d / 2),
        "exp_down": lambda d: 5 - np.exp(d / 2),
        "saturating": lambda d: 2 - np.exp(-(d + 20) / 2),
    }
    table, onsets = curves_table(shapes)
    st = epoch_average(table, onsets)
    rise = rise_summary(st)
    assert rise["shape"].to_dict() == {
        "line": "linear",
        "parabola": "accelerating",
        "exp_up": "accelerating",
        "exp_down": "accelerating",
        "saturating": "decelerating",
    }
    assert abs(rise.loc["line", "nonlinearity"]) < 0.1
    assert rise.loc["parabola", "nonlinearity"] == pytest.approx(1.0, abs=0.05)
    assert rise.loc["parabola", "curvature"] == pytest.approx(0.04, rel=0.05)
    assert rise.loc["line", "slope"] == pytest.approx(0.1, rel=0.05)
    # ratio and its standard error by an independent delta-method computation
    a = st.values[:, 0, 2]
    b = st.values[:, -2, 2]
    n = a.size
    ratio = b.mean() / a.mean()
    var = (
        b.var(ddof=1) / b.mean() ** 2
        + a.var(ddof=1) / a.mean() ** 2
        - 2 * np.cov(a, b)[0, 1] / (a.mean() * b.mean())
    ) / n
    assert rise.loc["exp_up", "ratio"] == pytest.approx(ratio, rel=1e-12)
    assert rise.loc["exp_up", "ratio_sem"] == pytest.approx(ratio * np.sqrt(var), rel=1e-9)


def test_rise_curvature_sem_from_weighted_per_event_fits():
    """curvature_sem: the std / sqrt(n) of the per-event curvatures, each event fitted by
    the same weighted least squares (weights 1/sem^2 of the mean curve) as the mean."""
    table, onsets = curves_table({"p": lambda d: 0.02 * (d + 20) ** 2})
    st = epoch_average(table, onsets)
    row = rise_summary(st).loc["p"]
    # every event's window, straight from the table: Delta t = -20 .. -0.2 (early .. late)
    col = table["p"].to_numpy()
    windows = np.stack([col[o - 100 : o] for o in onsets])
    tau = np.arange(-100, 0) * DT
    n = windows.shape[0]
    sem = windows.std(axis=0, ddof=1) / np.sqrt(n)
    fit = np.polynomial.polynomial.polyfit  # weights multiply residuals: 1/sigma
    per_event = np.array([2 * fit(tau, w, 2, w=1 / sem)[2] for w in windows])
    expected_sem = per_event.std(ddof=1) / np.sqrt(n)
    mean_curvature = 2 * fit(tau, windows.mean(axis=0), 2, w=1 / sem)[2]
    assert row["curvature"] == pytest.approx(mean_curvature, rel=1e-9)
    assert row["curvature"] == pytest.approx(per_event.mean(), rel=1e-9)  # WLS is linear
    assert row["curvature_sem"] == pytest.approx(expected_sem, rel=1e-9)
    assert row["curvature_z"] == pytest.approx(row["curvature"] / row["curvature_sem"], rel=1e-12)
    # the check can tell the weights apart: equal weights give a sem about 1 % off,
    # far outside the tolerance above
    unweighted = np.array([2 * fit(tau, w, 2)[2] for w in windows])
    assert abs(unweighted.std(ddof=1) / np.sqrt(n) - expected_sem) > 1e-3 * expected_sem


def test_series_that_starts_in_a_slip_and_never_ends():
    t = np.arange(200) * 0.2
    vx = np.full(200, 5e-3)  # above v_rough throughout
    events = detect_slips(t, vx)
    assert len(events) == 0
    assert events.leading_slip_end == -1
