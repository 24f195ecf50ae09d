"""The main job end to end on a tiny cell, and on the demo preset (slow)."""

import json

import pandas as pd
import pytest

from stickslip.cli import main
from stickslip.config import load_preset
from stickslip.events import detect_slips
from stickslip.job import run_job
from stickslip.store import open_run

TINY = ["--set", "n_particles=60", "--set", "box_width=8.0", "--set", "top_wall_particles=7",
        "--set", "prepare_steps=2000", "--set", "samples=3000", "--set", "frame_every=100",
        "--set", "checkpoint_every=500", "--set", "relax_ratio=1e-3"]  # fmt: skip


def test_main_job_writes_report_and_reuses_finished_stages(tmp_path, capsys):
    out = tmp_path / "job"
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'report' / 'index.html'}" in printed
    assert "slips:" in printed
    for name in ("run.h5", "events.csv", "measures.parquet", "report/index.html",
                 "report/verdict.csv", "report/forecast/forecast.json"):  # fmt: skip
        assert (out / name).exists(), name
    stamp = (out / "run.h5").stat().st_mtime_ns
    table = pd.read_parquet(out / "measures.parquet")
    (out / "measures.parquet").write_bytes(b"PAR1 damaged")  # recomputed, not trusted
    (out / "report" / "forecast" / "forecast.json").write_text("{")
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0  # second run: nothing redone
    assert (out / "run.h5").stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(pd.read_parquet(out / "measures.parquet"), table)
    assert json.loads((out / "report" / "forecast" / "forecast.json").read_text())


def test_main_job_refuses_a_folder_of_another_config(tmp_path, capsys):
    out = tmp_path / "job"
    assert main(["run", "-o", str(out), "-q", *TINY]) == 0
    capsys.readouterr()
    assert main(["run", "-o", str(out), "-q", *TINY, "--set", "mu=0.5"]) == 2
    assert "another config" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_preset_sticks_and_slips(tmp_path):
    """The demo cell: quiet sticks below v*_f broken by at least 20 slips an order of
    magnitude above it (the paper's rule also counts the smaller crossings)."""
    result = run_job(load_preset("demo"), tmp_path / "demo", progress=False, forecast=False)
    with open_run(tmp_path / "demo" / "run.h5") as run:
        events = detect_slips(run.wall["time"], run.wall["vx"])
    assert len(events) >= 20
    ended = events.table[events.table["ended"]]  # a slip cut by the run's end has no peak
    assert len(ended) >= len(events) - 1
    assert (ended["peak_vx"] > 2e-3).all()
    assert (ended["peak_vx"] > 1e-2).sum() >= 20  # an order of magnitude above v*_f
    assert events.v_fine < 1e-3
    assert result.report.exists()
