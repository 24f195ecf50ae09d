"""The main job end to end on a tiny cell, and on the demo preset (slow)."""

import os

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.runs import measure_windows, run_stats, with_derived
from stickslip.analysis.slips import SlipDetection, detect_slips
from stickslip.analysis.windows import window_samples
from stickslip.cli import main
from stickslip.model.config import load_preset
from stickslip.model.errors import StickslipError
from stickslip.orchestrate.stages import (
    cached_table,
    forecast_is_fresh,
    read_json,
    simulate_stage,
    window_measures,
)
from stickslip.simulate.run import checkpoint_path, simulate
from stickslip.store import open_run
from test_run import tiny

TINY = ["--set", "n_particles=60", "--set", "box_width=8.0", "--set", "top_wall_particles=7",
        "--set", "prepare_steps=2000", "--set", "samples=3000", "--set", "frame_every=100",
        "--set", "checkpoint_every=500", "--set", "relax_ratio=1e-3"]  # fmt: skip


def test_main_job_writes_report_and_reuses_finished_stages(tmp_path, capsys):
    out = tmp_path / "job"
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'report' / 'index.html'}" in printed
    assert "slips:" in printed
    assert "time: simulation " in printed  # the wall time of every stage
    for name in ("run.h5", "events.csv", "measures.parquet", "report/index.html",
                 "report/verdict.csv", "report/forecast/forecast.json"):  # fmt: skip
        assert (out / name).exists(), name
    forecast_json = out / "report" / "forecast" / "forecast.json"
    run, forecast = _identity(out / "run.h5"), _identity(forecast_json)
    table = pd.read_parquet(out / "measures.parquet")
    (out / "measures.parquet").write_bytes(b"PAR1 damaged")  # recomputed, not trusted
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0  # second run: nothing redone
    assert _identity(out / "run.h5") == run  # the finished run and forecast are reused
    assert _identity(forecast_json) == forecast
    pd.testing.assert_frame_equal(pd.read_parquet(out / "measures.parquet"), table)
    reused = capsys.readouterr().out  # the forecast read back from forecast.json
    assert _forecast_lines(reused) == _forecast_lines(printed) != []
    assert forecast_is_fresh([out / "run.h5"], forecast_json.parent)
    forecast_json.write_text('{"stride": 10}')  # not a forecast: made again, not shown
    assert not forecast_is_fresh([out / "run.h5"], forecast_json.parent)


def _forecast_lines(printed: str) -> list[str]:
    return [line for line in printed.splitlines()
            if line.startswith(("forecast", "time to failure"))]  # fmt: skip


def test_main_job_refuses_a_folder_of_another_config(tmp_path, capsys):
    out = tmp_path / "job"
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0
    capsys.readouterr()
    assert main(["run", "-o", str(out), "-q", *TINY, "--set", "mu=0.5"]) == 2
    assert "another config" in capsys.readouterr().err


def test_main_job_refuses_a_damaged_finished_run_instead_of_overwriting_it(tmp_path, capsys):
    """A finished run (no checkpoint left) cut short is not simulated again over what is
    intact in it: the job says what is intact and how to salvage it, and leaves the file
    as it was. Cut so short that nothing can be read, it is simulated again."""
    out = tmp_path / "job"
    job = ["run", "-o", str(out), "-q", "--no-forecast", *TINY]
    assert main(job) == 0
    run = out / "run.h5"
    whole = run.read_bytes()
    assert not checkpoint_path(run).exists()
    run.write_bytes(whole[: int(0.9 * len(whole))])  # the wall series is intact
    capsys.readouterr()
    assert main(job) == 2
    err = capsys.readouterr().err
    assert f"{run}: cut short" in err and "intact: the wall series" in err
    assert f"stickslip salvage {run}" in err
    assert run.read_bytes() == whole[: int(0.9 * len(whole))]
    run.write_bytes(whole[: int(0.3 * len(whole))])  # nothing intact: nothing to lose
    assert main(job) == 0
    with open_run(run) as again:
        assert "production" in [p["name"] for p in again.phases]


@pytest.mark.slow
def test_demo_preset_sticks_and_slips(tmp_path):
    """The demo cell over 5e4 tau_c (1e5 tau_c give 91-114 onsets, a third of them above
    1e-2, docs/reproduction.md): quiet sticks below v*_f broken by slips, at least ten of
    them an order of magnitude above it (the paper's rule also counts the smaller
    crossings)."""
    cfg = load_preset("demo")
    path = simulate(cfg.replace(samples=250_000), tmp_path / "run.h5", progress=False)
    with open_run(path) as run:
        events = detect_slips(run.wall["time"], run.wall["vx"])
    assert len(events) >= 30
    ended = events.table[events.table["ended"]]  # a slip cut by the run's end has no peak
    assert len(ended) >= len(events) - 1
    assert (ended["peak_vx"] > 2e-3).all()
    assert (ended["peak_vx"] > 1e-2).sum() >= 10  # an order of magnitude above v*_f
    assert events.v_fine < 1e-3


def _identity(path):
    """What changes when a file is written again (the caches are replaced atomically)."""
    st = path.stat()
    return st.st_ino, st.st_mtime_ns, path.read_bytes()


def test_simulate_stage_reuses_a_finished_run_and_refuses_another_config(tmp_path):
    cfg = tiny()
    path = tmp_path / "run.h5"
    assert simulate_stage(cfg, path, progress=False) == "ran"
    done = _identity(path)
    assert simulate_stage(cfg, path, progress=False) == "reused"
    assert _identity(path) == done
    with pytest.raises(StickslipError, match="another config"):
        simulate_stage(cfg.replace(mu=0.5), path, progress=False)
    assert _identity(path) == done


class _Stop(Exception):
    pass


def test_simulate_stage_resumes_a_killed_run(tmp_path):
    cfg = tiny()
    whole = simulate(cfg, tmp_path / "whole.h5", progress=False)
    path = tmp_path / "run.h5"

    def stop(frame, seen=[]):  # noqa: B006 (counts calls)
        seen.append(frame)
        if len(seen) == 50:
            raise _Stop

    with pytest.raises(_Stop):
        simulate(cfg, path, progress=False, observers=(stop,))
    assert checkpoint_path(path).exists()
    assert simulate_stage(cfg, path, progress=False) == "resumed"
    assert not checkpoint_path(path).exists()
    with open_run(whole) as a, open_run(path) as b:
        assert b.n_samples == cfg.samples
        np.testing.assert_array_equal(a.wall["vx"], b.wall["vx"])
    assert simulate_stage(cfg, path, progress=False) == "reused"


def _events(path, onsets):
    """SlipEvents with slips planted at `onsets` (samples) on the run's own time axis."""
    with open_run(path) as run:
        t = np.asarray(run.wall["time"])
    vx = np.full(t.size, 1e-5)
    for o in onsets:
        vx[o - 1] = 0.0  # below the fine threshold: the onset is o
        vx[o : o + 3] = 1e-2
    events = detect_slips(t, vx, params=SlipDetection(min_separation=1.0, end_window=2))
    assert events.onsets.tolist() == list(onsets)
    return events


def test_window_measures_are_reused_until_the_run_changes(tmp_path):
    cfg = tiny()
    run = simulate(cfg, tmp_path / "run.h5", progress=False)
    events = _events(run, [40, 110])
    cache = tmp_path / "measures.parquet"
    table = window_measures(run, cache, events, progress=False)
    window = window_samples(cfg.dt * cfg.sample_every)  # 20 tau_c at the run's spacing
    expected = measure_windows(run, events.onsets, window)
    pd.testing.assert_frame_equal(table, expected)
    written = _identity(cache)
    # a rerun reads the finished stage: the cache is not written again
    pd.testing.assert_frame_equal(window_measures(run, cache, events, progress=False), expected)
    assert _identity(cache) == written
    # a run of another config in its place is newer than the cache: measured again
    other = cfg.replace(seed=2)
    simulate(other, run, force=True, progress=False)
    again = window_measures(run, cache, events, progress=False)
    assert _identity(cache) != written
    pd.testing.assert_frame_equal(again, measure_windows(run, events.onsets, window))
    assert not again["wall_x"].equals(table["wall_x"])


def test_the_window_is_20_tau_c_at_any_sample_spacing(tmp_path):
    """At 0.1 tau_c a sample (half the presets' spacing) the window measured before each
    onset and the one the statistics average are both 20 tau_c: 200 samples."""
    cfg = tiny(samples=600, sample_every=5, frame_every=1)
    assert cfg.dt * cfg.sample_every == pytest.approx(0.1)
    run = simulate(cfg, tmp_path / "run.h5", progress=False)
    onsets = [250, 520]
    events = _events(run, onsets)
    table = window_measures(run, tmp_path / "measures.parquet", events, progress=False)
    measured = np.flatnonzero(np.isfinite(table["Z"].to_numpy()))
    expected = np.concatenate([np.arange(o - 200, o + 1) for o in onsets])  # onset included
    np.testing.assert_array_equal(measured, expected)
    with open_run(run) as r:
        stats = run_stats(with_derived(table), events, r.wall["time"])
    assert stats.delta_t.size == 201
    assert stats.delta_t[0] == pytest.approx(-20.0) and stats.delta_t[-1] == 0.0


def test_cached_table_recomputes_only_what_is_stale_damaged_or_invalid(tmp_path):
    source, path = tmp_path / "run.h5", tmp_path / "table.parquet"
    source.write_bytes(b"run")
    calls = []

    def compute():
        calls.append(1)
        return pd.DataFrame({"a": np.arange(3.0) + len(calls)})

    first = cached_table(path, source, compute)
    assert len(calls) == 1 and first["a"].tolist() == [1.0, 2.0, 3.0]
    pd.testing.assert_frame_equal(cached_table(path, source, compute), first)
    assert len(calls) == 1  # fresh and readable: reused
    assert cached_table(path, source, compute, valid=lambda t: len(t) == 4)["a"][0] == 2.0
    assert len(calls) == 2  # not valid: computed again
    stamp = path.stat().st_mtime_ns
    os.utime(source, ns=(stamp + 10**9, stamp + 10**9))  # the source is newer
    assert cached_table(path, source, compute)["a"][0] == 3.0 and len(calls) == 3
    path.write_bytes(b"PAR1 damaged")
    os.utime(path, ns=(stamp + 2 * 10**9, stamp + 2 * 10**9))
    assert cached_table(path, source, compute)["a"][0] == 4.0 and len(calls) == 4
    assert pd.read_parquet(path)["a"][0] == 4.0


def test_read_json_trusts_only_a_fresh_readable_object(tmp_path):
    source, path = tmp_path / "run.h5", tmp_path / "forecast.json"
    source.write_bytes(b"run")
    assert read_json(path, source) is None  # none yet
    path.write_text('{"stride": 10}')
    assert read_json(path, source) == {"stride": 10}
    for damaged in ("{", "[1, 2]", ""):
        path.write_text(damaged)
        assert read_json(path, source) is None, damaged
    path.write_text('{"stride": 10}')
    stamp = path.stat().st_mtime_ns
    os.utime(source, ns=(stamp + 10**9, stamp + 10**9))  # the run is newer: stale
    assert read_json(path, source) is None
