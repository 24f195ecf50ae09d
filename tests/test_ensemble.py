"""Ensembles of realizations (stickslip.orchestrate.ensemble), pooling and the verdict
(stickslip.analysis.verdict)."""

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.epochs import epoch_average, pool_epochs
from stickslip.analysis.runs import measure_windows, run_events, run_stats, with_derived
from stickslip.analysis.verdict import AFTER_CLAIMS, CLAIMS, COLUMNS, VERDICTS
from stickslip.cli import main
from stickslip.model.config import apply_overrides, load_preset
from stickslip.orchestrate.ensemble import checkpoint_meta, realization_dir
from stickslip.simulate.run import checkpoint_path, simulate
from stickslip.store import open_run

DT = 0.2

# a 60-disk cell with a stiff spring: about ten slips in 6000 samples, in seconds
SLIPPY = ["n_particles=60", "box_width=8.0", "top_wall_particles=7", "prepare_steps=2000",
          "samples=6000", "frame_every=100", "checkpoint_every=500", "relax_ratio=1e-3",
          "k_s=0.1"]  # fmt: skip
SETS = [arg for kv in SLIPPY for arg in ("--set", kv)]
REPORT_TABLES = ("events.csv", "epoch.csv", "rise.csv", "verdict.csv")


def slippy_config():
    return apply_overrides(load_preset("demo"), SLIPPY)


# ----------------------------------------------------------------------------- synthetic


def curves(shapes, n_events=60, seed=5, noise=0.05):
    """A table of events 200 samples apart: column m holds scale * shape(Delta t) + noise in
    each event's window (scale ~ 1 +- 0.2 per event)."""
    rng = np.random.default_rng(seed)
    onsets = 150 + 200 * np.arange(n_events)
    dts = np.arange(-100, 1) * DT
    cols = {}
    for name, shape in shapes.items():
        col = np.zeros(onsets[-1] + 10)
        for o in onsets:
            scale = 1 + 0.2 * rng.standard_normal()
            col[o - 100 : o + 1] = scale * shape(dts) + noise * rng.standard_normal(101)
        cols[name] = col
    table = pd.DataFrame({"time": np.arange(onsets[-1] + 10) * DT, **cols})
    return epoch_average(table, onsets)


def line(d):
    return 2 + 0.1 * (d + 20)


def test_pool_epochs_is_the_concatenation():
    a = curves({"TP0": line}, n_events=5, seed=1)
    b = curves({"TP0": line}, n_events=7, seed=2)
    pooled = pool_epochs([(3, a), (4, b)])
    np.testing.assert_array_equal(pooled.values, np.concatenate([a.values, b.values]))
    assert pooled.realization.tolist() == [3] * 5 + [4] * 7
    values = pooled.values[:, :, 0]
    np.testing.assert_allclose(pooled.mean("TP0"), values.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(pooled.sem("TP0"), values.std(axis=0, ddof=1) / np.sqrt(12),
                               rtol=1e-12)  # fmt: skip
    with pytest.raises(ValueError, match="realization 9"):
        pool_epochs([(3, a), (9, epoch_average(pd.DataFrame({"time": np.arange(300) * DT,
                                                             "Z": 0.0}), [150]))])  # fmt: skip


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(("args", "words"), [
    (["--realizations", "0"], "--realizations must be >= 1"),
    (["--realizations", "2", "--workers", "0"], "--workers must be >= 1"),
])  # fmt: skip
def test_bad_counts(tmp_path, capsys, args, words):
    assert main(["run", "-o", str(tmp_path / "e"), "-q", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1


def test_unreachable_scheduler(tmp_path, capsys):
    pytest.importorskip("distributed")  # its defaults first: the override below is restored
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        code = main(["run", "-o", str(tmp_path / "e"), "-q", "--realizations", "2",
                     "--scheduler", "tcp://127.0.0.1:9", *SETS])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
    assert err.count("\n") == 1


def test_another_config_is_refused(tmp_path, capsys):
    from stickslip.orchestrate.ensemble import check_ensemble_config

    out = tmp_path / "e"
    out.mkdir()
    check_ensemble_config(slippy_config(), out)
    code = main(["run", "-o", str(out), "-q", "--realizations", "2", *SETS, "--set", "mu=0.5"])
    err = capsys.readouterr().err
    assert code == 2 and f"{out}: holds an ensemble of another config" in err


# ----------------------------------------------------------------------------- ensembles


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    """The interface: `stickslip run demo --realizations 2 --workers 2 -o DIR`."""
    out = tmp_path_factory.mktemp("ensemble") / "e"
    assert main(["run", "demo", "--realizations", "2", "--workers", "2", "-o", str(out), "-q",
                 *SETS]) == 0  # fmt: skip
    return out


def test_ensemble_layout_and_report(ensemble, capsys):
    for k in (0, 1):
        assert (ensemble / "realizations" / f"r{k:03d}" / "run.h5").exists()
    report = ensemble / "report"
    events = pd.read_csv(report / "events.csv")
    assert set(events["realization"]) <= {0, 1} and len(events) > 0
    verdict = pd.read_csv(report / "verdict.csv")
    assert list(verdict.columns) == list(COLUMNS)
    windows = {w: set(verdict.loc[verdict["window"] == w, "measure"]) for w in
               ("fixed", "cycle", "all", "after")}  # fmt: skip
    assert windows["fixed"] == windows["cycle"] == windows["all"] == set(CLAIMS)
    assert windows["after"] == set(AFTER_CLAIMS) and len(verdict) == 3 * len(CLAIMS) + 1
    assert verdict["verdict"].isin(VERDICTS).all() and verdict["reason"].str.len().min() > 5
    fixed = verdict[(verdict["window"] == "fixed") & (verdict["verdict"] != "untestable")]
    used = pd.read_csv(report / "realizations.csv")["used"].sum()
    assert (fixed["n_events"] <= used).all() and (fixed["n_controls"] > 0).all()
    phase = pd.read_csv(report / "phase.csv", index_col="phase")  # the cycle, 0 -> 1
    assert np.all(np.diff(phase.index) > 0) and 0 < phase.index[0] < phase.index[-1] < 1
    assert {"W2B0_mean", "W2B0_sem", "n"} <= set(phase.columns)
    table = pd.read_csv(report / "realizations.csv")
    assert table["seed"].tolist() == [1, 2] and set(table["status"]) == {"ran"}
    page = (report / "index.html").read_text()
    assert page.index("Does it reproduce the paper?") < page.index("Realizations")
    assert page.index("Realizations") < page.index("What changes before a slip")


def test_pooled_forecast_reads_back(ensemble):
    from stickslip.forecast.results import ForecastResult

    data = json.loads((ensemble / "report" / "forecast" / "forecast.json").read_text())
    result = ForecastResult.from_json(data)
    assert result.to_json() == data and result.run == ["run.h5", "run.h5"]
    assert '<section id="forecast">' in (ensemble / "report" / "index.html").read_text()


def test_pooled_events_are_the_single_runs(ensemble, tmp_path):
    """Each realization is the run of its seed alone, bit for bit, and so are its events
    and the windows before them."""
    pooled = pd.read_csv(ensemble / "report" / "events.csv")
    seen = []
    for k in (0, 1):
        alone = simulate(slippy_config().replace(seed=1 + k), tmp_path / f"{k}.h5",
                         progress=False)  # fmt: skip
        with open_run(realization_dir(ensemble, k) / "run.h5") as a, open_run(alone) as b:
            for key in ("time", "x", "y", "vx", "spring_force"):
                np.testing.assert_array_equal(a.wall[key], b.wall[key])
            time_ = b.wall["time"]
        events = run_events(alone)
        own = pooled[pooled["realization"] == k].drop(columns=["realization", "event"])
        pd.testing.assert_frame_equal(own.reset_index(drop=True), events.table)
        table = with_derived(measure_windows(alone, events.onsets, 100))
        seen.append(run_stats(table, events, time_))
    epoch = pd.read_csv(ensemble / "report" / "epoch.csv", index_col="delta_t")
    expected = pool_epochs(enumerate(seen)).frame
    assert sum(s.n_used for s in seen) > 0
    pd.testing.assert_frame_equal(epoch, expected, check_exact=True)


def test_kept_verdict_inputs_pool_to_the_ensembles_verdict(ensemble, tmp_path):
    """Each realization's verdict inputs kept as small tables (stickslip.analysis.verdict_inputs)
    give back its RunTables, and pooled they give the ensemble's verdict.csv byte for
    byte; a folder of something else is refused with its name."""
    from stickslip.analysis.runs import bed_height
    from stickslip.analysis.verdict_inputs import pooled_verdict_of, read_inputs, write_inputs
    from stickslip.model.errors import StickslipError
    from stickslip.orchestrate.ensemble import (
        realization_config,
        realization_tables,
        run_realization,
    )

    cfg = apply_overrides(load_preset("demo"), SLIPPY)
    kept = []
    for k in (0, 1):
        r = run_realization(realization_config(cfg, k), realization_dir(ensemble, k), k,
                            forecast=False)  # fmt: skip
        assert r.status == "reused"
        original = realization_tables(r)
        kept.append(write_inputs(original, bed_height(r.run), tmp_path / f"r{k}"))
        back, height = read_inputs(kept[-1])
        assert height == bed_height(r.run) and back.realization == k
        columns = [c for c in original.table.columns if c not in ("time", "sample")]
        for a, b in ((original.table, back.table), (original.controls, back.controls)):
            rows = np.isfinite(a["Z"].to_numpy())  # the measured frames: kept exactly
            assert 0 < rows.sum() < len(a) and np.isnan(b["wall_x"].to_numpy()[~rows]).all()
            pd.testing.assert_frame_equal(a.loc[rows, columns], b.loc[rows, columns],
                                          check_exact=True)  # fmt: skip
        pd.testing.assert_frame_equal(original.strided, back.strided, check_exact=True)
        pd.testing.assert_frame_equal(original.events.table, back.events.table)
        np.testing.assert_array_equal(original.control_at, back.control_at)
    verdict, _ = pooled_verdict_of(kept)
    text = io.StringIO()
    verdict.to_csv(text, index=False)
    assert text.getvalue().encode() == (ensemble / "report" / "verdict.csv").read_bytes()
    with pytest.raises(StickslipError, match="not a folder of verdict inputs"):
        read_inputs(tmp_path)


def _tables(out):
    return {name: (out / "report" / name).read_bytes() for name in REPORT_TABLES}


def test_kill_9_then_rerun_gives_the_same_tables(ensemble, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "stickslip.cli", "run", "demo", "--realizations", "2",
           "--workers", "2", "-o", str(out), "-q", *SETS]  # fmt: skip
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    ckpt = checkpoint_path(realization_dir(out, 0) / "run.h5")
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        meta = checkpoint_meta(ckpt)
        if meta is not None and meta["phase"] == 3 and meta["samples"] >= 1000:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the ensemble ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ckpt.exists() and not (out / "report" / "verdict.csv").exists()
    assert main(["run", "demo", "--realizations", "2", "--workers", "2", "-o", str(out), "-q",
                 *SETS]) == 0  # fmt: skip
    assert _tables(out) == _tables(ensemble)
    status = pd.read_csv(out / "report" / "realizations.csv")["status"].tolist()
    assert status[0] == "resumed"


def test_failed_realization_is_reported_and_the_rest_pooled(ensemble, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(ensemble, out)
    r0, r1 = (realization_dir(out, k) for k in (0, 1))
    (r1 / "run.h5").unlink()
    checkpoint_path(r1 / "run.h5").write_bytes(b"not a checkpoint")
    cached = (r0 / "measures.parquet").read_bytes()
    (r0 / "measures.parquet").write_bytes(b"damaged")  # recomputed, not trusted
    assert main(["run", "demo", "--realizations", "2", "-o", str(out), "--workers", "1",
                 *SETS]) == 0  # fmt: skip
    printed = capsys.readouterr()
    assert "r001 (seed 2): failed: CheckpointError" in printed.err + printed.out
    # the headline ends with the stages' wall times and the slowest realization's own
    stages = re.search(r"^time: realizations [^\n]*, pooled verdict [^\n]*, pooled forecast"
                       r"[^\n]*$", printed.out, re.M)  # fmt: skip
    assert stages, printed.out
    assert re.search(r"^slowest realization r000: simulation \d+ s, measures \d+ s",
                     printed.out, re.M), printed.out  # fmt: skip
    table = pd.read_csv(out / "report" / "realizations.csv")
    assert table["status"].tolist() == ["reused", "failed"]
    assert "not a readable checkpoint" in table["error"][1]
    events = pd.read_csv(out / "report" / "events.csv")
    assert set(events["realization"]) == {0}
    pd.testing.assert_frame_equal(pd.read_parquet(r0 / "measures.parquet"),
                                  pd.read_parquet(io.BytesIO(cached)))  # fmt: skip
    page = (out / "report" / "index.html").read_text()
    assert "Failed: r001" in page and "CheckpointError" in page
