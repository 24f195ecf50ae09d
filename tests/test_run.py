"""The run protocol: phases, checkpoints, bitwise resume after kill -9, bad input."""

import json
import re
import subprocess
import sys
import textwrap
import tomllib
import warnings

import h5py
import numpy as np
import pandas as pd
import pytest

from stickslip.cli import main
from stickslip.dem.system import System
from stickslip.forecast.measuring import strided_measures
from stickslip.measures.strided import rows_path
from stickslip.model.config import Config, apply_overrides, from_dict, load_preset
from stickslip.model.errors import InstabilityError, StickslipError, StickslipWarning
from stickslip.simulate.run import checkpoint_path, simulate
from stickslip.store import RunFileError, open_run
from stickslip.store.checkpoint import load_checkpoint

TINY = dict(
    n_particles=60,
    box_width=8.0,
    top_wall_particles=7,
    relax_ratio=1e-2,
    relax_max_steps=20000,
    prepare_steps=300,
    discard_steps=100,
    samples=120,
    checkpoint_every=20,
    threads=1,
)


def tiny(**changes):
    return Config(**(TINY | changes))


def test_restore_continues_bit_for_bit():
    cfg = tiny()
    a = System.from_config(cfg)
    a.advance(700)
    b = System.from_config(cfg)
    b.restore(a.state())
    fa, fb = a.frame(), b.frame()
    np.testing.assert_array_equal(fa.positions, fb.positions)
    np.testing.assert_array_equal(fa.contacts.fn, fb.contacts.fn)
    a.advance(500)
    b.advance(500)
    np.testing.assert_array_equal(a.g, b.g)
    np.testing.assert_array_equal(a.hist, b.hist)


def test_protocol_records_phases_and_samples(tmp_path):
    path = simulate(tiny(), tmp_path / "run.h5", progress=False)
    with open_run(path) as run:
        names = [p["name"] for p in run.phases]
        assert names == ["relax", "prepare", "discard", "production"]
        prod = run.phases[-1]
        assert prod["last_step"] - prod["first_step"] == 120 * 10
        assert run.n_samples == run.n_frames == 120
        assert np.all(np.diff(run.wall["step"]) == 10)
        assert run.wall["step"][-1] == prod["last_step"]
        spring = run.wall["spring_force"]
        np.testing.assert_allclose(
            spring, 0.012337005501361697 * (run.wall["anchor"] - run.wall["x"]), rtol=1e-12
        )
    assert not checkpoint_path(path).exists()
    from stickslip.dem import engine_fingerprint
    from stickslip.info import describe

    summary = describe(path)
    assert f"engine     stickslip.dem build {engine_fingerprint()}" in summary
    assert "samples    120 (every 10 steps)" in summary


def all_datasets(path):
    out = {}
    with h5py.File(path, "r") as h5:

        def grab(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith("parameters"):
                out[name] = obj[()]

        h5.visititems(grab)
    return out


KILLER = """
import json
import os, sys
from stickslip.model.config import Config, apply_overrides, from_dict, load_preset
from stickslip.dem.system import System
from stickslip.simulate.run import simulate
cfg = Config(**{cfg!r})
calls = []
def die(*args):
    calls.append(args)
    if len(calls) == {kill_at}:
        os._exit(9)  # like kill -9: no cleanup, no flush
if {compiled!r}:  # die in the compiled production, right after a call's samples
    from stickslip.store import RunWriter
    # blocks of 3 samples: some reach the file after the last checkpoint
    RunWriter.__init__.__kwdefaults__.update(block_frames=2, block_samples=3)
    record = System.record
    def record_then_die(self, *args):
        full = record(self, *args)
        die()
        return full
    System.record = record_then_die
    simulate(cfg, sys.argv[1], progress=False, measure_aside={aside!r})
else:  # die in the per-sample production that observers get
    simulate(cfg, sys.argv[1], progress=False, observers=(die,))
"""


@pytest.mark.parametrize("kill_at,compiled,every,aside,snapshots", [
    (5, False, 20, False, 0), (57, False, 20, False, 0), (20, True, 20, False, 0),
    (20, True, 21, False, 8), (20, True, 21, True, 0)])  # fmt: skip
def test_resume_after_kill_equals_uninterrupted_run(tmp_path, kill_at, compiled, every, aside,
                                                    snapshots):  # fmt: skip
    # checkpoint_every 21: a checkpoint falls between the two frames of a measure row
    cfg = tiny(checkpoint_every=every, snapshot_every=snapshots)
    whole = simulate(cfg, tmp_path / "whole.h5", progress=False)
    killed = tmp_path / "killed.h5"
    changed = TINY | {"checkpoint_every": every, "snapshot_every": snapshots}
    script = textwrap.dedent(KILLER.format(cfg=changed, kill_at=kill_at, compiled=compiled,
                                           aside=aside))  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", script, str(killed)], capture_output=True)
    assert proc.returncode == 9, proc.stderr.decode()
    assert checkpoint_path(killed).exists()
    if compiled:  # resume must cut off what was written after the checkpoint
        _, meta = load_checkpoint(checkpoint_path(killed))
        with open_run(killed) as run:
            assert run.n_samples > meta["progress"]["samples"] > 0
        if every == 21:  # resumed from the first frame of the measure row of sample 20
            assert meta["progress"]["samples"] == 21
    simulate(cfg, killed, resume=True, progress=False, measure_aside=aside)
    a, b = all_datasets(whole), all_datasets(killed)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    rows_whole, rows_killed = strided_measures(whole, 10), strided_measures(killed, 10)
    assert len(rows_whole) == 12  # samples 0, 10, ..., 110, measured during production
    pd.testing.assert_frame_equal(rows_whole, rows_killed, check_exact=True)


def test_rows_measured_in_production_equal_replayed_rows(tmp_path):
    cfg = tiny(samples=95, checkpoint_every=31, frame_every=7)  # unstored frames: replayed
    path = simulate(cfg, tmp_path / "run.h5", progress=False, measure_every=3)
    made = strided_measures(path, 3)
    assert made["sample"].tolist() == list(range(0, 94, 3))
    assert strided_measures(path, 2)["sample"].tolist() == list(range(0, 94, 2))  # replayed
    rows_path(path).rename(tmp_path / "kept.npz")
    replayed = strided_measures(path, 3)
    pd.testing.assert_frame_equal(made, replayed, check_exact=True)
    aside = simulate(cfg, tmp_path / "aside.h5", progress=False, measure_every=3,
                     measure_aside=True)  # fmt: skip
    pd.testing.assert_frame_equal(made, strided_measures(aside, 3), check_exact=True)
    assert not made[["W2B0", "W2B1", "r_bc", "Z"]].isna().any().any()
    no_rows = simulate(cfg, tmp_path / "plain.h5", progress=False, measure_every=0)
    assert not rows_path(no_rows).exists()
    a, b = all_datasets(path), all_datasets(no_rows)  # measuring changes nothing stored
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_rows_of_another_run_are_not_used(tmp_path):
    cfg = tiny(samples=40, frame_every=7)
    first = simulate(cfg, tmp_path / "a.h5", progress=False)
    other = simulate(cfg.replace(seed=2), tmp_path / "b.h5", progress=False)
    rows_path(other).replace(rows_path(first))  # a sidecar that does not belong to `first`
    replayed = strided_measures(first, 10)
    simulate(cfg, tmp_path / "c.h5", progress=False)
    pd.testing.assert_frame_equal(replayed, strided_measures(tmp_path / "c.h5", 10),
                                  check_exact=True)  # fmt: skip


def _sets(values: dict) -> list[str]:
    return [arg for key, value in values.items() for arg in ("--set", f"{key}={value!r}")]


def test_refuses_to_overwrite_and_force_replaces(tmp_path, capsys):
    path = tmp_path / "run.h5"
    path.write_bytes(b"precious")
    args = ["simulate", "demo", "-o", str(path), "-q", *_sets(TINY)]
    assert main(args) == 2
    assert "already exists" in capsys.readouterr().err
    assert path.read_bytes() == b"precious"
    checkpoint_path(path).write_bytes(b"stale")  # a checkpoint alone also stops a fresh run
    path.unlink()
    assert main(args) == 2
    assert "already exists" in capsys.readouterr().err and not path.exists()
    path.write_bytes(b"precious")
    assert main([*args, "--force"]) == 0
    assert f"wrote {path}" in capsys.readouterr().out
    assert not checkpoint_path(path).exists()
    with open_run(path) as run:  # a complete run of the config asked for
        assert run.n_samples == TINY["samples"]
        assert [p["name"] for p in run.phases] == ["relax", "prepare", "discard", "production"]
        stored = from_dict(tomllib.loads(run.config_toml))
    assert stored == apply_overrides(load_preset("demo"), _sets(TINY)[1::2])


def test_blowup_names_step_and_particle_and_keeps_checkpoint(tmp_path):
    cfg = tiny(max_overlap=1e-4)
    path = tmp_path / "run.h5"
    with pytest.raises(InstabilityError, match=r"step \d+: an overlap .* \(particle \d+\)") as err:
        simulate(cfg, path, progress=False)
    with open_run(path) as run:  # the file is still readable
        assert run.n_samples == 0
    # the last checkpoint before the blow-up is kept, for a look at the state or a resume
    blowup_step = int(re.search(r"step (\d+)", str(err.value)).group(1))
    assert checkpoint_path(path).exists()
    arrays, meta = load_checkpoint(checkpoint_path(path))
    assert 0 < int(arrays["step"][0]) < blowup_step
    every = cfg.checkpoint_every * cfg.sample_every
    assert int(arrays["step"][0]) % every == 0  # a regular checkpoint of the relaxation
    assert meta["progress"]["phase"] == 0 and meta["progress"]["phase_steps"] > 0
    assert from_dict(tomllib.loads(meta["config"])) == cfg


class _Stop(Exception):
    pass


def _interrupted(cfg, path, frames: int):
    """Simulate until the production's `frames`-th frame, then stop as if killed."""
    seen = []

    def stop(frame):
        seen.append(frame.step)
        if len(seen) == frames:
            raise _Stop

    with pytest.raises(_Stop):
        simulate(cfg, path, progress=False, observers=(stop,))


@pytest.mark.parametrize("change", [{"pressure": 0.025}, {"seed": 2}, {"frame_every": 2}])
def test_resume_under_another_config_is_refused_and_changes_nothing(tmp_path, capsys, change):
    cfg = tiny()
    path = tmp_path / "run.h5"
    _interrupted(cfg, path, 50)
    ckpt = checkpoint_path(path)
    files = [f for f in (path, ckpt, rows_path(path)) if f.exists()]
    assert files[:2] == [path, ckpt]

    def contents():
        return [f.read_bytes() for f in files]

    before = contents()
    with pytest.raises(StickslipError, match="different config") as err:
        simulate(cfg.replace(**change), path, resume=True, progress=False)
    assert str(ckpt) in str(err.value)
    assert contents() == before
    # the command line says so in one line
    config_file = tmp_path / "tiny.toml"
    config_file.write_text(cfg.replace(**change).to_toml())
    assert main(["simulate", str(config_file), "-o", str(path), "-q", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "different config" in err and err.count("\n") == 1
    assert contents() == before
    # with its own config the run goes on to its end
    simulate(cfg, path, resume=True, progress=False)
    with open_run(path) as run:
        assert run.n_samples == cfg.samples
    assert not ckpt.exists()


@pytest.mark.parametrize(
    "argv,message",
    [
        (["simulate", "nosuchpreset", "-o", "x.h5"], "unknown preset 'nosuchpreset'"),
        (["simulate", "missing.toml", "-o", "x.h5"], "missing.toml: no such config file"),
        (["simulate", "demo", "-o", "x.h5", "--set", "restitution=1.5"], "'restitution'"),
        (["simulate", "demo", "-o", "x.h5", "--set", "dt=0.5"], "'dt'"),
        (["simulate", "demo", "-o", "x.h5", "--set", "bogus=1"], "unknown key 'bogus'"),
        (["simulate", "demo", "-o", "/nonexistent/dir/x.h5"], "cannot create"),
        (["info", "missing.h5"], "missing.h5"),
    ],
)
def test_bad_input_gives_one_line_error(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_malformed_toml_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[cell\nn_particles = 3")
    assert main(["config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: not valid TOML" in err and err.count("\n") == 1


def test_replay_recomputes_stored_frames_bit_for_bit(tmp_path):
    from stickslip.simulate.replay import replay

    path = simulate(tiny(), tmp_path / "run.h5", progress=False)
    with open_run(path) as run:
        assert list(run.snapshot_samples) == [0, 20, 40, 60, 80, 100, 120]
        stored = [run.frame(k) for k in range(33, 47)]
    for old, new in zip(stored, replay(path, 33, 47), strict=True):
        # the run wrote its frames in compiled code (dem.record); replay builds Frames
        assert old.step == new.step and old.time == new.time
        np.testing.assert_array_equal(old.positions, new.positions)
        np.testing.assert_array_equal(old.velocities, new.velocities.astype(np.float32))
        np.testing.assert_array_equal(old.omega, new.omega.astype(np.float32))
        for column in ("i", "j", "fn", "ft", "is_wall"):
            np.testing.assert_array_equal(getattr(old.contacts, column),
                                          getattr(new.contacts, column))  # fmt: skip
        assert old.wall == new.wall


def test_snapshots_between_checkpoints_change_only_the_snapshots(tmp_path):
    from stickslip.simulate.replay import replay

    plain = simulate(tiny(frame_every=7), tmp_path / "plain.h5", progress=False)
    dense = simulate(tiny(frame_every=7, snapshot_every=8), tmp_path / "dense.h5",
                     progress=False)  # fmt: skip
    with open_run(dense) as run:  # multiples of 8, the checkpoints (of 20) and the end
        assert list(run.snapshot_samples) == sorted({*range(0, 120, 8), *range(0, 121, 20)})
    a, b = all_datasets(plain), all_datasets(dense)
    assert a.keys() == b.keys()
    for name in a:
        if not name.startswith("snapshots/"):
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for old, new in zip(replay(plain, 50, 60), replay(dense, 50, 60), strict=True):
        np.testing.assert_array_equal(old.positions, new.positions)  # from 48, not from 40
        np.testing.assert_array_equal(old.contacts.ft, new.contacts.ft)


def test_window_measures_by_replay_equal_measures_of_stored_frames(tmp_path):
    from stickslip.analysis.runs import measure_windows
    from stickslip.measures.pipeline import measure_table

    path = simulate(tiny(), tmp_path / "run.h5", progress=False)
    with open_run(path) as run:
        full = measure_table(run.cell, run.frames())
    table = measure_windows(path, onsets=[30, 90], window=10)
    rows = list(range(20, 31)) + list(range(80, 91))
    measured = table.dropna(subset=["Z"]).index.tolist()
    assert measured == rows
    # velocities are stored as float32, everything else at full precision
    np.testing.assert_allclose(table.loc[rows].to_numpy(), full.loc[rows].to_numpy(),
                               rtol=1e-6, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(table.loc[rows, "W2B0"], full.loc[rows, "W2B0"])
    assert table["wall_vx"].notna().all()
    # the later window measured in a second process: the same table, bit for bit
    aside = measure_windows(path, onsets=[30, 90], window=10, aside=True)
    pd.testing.assert_frame_equal(aside, table, check_exact=True)


def test_a_call_aside_reports_its_progress_and_result(tmp_path):
    from stickslip.analysis.runs import measure_spans
    from stickslip.simulate.aside import Aside

    path = simulate(tiny(), tmp_path / "run.h5", progress=False)
    spans = [(20, 31), (80, 91)]
    reported = []
    helper = Aside(on_progress=reported.append)
    try:
        helper.submit("stickslip.analysis.runs:measure_spans", str(path), spans, True,
                      progress=True)  # fmt: skip
        parts = helper.result()
    finally:
        helper.stop()
    assert sum(reported) == 22  # every frame, in one or more messages
    here = measure_spans(path, spans)
    assert [a for a, _ in parts] == [20, 80]
    for (_, got), (_, want) in zip(parts, here, strict=True):
        np.testing.assert_array_equal(got, want)


def test_replay_that_differs_from_the_run_fails_loudly(tmp_path):
    from stickslip.model.errors import StickslipError
    from stickslip.simulate.replay import Replayer

    path = simulate(tiny(), tmp_path / "run.h5", progress=False)
    replayer = Replayer(path)
    replayer.wall_x[25] += 1e-12  # as if another engine build had made the run
    with pytest.raises(StickslipError, match="differs from the stored run at sample 25"):
        list(replayer.frames(22, 30))
    with open_run(path) as run:
        from stickslip.dem import engine_fingerprint

        assert run.versions["engine"] == engine_fingerprint()


# the tiny frictionless bed still rattles above relax_ratio at relax_max_steps
@pytest.mark.filterwarnings(
    "ignore:.*the relaxation stopped:stickslip.model.errors.StickslipWarning")
def test_frictionless_preparation_settles_without_friction_then_shears_with_it(tmp_path):
    """preparation = "frictionless": no tangential force while the bed relaxes, the
    configured friction once the spring pulls; the bed settles denser (a lower wall)."""
    cfg = tiny(preparation="frictionless")
    s = System.from_config(cfg)
    s.set_friction(False)
    s.advance(400)
    settling = s.frame().contacts
    assert len(settling) > 0 and np.all(settling.ft == 0.0)
    s.set_friction(True)
    s.advance(200)
    assert np.any(s.frame().contacts.ft != 0.0)
    heights = {}
    for kind in ("standard", "frictionless"):
        path = simulate(cfg.replace(preparation=kind), tmp_path / f"{kind}.h5", progress=False)
        with open_run(path) as run:
            heights[kind] = float(run.wall["y"][0])
            assert any(np.any(f.contacts.ft != 0.0) for f in run.frames())
    assert heights["frictionless"] < heights["standard"]


def test_a_run_killed_while_its_file_was_created_starts_again_on_resume(tmp_path):
    """kill -9 inside the file's creation leaves a few bytes and no checkpoint: resume
    starts the run afresh (nothing in it could be read, so nothing is lost) and gives the
    uninterrupted run; resuming the finished run is then refused."""
    cfg = tiny()
    whole = simulate(cfg, tmp_path / "whole.h5", progress=False)
    cut = tmp_path / "cut.h5"
    cut.write_bytes(whole.read_bytes()[:48])  # inside the HDF5 superblock
    assert simulate(cfg, cut, resume=True, progress=False) == cut
    assert all_datasets(cut).keys() == all_datasets(whole).keys()
    for name, data in all_datasets(whole).items():
        np.testing.assert_array_equal(all_datasets(cut)[name], data)
    with pytest.raises(RunFileError, match="already complete"):
        simulate(cfg, cut, resume=True, progress=False)


def test_sidecars_from_before_a_config_key_was_added_stay_valid(tmp_path):
    """A run's rows sidecar written before `preparation`, `relax_wall_speed`,
    `pressure_reading`, `top_wall` and `wall_coupling` existed (its identity lacks the
    keys) is used by a run of preparation = "standard" without the wall's drag, with the
    pressure per unit length and a rigid wall, not by one of "frictionless", with the
    drag, another reading or a flexible wall."""
    from stickslip.measures.strided import identity
    from stickslip.model.config import ADDED_KEYS, RUN_OPTIONS

    assert set(ADDED_KEYS) == {"preparation", "relax_wall_speed", "pressure_reading",
                               "top_wall", "wall_coupling"}  # fmt: skip
    cfg = tiny().to_dict()  # older sidecars lack the run options too (snapshot_every)
    kept = {k: v for k, v in cfg.items() if k not in ("samples", *RUN_OPTIONS, *ADDED_KEYS)}
    older = json.dumps(kept, sort_keys=True)
    assert identity(cfg | {"preparation": "standard"}) == older
    assert identity(cfg | {"preparation": "frictionless"}) != older
    assert identity(cfg | {"relax_wall_speed": 0.05}) != older
    assert identity(cfg | {"pressure_reading": "total"}) != older
    assert identity(cfg | {"top_wall": "flexible", "wall_coupling": 0.1}) != older


def test_sidecars_from_before_the_skin_became_a_run_option_stay_valid(tmp_path):
    """A rows sidecar whose identity still holds the skin (written when it was part of a
    run's identity) serves the same run at any skin, and not another run."""
    from stickslip.measures.strided import COLUMNS, expected_samples, identity, recorded_rows

    cfg = tiny().to_dict()
    older = json.loads(identity(cfg)) | {"skin": 0.1}  # how such a sidecar spelled it
    samples = expected_samples(10, 100)
    run = tmp_path / "run.h5"
    np.savez(run.with_name("run.h5.rows.npz"), sample=samples,
             values=np.zeros((len(samples), len(COLUMNS))), columns=np.array(COLUMNS),
             identity=np.array(json.dumps(older, sort_keys=True)), stride=np.array(10))  # fmt: skip
    assert recorded_rows(run, 10, cfg | {"skin": 0.05}, 100) is not None
    assert recorded_rows(run, 10, cfg | {"skin": 0.1}, 100) is not None
    assert recorded_rows(run, 10, cfg | {"dt": cfg["dt"] / 2}, 100) is None


def test_a_relaxation_cut_at_its_step_limit_is_a_one_line_warning(tmp_path, capsys):
    with pytest.warns(StickslipWarning, match=r"relax_max_steps = 300 with E_k/E_p = .*"
                      r"above relax_ratio = 1e-12"):  # fmt: skip
        simulate(tiny(relax_ratio=1e-12, relax_max_steps=300), tmp_path / "a.h5", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", StickslipWarning)  # one that meets its ratio: nothing
        simulate(tiny(), tmp_path / "b.h5", progress=False)
    args = ["simulate", "demo", "-o", str(tmp_path / "c.h5"), "-q",
            *_sets(TINY | {"relax_ratio": 1e-12, "relax_max_steps": 300})]  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"stickslip: warning: {tmp_path / 'c.h5'}: the ")


def test_wall_drag_relaxes_a_high_pressure_bed_and_is_off_once_the_spring_pulls(tmp_path):
    """At five times the paper's pressure the fresh bed is slammed into the bottom wall
    without the drag (the run stops, naming the overlap); with relax_wall_speed it
    relaxes, and the drag acts while relaxing only; a run killed while relaxing resumes
    as if never killed (the protocol sets the drag again: it is not part of the state)."""
    from stickslip.simulate.run import Simulation

    cfg = tiny(pressure=0.1, relax_max_steps=40000)
    with pytest.raises(InstabilityError, match="max_overlap"):
        simulate(cfg, tmp_path / "slammed.h5", progress=False)
    sim = Simulation(cfg.replace(relax_wall_speed=0.05), tmp_path / "run.h5", progress=False)
    sim.start()
    drag = []
    relax = sim._relax
    sim._phases["relax"] = lambda: (relax(), drag.append(sim.system.wall_drag))
    path = sim.run()
    assert drag == [pytest.approx(0.1 * 8.0 / 0.05)] and sim.system.wall_drag == 0.0
    with open_run(path) as run:
        relaxed = run.phases[0]
        assert 0 < relaxed["last_step"] - relaxed["first_step"] < 40000  # settled, not cut
    dragged = cfg.replace(relax_wall_speed=0.05, checkpoint_every=5)
    assert 5 * 10 < relaxed["last_step"] - relaxed["first_step"]  # checkpoints while relaxing
    killed = tmp_path / "killed.h5"
    changed = TINY | {"pressure": 0.1, "relax_max_steps": 40000, "relax_wall_speed": 0.05,
                      "checkpoint_every": 5}  # fmt: skip
    script = RELAX_KILLER.format(cfg=changed)
    proc = subprocess.run([sys.executable, "-c", script, str(killed)], capture_output=True)
    assert proc.returncode == 9, proc.stderr.decode()
    _, meta = load_checkpoint(checkpoint_path(killed))
    assert meta["progress"]["phase"] == 0  # killed while relaxing
    simulate(dragged, killed, resume=True, progress=False)
    whole = simulate(dragged, tmp_path / "whole.h5", progress=False)
    a, b = all_datasets(whole), all_datasets(killed)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


RELAX_KILLER = """
import os, sys
from stickslip.model.config import Config
from stickslip.dem.system import System
from stickslip.simulate.run import simulate
cfg = Config(**{cfg!r})
advance, calls = System.advance, []
def advance_then_die(self, n):
    advance(self, n)
    calls.append(n)
    if len(calls) == 40:  # 4000 steps into the relaxation, past checkpoints
        os._exit(9)
System.advance = advance_then_die
simulate(cfg, sys.argv[1], progress=False)
"""


# ----------------------------------------------------------------------------- progress


def test_bars_start_after_the_kernels_compile_and_change_nothing(tmp_path, capsys):
    """With bars, the kernels compile first, under a bar of their own, and no phase's bar
    opens with a rate or a remaining time; the run is bit for bit the run without bars."""
    shown = simulate(tiny(), tmp_path / "shown.h5", progress=True)
    lines = [line.strip() for line in re.split(r"[\r\n]", capsys.readouterr().err)]
    plain = simulate(tiny(), tmp_path / "plain.h5", progress=False)
    assert capsys.readouterr().err == ""
    lines = [line for line in lines if line]
    relax = next(k for k, line in enumerate(lines) if line.startswith("relax"))
    assert lines[0].startswith("compiling kernels (0/3)")  # engine, recorder, measures
    assert lines[relax - 1].startswith("compiling kernels (3/3)")
    assert lines[relax - 1].endswith(", done]")
    for phase in ("relax", "prepare", "discard", "production"):
        first = next(line for line in lines if line.startswith(phase))
        assert "/s" not in first and "<" not in first, first
    a, b = all_datasets(shown), all_datasets(plain)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_phase_bar_times_only_the_steps_after_its_first_chunk():
    """The first chunk (compiling, say) is counted, not timed: the rate is that of the
    chunks after it, and shows only once measured."""
    import io
    import time

    from stickslip.simulate.run import PhaseBar

    out = io.StringIO()
    with PhaseBar(total=10_000, desc="production", unit="step", file=out, mininterval=0,
                  smoothing=0.1) as bar:  # fmt: skip
        start = time.perf_counter()
        time.sleep(1.0)  # the first chunk compiles
        bar.update(100)
        untimed = out.getvalue().split("\r")[-1]
        timed_from = time.perf_counter()
        time.sleep(0.05)
        bar.update(1000)
        timed_to = time.perf_counter()
        rate = bar.format_dict["rate"]
    assert untimed.startswith("production:   1%") and "/s" not in untimed
    assert "<" not in untimed and "?" not in untimed
    assert "step/s" in out.getvalue().split("\r")[-1]  # from the second chunk on
    assert rate == pytest.approx(1000 / (timed_to - timed_from), rel=0.5)
    assert rate > 3 * 1100 / (timed_to - start)  # the rate had it timed the first chunk


NOTHING_LEFT_TO_COMPILE = """
import sys
from numba.core.dispatcher import Dispatcher
from stickslip.model.config import Config
from stickslip.simulate.run import compile_kernels, simulate

def compiled():
    return {{f"{{name}}.{{attr}}": len(obj.overloads) for name, module in list(sys.modules.items())
             if name.startswith("stickslip") for attr, obj in vars(module).items()
             if isinstance(obj, Dispatcher)}}

cfg = Config(**{cfg!r})
compile_kernels(cfg, measures=True, progress=False)
before = compiled()
simulate(cfg, sys.argv[1], progress=False)
print({{k: n for k, n in compiled().items() if n != before.get(k, 0)}})
"""


def test_compile_kernels_leaves_the_run_nothing_to_compile(tmp_path):
    """In a fresh process, after compile_kernels on its small cell, a run of the config
    compiles (or loads) no kernel: its bars time compiled steps only."""
    script = NOTHING_LEFT_TO_COMPILE.format(cfg=TINY | {"frame_every": 3})
    proc = subprocess.run([sys.executable, "-c", script, str(tmp_path / "run.h5")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "{}"
