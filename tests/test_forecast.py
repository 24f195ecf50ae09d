"""Slip forecasting: planted precursors are found, noise is not, the time split is clean."""

import json

import numpy as np
import pandas as pd
import pytest

from measure_fixtures import lattice_cell
from stickslip.analysis.slips import detect_slips
from stickslip.forecast.driver import forecast_run, forecast_runs, headline_lines
from stickslip.forecast.evaluation import MIN_TEST_SLIPS, forecast_table, forecast_tables, pool
from stickslip.forecast.labels import FEATURE_SETS, SETS, slip_cycles, stick_labels
from stickslip.forecast.results import ForecastResult, SetScore
from stickslip.forecast.splits import realization_split, split_leaks, time_split
from stickslip.measures.pipeline import COLUMNS, measure_table
from stickslip.measures.strided import rows_path
from stickslip.model.config import Config
from stickslip.model.frame import Wall
from stickslip.present.page import forecast_html
from stickslip.present.plots import forecast_figures
from stickslip.simulate.run import simulate
from stickslip.store import RunWriter, open_run

SLIP = 4.0  # tau_c, duration of every synthetic slip


def synthetic(n_cycles=60, ramp=True, seed=0, ttf=False):
    """A measure table (one row per tau_c, noise everywhere) and its slip cycles; with
    `ramp`, W2B0 rises linearly over the 3 tau_c before every onset."""
    rng = np.random.default_rng(seed)
    intervals = rng.uniform(15.0, 45.0, n_cycles)
    onsets = 10.0 + np.cumsum(intervals)
    cycles = pd.DataFrame({"onset_time": onsets, "prev_end_time": onsets - intervals + SLIP})
    cycles.loc[0, "prev_end_time"] = np.nan  # no slip before the first one
    time = np.arange(0.0, onsets[-1] + 20.0)
    table = pd.DataFrame(rng.normal(size=(time.size, len(COLUMNS))), columns=COLUMNS)
    table["time"] = time
    to_onset = onsets[np.minimum(np.searchsorted(onsets, time, "right"), n_cycles - 1)] - time
    if ramp:
        table["W2B0"] += 5.0 * np.clip(4.0 - to_onset, 0.0, None)
    if ttf:  # a measure that is the time to failure itself
        table["Z"] = to_onset
    return table, cycles


@pytest.fixture(scope="module")
def planted():
    table, cycles = synthetic()
    return forecast_table(table, cycles, horizons=(2,), importance=True)


@pytest.fixture(scope="module")
def noise():
    table, cycles = synthetic(ramp=False, seed=1)
    return forecast_table(table, cycles, horizons=(2,), importance=False)


def test_planted_precursor_is_forecast_nearly_perfectly(planted):
    assert planted.status == "ok"
    h2 = planted.primary.horizons["2"]
    for name in ("local", "all"):
        assert h2.sets[name].auc > 0.95
        assert h2.sets[name].beats_baselines
    assert h2.sets["global"].auc < 0.8  # no precursor there
    assert next(iter(h2.importance["local"])) == "W2B0"
    leads = h2.lead_times["local"]
    assert leads.n_warned >= 0.9 * leads.n_events


def test_no_information_gives_auc_near_one_half(noise):
    h2 = noise.primary.horizons["2"]
    for name in FEATURE_SETS:
        for model in ("logistic", "boosted"):
            assert abs(h2.models[name][model].auc - 0.5) < 0.1
        assert not h2.sets[name].beats_baselines or h2.sets[name].p_beats_baselines < 0.99


def test_time_split_leaks_nothing():
    table, cycles = synthetic(n_cycles=30)
    labels = stick_labels(table, cycles)
    split = time_split(labels, 0.6, min_gap=7.0)
    assert split_leaks(labels, split, cycles, 7.0) == []
    side = labels["cycle"].map(
        {**dict.fromkeys(split.train, "train"), **dict.fromkeys(split.test, "test")}
    )
    train, test = labels[side == "train"], labels[side == "test"]
    assert test["time"].min() - train["time"].max() >= 7.0
    assert cycles["onset_time"].iloc[list(split.gap)].max() < test["time"].min()
    assert not set(train["cycle"]) & set(test["cycle"])
    assert len(split.gap) >= 1
    # every stick row lies between the previous slip's end and its own onset
    c = cycles.iloc[labels["cycle"]]
    t = labels["time"].to_numpy()
    assert np.all(t >= c["prev_end_time"].to_numpy()) and np.all(t < c["onset_time"].to_numpy())
    bad = split.__class__(split.train, (), split.train[-1:] + split.test, 0.0, 0.0)
    assert split_leaks(labels, bad, cycles, 7.0)


def test_result_has_the_forecast_json_shape(planted):
    data = json.loads(json.dumps(planted.to_json()))
    assert set(data["horizons"]["2"]) == set(SETS)
    for entry in data["horizons"]["2"].values():
        assert 0.0 <= entry["auc"] <= 1.0 and 0.0 <= entry["ap"] <= 1.0
    assert set(data["models"]["2"]["local"]) == {"logistic", "boosted", "validation_auc"}
    assert set(data["horizons"]["2"]["local"]) == {
        "auc", "ap", "model", "auc_ci", "p_beats_baselines", "auc_over_baselines",
        "ap_over_baselines", "beats_baselines"}  # fmt: skip
    assert data["horizon_status"] == {"2": "ok"} and data["split_kind"] == "time"
    assert data["counts"]["2"]["test_slips"] == planted.primary.horizons["2"].counts.test_slips
    assert "<table>" in forecast_html(planted)


def round_trips(result: ForecastResult) -> bool:
    """forecast.json of `result`, read back as a ForecastResult, gives the same JSON."""
    data = json.loads(json.dumps(result.to_json()))
    again = ForecastResult.from_json(data)
    return again.to_json() == data and headline_lines(again) == headline_lines(result)


def test_forecast_json_reads_back_to_the_same_result(planted):
    assert round_trips(planted)
    table, cycles = synthetic(n_cycles=16, seed=5)
    few = forecast_table(table, cycles, horizons=(0.01, 1), importance=False)
    statuses = [h.status for h in few.primary.horizons.values()]
    assert statuses == ["no_positives", "too_few_test_slips"] and round_trips(few)
    runs = [synthetic(n_cycles=20, seed=8), synthetic(n_cycles=2, seed=9)]  # too few to split
    tables, cycles = [t for t, _ in runs], [c for _, c in runs]  # by realization
    result = forecast_tables(tables, cycles, [0.0, 0.0], horizons=(2,), importance=False)
    assert result.split_kind == "realization" and result.status == "too_few_slips"
    assert result.other_splits["time"].split["kind"] == "time" and round_trips(result)
    with pytest.raises(ValueError, match="not a forecast.json"):
        ForecastResult.from_json({"stride": 10})


def test_too_few_slips_is_a_clear_result():
    table, cycles = synthetic(n_cycles=4)
    result = forecast_table(table, cycles, horizons=(1, 2, 5))
    assert result.status == "too_few_slips" and "more slips" in result.message
    assert result.primary.horizons["5"].sets["local"] == SetScore(None, None)
    assert result.to_json()["horizons"]["5"]["local"] == {"auc": None, "ap": None}
    assert round_trips(result)
    assert "more slips" in forecast_html(result)


def too_few_message(n_cycles: int) -> str:
    return (f"the forecast needs more slips: {n_cycles} slip cycles with stick samples, at "
            "least 6 (and two on each side of the split)")  # fmt: skip


def test_forecast_run_end_to_end_on_a_tiny_run(tmp_path):
    """A real run: the rows its production recorded are those measure_table gives on the
    frames stored in its file, and a run with too few slips says so, exactly."""
    cfg = Config(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
                 prepare_steps=2000, samples=1000, frame_every=1, checkpoint_every=500,
                 threads=1)  # fmt: skip
    path = simulate(cfg, tmp_path / "run.h5", progress=False, measure_every=5)
    assert rows_path(path).exists()  # recorded in production: strided_measures reads them
    result = forecast_run(path, tmp_path / "fc", stride=5)
    data = json.loads((tmp_path / "fc" / "forecast.json").read_text())
    assert data == result.to_json() == ForecastResult.from_json(data).to_json()
    assert set(data["horizons"]) == {"1", "2", "5"}
    measured = pd.read_parquet(tmp_path / "fc" / "forecast_measures.parquet")
    assert (measured["realization"] == 0).all()
    with open_run(path) as run:
        n_samples = run.n_samples
        wall = {k: np.asarray(run.wall[k]) for k in ("time", "vx", "x", "y", "spring_force")}
        assert run.n_frames == n_samples  # every frame stored
        stored = measure_table(run.cell, run.frames())
    samples = list(range(0, n_samples - 1, 5))
    assert measured["sample"].tolist() == samples
    expected = stored.iloc[samples].reset_index(drop=True)
    # the file keeps velocities in float32, the engine measured them in float64
    rounded = ["v_mean", "v_std", "Ek", "Ek_Ep"]
    exact = [c for c in COLUMNS if c not in rounded]
    pd.testing.assert_frame_equal(measured[exact], expected[exact], check_exact=True)
    np.testing.assert_allclose(measured[rounded], expected[rounded], rtol=1e-5)
    # the slips, from the run's wall series
    time = wall["time"]
    events = detect_slips(time, wall["vx"], x=wall["x"], y=wall["y"],
                          spring_force=wall["spring_force"])  # fmt: skip
    assert data["n_slips"] == result.n_slips == len(events)
    cycles = slip_cycles(events, time)
    with_stick = stick_labels(measured, cycles, float(np.median(np.diff(time))))
    n_cycles = with_stick["cycle"].nunique()
    assert n_cycles < 6  # the tiny cell slips rarely, if at all
    assert data["status"] == result.status == "too_few_slips"
    assert data["n_events"] == n_cycles
    assert data["message"] == too_few_message(n_cycles)
    assert {h: r.status for h, r in result.primary.horizons.items()} == dict.fromkeys(
        ("1", "2", "5"), "too_few_slips")  # fmt: skip
    assert all(e == {"auc": None, "ap": None} for h in data["horizons"].values()
               for e in h.values())  # no score  # fmt: skip
    assert headline_lines(result) == [f"forecast: {too_few_message(n_cycles)}"]
    assert too_few_message(n_cycles) in forecast_html(result)

    pooled = forecast_runs([path, path], tmp_path / "two", stride=5, progress=False)
    data = json.loads((tmp_path / "two" / "forecast.json").read_text())
    assert data == pooled.to_json() == ForecastResult.from_json(data).to_json()
    assert data["n_realizations"] == 2 and data["run"] == ["run.h5", "run.h5"]
    assert data["n_slips"] == pooled.n_slips == 2 * len(events)
    assert data["split_kind"] == "realization" and data["status"] == "too_few_slips"
    assert data["message"] == (
        "the split by realization needs at least two slip cycles on "
        f"each side: {n_cycles} in training, {n_cycles} in test"
    )
    assert pooled.other_splits["time"].message == too_few_message(2 * n_cycles)
    rows = pd.read_parquet(tmp_path / "two" / "forecast_measures.parquet")
    assert rows["realization"].tolist() == [0] * len(measured) + [1] * len(measured)


def planted_run(path, n_slips=34, seed=0, dt=0.2):
    """A run file of a wall series only (no frames): quiet stick (v_x ~ 1e-4) and n_slips
    slips of 3 tau_c, 35-45 tau_c apart. Returns the planted onset times."""
    rng = np.random.default_rng(seed)
    onsets = 10.0 + np.cumsum(rng.uniform(35.0, 45.0, n_slips))
    time = np.arange(0.0, onsets[-1] + 20.0, dt)
    vx = 1e-4 + 2e-5 * rng.standard_normal(time.size)
    for onset in onsets:
        s = time - onset
        vx += np.where((s > 0) & (s < 3.0), 2e-2 * np.sin(np.pi * s / 3.0), 0.0)
    x = np.cumsum(vx) * dt
    force = 0.012 * (1.5e-3 * time + 1.0 - x)
    cell, *_ = lattice_cell()
    with RunWriter.create(path, cell, "", {}, seed, frame_every=10**9) as writer:
        for k in range(time.size):
            writer.append_sample(10 * k, time[k], Wall(x[k], 4.0, vx[k], 0.0, 0.0, 0.0,
                                                      force[k], 1.5e-3 * time[k]))  # fmt: skip
    return onsets


def test_forecast_run_scores_a_run_with_enough_slips(tmp_path):
    """forecast_run on a run file with 34 slips and a measure table in which W2B0 ramps up
    over the 3 tau_c before every onset: scored, found, and written out."""
    path = tmp_path / "planted.h5"
    onsets = planted_run(path)
    with open_run(path) as run:
        time = np.asarray(run.wall["time"])
    stride = 5
    samples = np.arange(0, time.size - 1, stride)
    rng = np.random.default_rng(1)
    table = pd.DataFrame(rng.normal(size=(samples.size, len(COLUMNS))), columns=COLUMNS)
    table.insert(0, "sample", samples)
    table["time"] = time[samples]
    k = np.searchsorted(onsets, table["time"], "right")
    to_onset = np.where(k < onsets.size, onsets[np.minimum(k, onsets.size - 1)] - table["time"],
                        np.inf)  # fmt: skip
    table["W2B0"] += 5.0 * np.clip(4.0 - to_onset, 0.0, None)
    result = forecast_run(path, tmp_path / "fc", stride=stride, horizons=(2,), table=table,
                          draw=forecast_figures)  # fmt: skip
    assert result.n_slips == onsets.size  # every planted slip detected in the wall series
    assert result.n_events == onsets.size - 1  # the first has no stick phase before it
    assert result.status == "ok" and result.split_kind == "time"
    h2 = result.primary.horizons["2"]
    assert h2.counts.test_slips >= MIN_TEST_SLIPS
    assert h2.sets["local"].auc > 0.95 and h2.sets["local"].beats_baselines
    assert h2.sets["global"].auc < 0.8  # noise only
    assert next(iter(h2.importance["local"])) == "W2B0"
    data = json.loads((tmp_path / "fc" / "forecast.json").read_text())
    assert data == result.to_json() and data["horizons"]["2"]["local"]["auc"] > 0.95
    assert data["stride"] == stride and data["sample_spacing"] == pytest.approx(0.2)
    written = pd.read_parquet(tmp_path / "fc" / "forecast_measures.parquet")
    pd.testing.assert_frame_equal(written.drop(columns="realization"), table)
    assert set(result.figures) == {"roc", "lead_times"}  # drawn by the draw handed in
    assert all((tmp_path / "fc" / name).stat().st_size > 0 for name in result.figures.values())
    assert any("test AUC" in line for line in headline_lines(result))


def test_realization_split_never_shares_a_realization():
    for k in range(2, 9):
        train, test = realization_split(k)
        assert train and test and not set(train) & set(test)
        assert sorted(train + test) == list(range(k))
    assert realization_split(1) is None


def test_forecast_by_realization_trains_and_tests_on_different_runs(capsys):
    runs = [synthetic(n_cycles=25, seed=s) for s in range(3)]
    tables, cycles = [t for t, _ in runs], [c for _, c in runs]
    result = forecast_tables(tables, cycles, [0.0] * 3, horizons=(2,), importance=False,
                             progress=True)  # fmt: skip
    assert "forecast: 100%" in capsys.readouterr().err  # 2 splits x (1 horizon + ttf) fits
    assert result.split_kind == "realization" and result.status == "ok"
    split = result.primary.split
    assert split["train_realizations"] == [0] and split["test_realizations"] == [1, 2]
    labels = pool(tables, cycles, [0.0] * 3).labels
    real_of = labels.groupby("cycle")["realization"].first()
    assert set(real_of[split["train_events"]]) == {0}
    assert set(real_of[split["test_events"]]) == {1, 2}
    assert result.primary.horizons["2"].sets["local"].auc > 0.95  # the planted precursor
    assert result.primary.horizons["2"].counts.test_slips >= MIN_TEST_SLIPS
    time = result.other_splits["time"]  # kept beside it, within each realization
    assert time.split["kind"] == "time" and time.status == "ok"
    assert not set(time.split["train_events"]) & set(time.split["test_events"])
    assert list(result.splits) == ["realization", "time"] and round_trips(result)
    lines = headline_lines(result)
    assert any("split by realization" in line and "test slips" in line and "[" in line
               for line in lines)  # fmt: skip
    assert any("split by time" in line for line in lines)
    assert "Split by time" in forecast_html(result)


def test_time_to_failure_regression_finds_it_and_not_noise():
    table, cycles = synthetic(n_cycles=40, ramp=False, seed=3, ttf=True)
    found = forecast_table(table, cycles, horizons=(2,), importance=False).primary.ttf
    assert found.status == "ok" and found.test_slips >= MIN_TEST_SLIPS
    assert found.sets["global"].r2 > 0.9  # Z is the time to failure
    assert found.sets["all"].r2 > 0.9
    lo, hi = found.sets["global"].r2_ci
    assert lo <= found.sets["global"].r2 <= hi
    table, cycles = synthetic(n_cycles=80, ramp=False, seed=4)  # enough slips not to overfit
    noise = forecast_table(table, cycles, horizons=(2,), importance=False).primary.ttf
    for name in FEATURE_SETS:
        assert abs(noise.sets[name].r2) < 0.1


def test_too_few_test_slips_gives_no_number():
    table, cycles = synthetic(n_cycles=16, seed=5)  # about 5 test slips
    result = forecast_table(table, cycles, horizons=(1, 2), importance=False)
    assert result.status == "too_few_test_slips"
    for h in ("1", "2"):
        horizon = result.primary.horizons[h]
        assert horizon.status == "too_few_test_slips"
        assert horizon.note.startswith("too few test slips")
        assert 0 < horizon.counts.test_slips < MIN_TEST_SLIPS
        assert horizon.sets["all"].auc is None
    assert result.primary.ttf.status == "too_few_test_slips"
    lines = headline_lines(result)
    assert lines and all("too few test slips" in line for line in lines)
    assert not any("AUC" in line for line in lines)
    assert "too few test slips" in forecast_html(result)


def test_importance_uses_every_test_row_up_to_its_cap_then_a_fixed_subset():
    from stickslip.forecast.evaluation import IMPORTANCE_ROWS, importance_rows

    small = np.arange(5, 500)
    y_small = (small % 7 == 0).astype(int)
    np.testing.assert_array_equal(importance_rows(small, y_small), small)
    big = np.arange(3 * IMPORTANCE_ROWS) + 11
    y = (big % 10 == 0).astype(int)
    rows = importance_rows(big, y)
    assert rows.size == IMPORTANCE_ROWS and np.all(np.diff(rows) > 0)
    assert set(rows) <= set(big) and 0 < y[rows - 11].sum() < rows.size
    np.testing.assert_array_equal(rows, importance_rows(big, y))  # reproducible
    none = np.zeros_like(y)  # one class only: the subset cannot help, all rows are used
    np.testing.assert_array_equal(importance_rows(big, none), big)
