"""Dask measures and sweeps (stickslip.orchestrate.dask)."""

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed", reason='needs Dask: pip install "stickslip[dask]"')

from stickslip.analysis.slips import SlipDetection, detect_slips  # noqa: E402
from stickslip.measures.pipeline import measure_table  # noqa: E402
from stickslip.model.config import Config  # noqa: E402
from stickslip.model.errors import StickslipError  # noqa: E402
from stickslip.orchestrate.dask import (  # noqa: E402
    dask_client,
    frame_chunks,
    gather_tasks,
    measure_table_dask,
)
from stickslip.orchestrate.sweep import load_sweep, regime, sweep  # noqa: E402
from stickslip.present.plots import plot_regime_map  # noqa: E402
from stickslip.simulate.run import checkpoint_path, simulate  # noqa: E402
from stickslip.store import open_run  # noqa: E402

TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, prepare_steps=300, discard_steps=100, samples=200,
            frame_every=1, checkpoint_every=50, threads=1)  # fmt: skip


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    return simulate(Config(**TINY), tmp_path_factory.mktemp("dask") / "run.h5", progress=False)


@pytest.fixture(scope="module")
def serial(run_path):
    with open_run(run_path) as run:
        return measure_table(run.cell, run.frames())


@pytest.fixture(scope="module")
def scheduler():
    with dask_client(workers=2) as client:
        yield client.scheduler.address


def test_frame_chunks():
    assert frame_chunks(5, 2) == [(0, 2), (2, 4), (4, 5)]
    assert frame_chunks(0, 3) == []
    with pytest.raises(StickslipError, match="chunk"):
        frame_chunks(5, 0)


def test_table_identical_on_local_cluster(run_path, serial):
    table = measure_table_dask(run_path, workers=2, chunk=64)
    assert list(table.columns) == list(serial.columns)
    np.testing.assert_array_equal(table.to_numpy(), serial.to_numpy())


@pytest.mark.parametrize("chunk", [1, 37, 1000])
def test_table_identical_on_scheduler(run_path, serial, scheduler, chunk):
    table = measure_table_dask(run_path, scheduler=scheduler, chunk=chunk)
    np.testing.assert_array_equal(table.to_numpy(), serial.to_numpy())


def test_regime():
    v = 2e-3
    quiet = np.zeros(100)
    assert regime(quiet, np.array([]), v) == "creep/stick"
    assert regime(quiet, np.full(3, 11 * v), v) == "stick-slip"
    assert regime(quiet, np.array([11 * v, 11 * v, 5 * v]), v) == "creep/stick"
    assert regime(np.full(100, 3 * v), np.full(5, 20 * v), v) == "steady sliding"


def _write_sweep(tmp_path, body):
    base = tmp_path / "tiny.toml"
    base.write_text("".join(f"{k} = {v!r}\n" for k, v in TINY.items()))
    path = tmp_path / "sweep.toml"
    path.write_text('base = "tiny.toml"\n' + body)
    return path


GRID = "[set]\nsamples = 120\n[grid]\npressure = [0.015, 0.02]\nv_s = [0.0015]\n"


def test_sweep_runs_resumes_and_skips(tmp_path, scheduler):
    path = _write_sweep(tmp_path, GRID)
    out = tmp_path / "out"
    summary = sweep(path, out, scheduler=scheduler)
    assert list(summary["pressure"]) == [0.015, 0.02] and set(summary["status"]) == {"ran"}
    for row in summary.itertuples(index=False):  # each row: its own run, summarised
        _check_summary_row(out / row.run, row._asdict())
        assert not (out / f"{row.run}.rows.npz").exists()  # no forecast rows measured
    pd.testing.assert_frame_equal(pd.read_csv(out / "sweep-summary.csv"), summary,
                                  check_dtype=False)  # fmt: skip
    expected = {(k, 0): regime for k, regime in enumerate(summary["regime"])}
    assert regime_cells(out / "sweep-regimes.png") == expected
    again = sweep(path, out, scheduler=scheduler)
    assert set(again["status"]) == {"skipped"}

    # an interrupted point is resumed and ends as the uninterrupted run
    out2 = tmp_path / "out2"
    out2.mkdir()
    killed = out2 / summary["run"][0]
    _interrupt(Config(**TINY).replace(samples=120, pressure=0.015), killed)
    assert checkpoint_path(killed).exists()
    resumed = sweep(path, out2, scheduler=scheduler)
    assert list(resumed["status"]) == ["resumed", "ran"]
    with open_run(killed) as a, open_run(out / summary["run"][0]) as b:
        np.testing.assert_array_equal(a.wall["vx"], b.wall["vx"])


def _check_summary_row(path, row):
    """The row of a sweep point against its run file: the point's config, and slips,
    their mean interval and force drop, the moving fraction and the regime of its wall
    series (default slip detection)."""
    params = SlipDetection()
    with open_run(path) as run:
        assert run.config["pressure"] == row["pressure"] and run.config["v_s"] == row["v_s"]
        w = run.wall
        vx = np.asarray(w["vx"])
        events = detect_slips(w["time"], vx, x=w["x"], y=w["y"],
                              spring_force=w["spring_force"], params=params)  # fmt: skip
    table = events.table
    assert row["slips"] == len(events)
    np.testing.assert_array_equal([row["mean_interval"], row["mean_force_drop"]],
                                  [table["interval"].mean(), table["force_drop"].mean()])
    assert row["moving_fraction"] == np.mean(vx > params.v_rough)
    assert row["regime"] == regime(vx, table["peak_vx"].to_numpy(float), params.v_rough)


class _Stop(Exception):
    pass


def _interrupt(cfg, path):
    def stop(frame, seen=[]):  # noqa: B006 (counts calls)
        seen.append(frame.step)
        if len(seen) == 70:
            raise _Stop

    with pytest.raises(_Stop):
        simulate(cfg, path, progress=False, observers=(stop,))


@pytest.mark.parametrize(
    "body, words",
    [
        ("bogus = 1\n" + GRID, "unknown key 'bogus'"),
        ("[grid]\npressure = 0.01\n", "[grid] 'pressure' must be a non-empty list"),
        ("[grid]\npresure = [0.01]\n", "unknown key 'presure'"),
        ("[grid]\npressure = [-1.0]\n", "'pressure'"),
        ("[set]\npressure = 0.01\n[grid]\npressure = [0.02]\n", "'pressure' is both"),
        ("[set]\nbogus = 1\n[grid]\nseed = [1]\n", "unknown key 'bogus'"),
        ("", "[grid] is empty"),
        ("[grid]\nseed = [1]\n[detection]\nv_rough = -1.0\n", "v_rough"),
    ],
)
def test_sweep_file_errors(tmp_path, body, words):
    with pytest.raises(StickslipError) as err:
        load_sweep(_write_sweep(tmp_path, body))
    message = str(err.value)
    assert words in message and "sweep.toml" in message and "\n" not in message, message


def test_sweep_points_and_base_errors(tmp_path):
    path = _write_sweep(tmp_path, "[grid]\nseed = [1, 2, 3]\n")
    points, configs, _, name = load_sweep(path)
    assert [c.seed for c in configs] == [1, 2, 3] and name == "sweep"
    assert configs[0].n_particles == 60 and points[2] == {"seed": 3}
    path.write_text("[grid]\nseed = [1]\n")
    with pytest.raises(StickslipError, match="'base'"):
        load_sweep(path)


def test_regime_map_figure(tmp_path):
    summary = pd.DataFrame({"pressure": [0.01, 0.01, 0.02, 0.02], "v_s": [1e-3, 2e-3] * 2,
                            "slips": [0, 4, 5, 1],
                            "regime": ["creep/stick", "stick-slip", "steady sliding",
                                       "stick-slip"]})  # fmt: skip
    out = plot_regime_map(summary, ["pressure", "v_s"], tmp_path / "map.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # pressure across, v_s up (not symmetric: swapped axes would show): each point's cell
    # in its regime's colour
    assert regime_cells(out) == {(0, 0): "creep/stick", (0, 1): "stick-slip",
                                 (1, 0): "steady sliding", (1, 1): "stick-slip"}  # fmt: skip


REGIME_RGB = {"stick-slip": (214, 39, 40), "steady sliding": (31, 119, 180),
              "creep/stick": (191, 191, 191)}  # tab:red, tab:blue, grey 0.75  # fmt: skip


def regime_cells(png) -> dict[tuple[int, int], str]:
    """{(column, row from the bottom): regime} of the cells drawn in a regime map: the
    large areas of one regime colour (the legend's patches are far smaller)."""
    from matplotlib.image import imread
    from scipy import ndimage

    rgb = np.round(imread(png)[..., :3] * 255).astype(int)
    found = []
    for name, colour in REGIME_RGB.items():
        mask = np.all(rgb == colour, axis=-1)
        labels, n = ndimage.label(mask)
        for k in range(1, n + 1):
            size = int(np.count_nonzero(labels == k))
            found.append((size, name, ndimage.center_of_mass(mask, labels, k)))
    biggest = max(size for size, _, _ in found)
    cells = [(name, centre) for size, name, centre in found if size > biggest / 4]
    col = _ranks([c[1] for _, c in cells])
    row = _ranks([-c[0] for _, c in cells])  # image rows run down
    return {(col[k], row[k]): name for k, (name, _) in enumerate(cells)}


def _ranks(values, gap: float = 5.0) -> list[int]:
    """0, 1, ... for values in increasing order, equal within `gap` (pixels)."""
    order = np.argsort(values)
    ranks, rank = [0] * len(values), 0
    for prev, k in zip(order[:-1], order[1:], strict=True):
        rank += values[k] - values[prev] > gap
        ranks[k] = rank
    return ranks


def _square_or_fail(x):
    if x == 2:
        raise ValueError("two is refused")
    return x * x


def test_gather_tasks_keeps_order_and_returns_errors(scheduler):
    ended, polled = [], []

    def poll(finished):
        polled.append(finished)
        return 10 * len(finished), f"{len(finished)} done"

    with dask_client(scheduler=scheduler) as client:
        futures = [client.submit(_square_or_fail, x, pure=False) for x in range(4)]
        out = gather_tasks(futures, progress=True, total=40, poll=poll, interval=0.1,
                           on_done=lambda k, r, e: ended.append((k, e)), errors="return")
        assert [out[k] for k in (0, 1, 3)] == [0, 1, 9]
        assert isinstance(out[2], ValueError) and "two is refused" in str(out[2])
        assert sorted(k for k, _ in ended) == [0, 1, 2, 3]
        assert [k for k, e in ended if e is not None] == [2]
        assert polled[-1] == frozenset(range(4))
        with pytest.raises(ValueError, match="two is refused"):
            gather_tasks([client.submit(_square_or_fail, 2, pure=False)])


def test_unreachable_scheduler_is_one_line():
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        with pytest.raises(StickslipError) as err, dask_client(scheduler="tcp://127.0.0.1:9"):
            pass
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in str(err.value)
    assert "\n" not in str(err.value)


LEFT_RUNNING = """
import time
from stickslip.orchestrate.dask import dask_client

def bar_then_sleep(seconds):
    from tqdm import tqdm

    with tqdm(disable=True):  # as a task with progress off makes its bars
        pass
    time.sleep(seconds)

if __name__ == "__main__":
    with dask_client(2) as client:
        client.gather([client.submit(bar_then_sleep, 0, pure=False) for _ in range(2)])
        running = [client.submit(bar_then_sleep, 60, pure=False) for _ in range(2)]
        time.sleep(1)
    print("closed")
"""


def test_workers_killed_at_close_leave_no_semaphore_behind(tmp_path):
    """A worker that has not stopped when the cluster closes (a task still running) is
    killed by its nanny; the bars it made must not leave a semaphore to the resource
    tracker, which would end the command with a "leaked semaphore" warning."""
    script = tmp_path / "left_running.py"
    script.write_text(LEFT_RUNNING)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0 and proc.stdout == "closed\n", proc.stderr
    assert "leaked semaphore" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.slow
def test_an_ensemble_ends_without_warnings_from_the_libraries_under_it(tmp_path):
    """`stickslip run demo --realizations 2 --workers 2` (the tiny slippy cell of
    tests/test_ensemble.py), as a user starts it: no traceback, no "leaked semaphore"."""
    from test_ensemble import SETS

    cmd = [sys.executable, "-m", "stickslip.cli", "run", "demo", "--realizations", "2",
           "--workers", "2", "-o", str(tmp_path / "ensemble"), *SETS]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "realizations: 2 (0 failed)" in proc.stdout
    assert "leaked semaphore" not in proc.stderr, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
