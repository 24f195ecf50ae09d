"""stickslip calibrate: spec, objective, study on Dask, resume, failures, determinism."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("distributed", reason='needs Dask: pip install "stickslip[dask]"')
optuna = pytest.importorskip("optuna")

from stickslip.analysis.slips import SlipDetection, detect_slips, sticking_fraction  # noqa: E402
from stickslip.analysis.steady import drift, steady_wall  # noqa: E402
from stickslip.calibrate import (  # noqa: E402
    D_MAX,
    STATISTICS,
    SpecError,
    Target,
    distance,
    example_text,
    load_spec,
    objective,
    run_record,
    run_study,
    statistics,
    trial_config,
)
from stickslip.calibrate.plots import importance  # noqa: E402
from stickslip.calibrate.study import (  # noqa: E402
    _complete,
    _next_done,
    _submit,
    _suggest,
    _tell,
    run_path,
    trial_seeded_sampler,
    trials_table,
)
from stickslip.cli import main  # noqa: E402
from stickslip.model import config  # noqa: E402
from stickslip.orchestrate.dask import dask_client  # noqa: E402
from stickslip.store import open_run  # noqa: E402

TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, checkpoint_every=50)  # fmt: skip
PROTOCOL = "[protocol]\nshear = 6.0\ncount = 40.0\nseeds = [1]\n"  # 300 steps, 200 samples
PARAMS = '[params.k_s]\nkind = "log-float"\nscale = [0.5, 4.0]\n'
TARGETS = ("[targets]\nrate = { value = 77.0, scale = 2.0 }\n"
           "y_jump_fraction = { value = 1.0, scale = 0.25 }\n")  # fmt: skip
SEARCH = "[search]\ntrials = 6\nseed = 3\nstartup = 2\n"


def _write_spec(tmp_path, body=None, *, base_extra=None, name="spec.toml"):
    base = tmp_path / "tiny.toml"
    base.write_text("".join(f"{k} = {v!r}\n" for k, v in (TINY | (base_extra or {})).items()))
    path = tmp_path / name
    default = PROTOCOL + SEARCH + PARAMS + '[params.pressure]\nbounds = [0.015, 0.03]\n' + TARGETS
    path.write_text('base = "tiny.toml"\n' + (default if body is None else body))
    return path


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as client:
        yield client


@pytest.fixture(scope="module")
def reference(tmp_path_factory, client):
    """A study of 6 tiny trials on 2 workers, uninterrupted."""
    tmp = tmp_path_factory.mktemp("reference")
    spec = load_spec(_write_spec(tmp))
    table = run_study(spec, tmp / "study", client=client)
    return spec, tmp / "study", table


# ----------------------------------------------------------------------------- the spec


def test_example_spec_loads(tmp_path, capsys):
    assert main(["calibrate", "--example"]) == 0
    text = capsys.readouterr().out
    assert text == example_text()
    path = tmp_path / "example.toml"
    path.write_text(text)
    spec = load_spec(path)
    assert [p.name for p in spec.params] == ["k_s", "top_wall_mass"]
    assert {t.name for t in spec.targets} == set(STATISTICS)
    assert spec.trials == 4 and spec.base.n_particles == config.load("demo").n_particles


def test_trial_config_maps_protocol_and_scales(tmp_path):
    body = (PROTOCOL.replace("[1]", "[4, 5]") + SEARCH + PARAMS
            + '[params.top_wall_mass]\nkind = "log-float"\nscale = [0.1, 10.0]\n'
            + '[params.wall_rotation]\nchoices = ["locked", "free"]\n' + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    base = config.from_dict(TINY)
    cfg = trial_config(spec, {"k_s": 2.0, "top_wall_mass": 0.5, "wall_rotation": "free"}, 5)
    assert cfg.k_s == 2.0 * base.k_s and cfg.top_wall_mass == 0.5 * 7  # 7 wall disks of mass 1
    assert cfg.wall_rotation == "free" and cfg.seed == 5 and cfg.threads == 1
    assert cfg.prepare_steps == round(6.0 / cfg.dt) and cfg.discard_steps == 0
    assert cfg.samples == 200 and cfg.frame_every == 200 and spec.seeds == (4, 5)


def test_stable_dt_lowers_dt_where_the_damping_needs_it(tmp_path):
    """dt = "stable": trials of strong damping run at the largest stable dt (e = 0.1:
    Gear is stable up to 0.00853, docs/physics.md), the others at the base dt."""
    body = (PROTOCOL.replace("seeds", 'dt = "stable"\nseeds') + SEARCH
            + "[params.restitution]\nbounds = [0.1, 0.9]\n" + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    strong, weak = (trial_config(spec, {"restitution": e}, 1) for e in (0.1, 0.8))
    assert strong.dt == pytest.approx(0.00853, rel=1e-3) and weak.dt == 0.02
    assert strong.prepare_steps == round(6.0 / strong.dt)
    # at the base dt, the spec's lower bound is refused when the spec is read
    with pytest.raises(SpecError, match=r"\[params.restitution\]: 'dt' = 0.02 is too large"):
        load_spec(_write_spec(tmp_path, body.replace('dt = "stable"\n', "")))
    with pytest.raises(SpecError, match="'dt' must be"):
        load_spec(_write_spec(tmp_path, body.replace('"stable"', '"fast"')))


def test_scale_of_an_integer_key_is_rounded(tmp_path):
    body = PROTOCOL + SEARCH + "[params.n_particles]\nscale = [0.9, 1.2]\n" + TARGETS
    spec = load_spec(_write_spec(tmp_path, body))
    assert trial_config(spec, {"n_particles": 1.11}, 1).n_particles == round(1.11 * 60)


def test_top_wall_spacing_is_derived(tmp_path):
    body = (PROTOCOL + SEARCH + "[set]\ntop_wall_spacing = 1.1\n"
            + "[params.box_width]\nbounds = [8.0, 10.0]\n" + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    cfg = trial_config(spec, {"box_width": 9.0}, 1)
    assert cfg.box_width == 9.0 and cfg.top_wall_particles == round(9.0 / 1.1)


def test_a_searched_spacing_lets_the_box_width_range_widely(tmp_path):
    """box_width and top_wall_spacing searched together: a narrow box's bound is checked
    with the middle spacing (the base's 7 wall disks would not fit in 4 d), and a trial
    sets the wall disks from its own width and spacing at once."""
    body = (PROTOCOL + SEARCH + "[params.box_width]\nbounds = [5.0, 12.0]\n"
            + "[params.top_wall_spacing]\nbounds = [1.0, 1.3]\n" + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body, base_extra={"n_particles": 90}))
    narrow = trial_config(spec, {"box_width": 5.0, "top_wall_spacing": 1.25}, 1)
    wide = trial_config(spec, {"box_width": 12.0, "top_wall_spacing": 1.0}, 1)
    assert (narrow.top_wall_particles, wide.top_wall_particles) == (4, 12)
    with pytest.raises(SpecError, match=r"\[params.box_width\]: 'top_wall_particles' = 7"):
        load_spec(_write_spec(tmp_path, body.replace("[params.top_wall_spacing]\nbounds = "
                                                     "[1.0, 1.3]\n", "")))  # fmt: skip


def test_invalid_combination_is_a_config_error(tmp_path):
    body = (PROTOCOL + SEARCH + "[params.box_width]\nbounds = [8.0, 10.0]\n"
            + '[params.top_wall_particles]\nkind = "int"\nbounds = [6, 7]\n' + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))  # each bound is valid with the other's base
    with pytest.raises(config.ConfigError, match="top_wall_particles"):
        trial_config(spec, {"box_width": 10.0, "top_wall_particles": 6}, 1)  # spacing 1.67


def _p(entry):
    return PROTOCOL + TARGETS + entry


@pytest.mark.parametrize(
    "body, words",
    [
        ("bogus = 1\n" + _p(PARAMS), "unknown key 'bogus'"),
        (_p("[params.bed_packing]\nchoices = ['standard', 'frictionless']\n"),
         "unknown parameter 'bed_packing'"),
        (_p("[params.mu]\nbounds = [0.5, 0.5]\n"), "[params.mu] bounds [0.5, 0.5] is empty"),
        (_p("[params.mu]\nbounds = [0.9, 0.5]\n"), "[params.mu] bounds [0.9, 0.5] is empty"),
        (_p("[params.mu]\nchoices = []\n"), "[params.mu] choices must be a non-empty list"),
        (_p("[params.mu]\nbounds = [0.5]\n"), "[params.mu] bounds must be [low, high]"),
        (_p("[params.mu]\nbounds = [0.5, 1.0]\nstep = 0.1\n"), "unknown key 'params.mu.step'"),
        (_p("[params.mu]\nkind = 'linear'\nbounds = [0.5, 1.0]\n"), "kind 'linear' unknown"),
        (_p("[params.mu]\nkind = 'log-float'\nbounds = [0.0, 1.0]\n"), "must be positive"),
        (_p("[params.mu]\nkind = 'int'\nbounds = [0, 1]\n"), "[params.mu] is a float key"),
        (_p("[params.top_wall_particles]\nbounds = [6.0, 7.0]\n"), "is a int key"),
        (_p("[params.top_wall_particles]\nkind = 'int'\nscale = [1, 2]\n"), "is a int key"),
        (_p("[params.integrator]\nbounds = [0.0, 1.0]\n"), "[params.integrator] is a str key"),
        (_p("[params.mu]\nchoices = [0.5]\nbounds = [0.5, 1.0]\n"), "'bounds' cannot go with"),
        (_p("[params.mu]\nbounds = [0.5, 1.0]\nscale = [1.0, 2.0]\n"), "exactly one of"),
        (_p("[params.restitution]\nbounds = [0.0, 0.5]\n"),
         "[params.restitution]: 'restitution' = 0.0 must lie in (0, 1)"),
        (_p("[params.samples]\nkind = 'int'\nbounds = [1, 9]\n"), "set by the trial protocol"),
        (_p("[set]\nmu = 0.5\n[params.mu]\nbounds = [0.5, 1.0]\n"), "'mu' is both in [set]"),
        (_p("[set]\nseed = 2\n" + PARAMS), "[set] 'seed' is set by the trial protocol"),
        (_p("[set]\nbogus = 2\n" + PARAMS), "unknown key 'bogus'"),
        (_p(""), "[params] is empty"),
        (PROTOCOL + PARAMS, "[targets] is empty"),
        (PROTOCOL + PARAMS + "[targets]\nslip_rate = { value = 1.0, scale = 2.0 }\n",
         "unknown statistic 'slip_rate'"),
        (PROTOCOL + PARAMS + "[targets]\nrate = { value = 1.0, scale = 1.0 }\n",
         "[targets] 'rate' scale must be a factor > 1"),
        (PROTOCOL + PARAMS + "[targets]\nrate = { value = 0.0, scale = 2.0 }\n",
         "[targets] 'rate' value must be > 0"),
        (PROTOCOL + PARAMS + "[targets]\nrate = { value = 1.0 }\n", "[targets] 'rate' must be"),
        (TARGETS + PARAMS, "[protocol] 'shear' is missing"),
        (PROTOCOL + "steps = 3\n" + TARGETS + PARAMS, "unknown key 'protocol.steps'"),
        (PROTOCOL.replace("[1]", "[]") + TARGETS + PARAMS, "'seeds' must be a non-empty list"),
        (_p(PARAMS + "[search]\nsampler = 'grid'\n"), "sampler 'grid' unknown"),
        (_p(PARAMS + "[search]\nsampler = 'cmaes'\n[params.wall_rotation]\n"
            "choices = ['locked', 'free']\n"), "'wall_rotation' is a list of choices"),
        (_p(PARAMS + "[search]\nsampler = 'cmaes'\n"), "'cmaes' needs at least two"),
        (_p(PARAMS + "[search]\nschedule = 'random'\n"), "schedule 'random' unknown"),
        (_p(PARAMS + "[search]\ntrials = 0\n"), "'trials' >= 1"),
        (_p(PARAMS + "[search]\nworkers = 2\n"), "unknown key 'search.workers'"),
        (_p(PARAMS + "[detection]\nv_rough = -1.0\n"), "v_rough"),
        (_p(PARAMS + "[detection]\nv_quick = 1.0\n"), "[detection]"),
    ],
)
def test_spec_errors(tmp_path, body, words):
    with pytest.raises(SpecError) as err:
        load_spec(_write_spec(tmp_path, body))
    message = str(err.value)
    assert words in message and "spec.toml" in message and "\n" not in message, message


def test_spec_errors_base_and_file(tmp_path):
    path = _write_spec(tmp_path, PROTOCOL + TARGETS + PARAMS)
    path.write_text(path.read_text().replace('base = "tiny.toml"\n', ""))
    with pytest.raises(SpecError, match="'base'"):
        load_spec(path)
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec(tmp_path / "missing.toml")
    zero = _write_spec(tmp_path, _p("[params.gamma_t_over_gamma_n]\nscale = [0.5, 2.0]\n"),
                       base_extra={"gamma_t_over_gamma_n": 0.0})  # fmt: skip
    with pytest.raises(SpecError, match="base value is 0"):
        load_spec(zero)


def test_cli_bad_spec_is_one_line(tmp_path, capsys):
    path = _write_spec(tmp_path, _p("[params.presure]\nbounds = [0.01, 0.02]\n"))
    assert main(["calibrate", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown parameter 'presure'" in err and "\n" not in err
    assert main(["calibrate", str(path)]) == 2
    assert "-o DIR" in capsys.readouterr().err


# ----------------------------------------------------------------------------- objective


def test_distance_and_objective_exact():
    rate, jump = Target("rate", 77.0, 2.0), Target("y_jump_fraction", 1.0, 0.25)
    assert distance(rate, 154.0) == pytest.approx(1.0) and distance(rate, 38.5) == -1.0
    assert distance(rate, 77.0 * 4) == pytest.approx(2.0)
    assert distance(jump, 0.5) == -2.0 and distance(jump, 1.0) == 0.0
    assert distance(rate, 0.0) == -D_MAX and distance(rate, math.nan) == D_MAX
    assert distance(rate, 77.0 * 2.0**30) == D_MAX and distance(jump, math.nan) == D_MAX
    value, d = objective([rate, jump], {"rate": 154.0, "y_jump_fraction": 0.5})
    assert value == pytest.approx(math.sqrt(2.5)) and d == pytest.approx({"rate": 1.0,
                                                                          "y_jump_fraction": -2.0})


def test_statistics_pool_runs():
    nan = math.nan
    runs = [{"slips": 2, "counted": 1000.0, "v_fine": 1e-4, "peak_vx": [0.01, 0.03],
             "force_drop": [0.1, nan], "duration": [10.0, nan], "y_jump": [0.1, nan],
             "sticking": 0.8},
            {"slips": 1, "counted": 3000.0, "v_fine": 3e-4, "peak_vx": [0.02],
             "force_drop": [0.3], "duration": [20.0], "y_jump": [-0.1],
             "sticking": 0.6}]  # fmt: skip
    stats = statistics(runs)
    assert list(stats) == list(STATISTICS)
    assert stats == pytest.approx({"rate": 7.5, "peak_vx": 0.02, "v_fine": 2e-4,
                                   "force_drop": 0.2, "duration": 15.0,
                                   "y_jump_fraction": 0.5, "sticking": 0.7})  # fmt: skip
    old = [{k: v for k, v in r.items() if k != "sticking"} for r in runs]  # recorded before
    assert math.isnan(statistics(old)["sticking"])


def _series(bumps, n=2000, dt=0.2):
    """A wall series at rest (v_x 0 and 2e-4 in turn: v_f = 2e-4) with a slip of v_x 0.02
    over each [a, b) that raises the wall by 0.05 d."""
    t = np.arange(n) * dt
    vx = np.where(np.arange(n) % 2, 2e-4, 0.0)
    y = np.zeros(n)
    for a, b in bumps:
        vx[a:b] = 0.02
        y[a + 1 :] += 0.05
    return t, vx, y


def test_record_from_detected_slips_and_no_slip_score():
    t, vx, y = _series([(300, 320), (900, 930)])
    events = detect_slips(t, vx, x=np.cumsum(vx) * 0.2, y=y, spring_force=-np.cumsum(vx))
    stats = statistics([run_record(events, counted=400.0)])
    assert stats["rate"] == pytest.approx(2 / 400.0 * 1e4) and stats["peak_vx"] == 0.02
    assert stats["v_fine"] == pytest.approx(2e-4) and stats["y_jump_fraction"] == 1.0
    assert stats["duration"] == pytest.approx(np.mean(events.table["duration"]))
    quiet = detect_slips(*_series([])[:2])
    none = statistics([run_record(quiet, counted=400.0)])
    assert none["rate"] == 0 and all(math.isnan(none[k]) for k in STATISTICS
                                     if k not in ("rate", "v_fine"))  # fmt: skip
    targets = [Target(k, 1.0, 2.0) for k in ("rate", "peak_vx", "force_drop", "duration")]
    targets += [Target("v_fine", 2e-4, 2.0), Target("y_jump_fraction", 1.0, 0.25)]
    value, d = objective(targets, none)
    assert d["rate"] == -D_MAX and d["v_fine"] == pytest.approx(0.0)
    assert value == pytest.approx(D_MAX * math.sqrt(5 / 6))


# ----------------------------------------------------------------------------- proposals


def _proposals(spec, storage, n, study_name="s"):
    study = optuna.create_study(storage=storage, study_name=study_name, load_if_exists=True,
                                sampler=trial_seeded_sampler(spec))  # fmt: skip
    dists = {p.name: p.distribution() for p in spec.params}
    out = []
    for _ in range(n):
        trial = study.ask(dists)
        out.append(trial.params)
        study.tell(trial, sum(float(hash(repr(v)) % 97) for v in trial.params.values()))
    return out


@pytest.mark.parametrize("sampler", ["tpe", "cmaes"])
def test_same_seed_same_proposals_also_after_a_restart(tmp_path, sampler):
    spec = load_spec(_write_spec(tmp_path, None))
    spec = type(spec)(**{**spec.__dict__, "sampler": sampler})
    whole = _proposals(spec, optuna.storages.InMemoryStorage(), 8)
    assert whole == _proposals(spec, optuna.storages.InMemoryStorage(), 8)
    storage = optuna.storages.InMemoryStorage()
    resumed = _proposals(spec, storage, 5) + _proposals(spec, storage, 3)  # a new sampler
    assert resumed == whole
    other = type(spec)(**{**spec.__dict__, "seed": 4})
    assert _proposals(other, optuna.storages.InMemoryStorage(), 8) != whole
    for k in (1, 5):  # killed halfway through trial k's proposal (random, then TPE/CMA-ES)
        storage = optuna.storages.InMemoryStorage()
        _proposals(spec, storage, k)
        dists = {p.name: p.distribution() for p in spec.params}
        study = optuna.load_study(storage=storage, study_name="s",
                                  sampler=trial_seeded_sampler(spec))  # fmt: skip
        _suggest(study.ask(), "pressure", dists["pressure"])  # the second parameter first
        again = optuna.load_study(storage=storage, study_name="s",
                                  sampler=trial_seeded_sampler(spec))  # fmt: skip
        assert _complete(again, again.trials[k], dists) == whole[k]


# ----------------------------------------------------------------------------- studies


def test_study_writes_outputs(reference):
    spec, out, table = reference
    assert list(table["number"]) == list(range(6)) and set(table["status"]) == {"complete"}
    for column in ("k_s", "k_s_value", "pressure", "seeds", *STATISTICS, "objective", "wall_s",
                   "error", "slips", "regime", "d_rate", "d_y_jump_fraction"):  # fmt: skip
        assert column in table, column
    assert table["objective"].between(0, D_MAX).all() and (table["wall_s"] > 0).all()
    written = pd.read_csv(out / "trials.csv", dtype={"seeds": str, "error": str, "regime": str})
    pd.testing.assert_frame_equal(written.fillna({"error": "", "regime": ""}), table,
                                  check_dtype=False)  # fmt: skip
    best = table.loc[table["objective"].idxmin()]
    cfg = config.load(out / "best.toml")
    assert cfg.k_s == pytest.approx(best["k_s_value"]) and cfg.pressure == best["pressure"]
    assert cfg.samples == 200 and cfg.n_particles == 60
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 6 and set(runs["run_status"]) == {"ran"}
    for name in ("objective.png", "statistics.png", "regime-map.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ranks = pd.read_csv(out / "importance.csv")
    assert set(ranks["parameter"]) == {"k_s", "pressure"} and set(ranks["method"]) == {"Spearman"}


def test_finished_study_runs_nothing_and_other_spec_is_refused(reference, client, capsys):
    spec, out, table = reference
    again = run_study(spec, out, client=client, plots=False)
    pd.testing.assert_frame_equal(again, table)
    assert main(["calibrate", str(spec.path), "-o", str(out), "-q", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "6 of 6 trials complete" in printed and "best: trial" in printed
    assert set(pd.read_csv(out / "runs.csv")["run_status"]) == {"ran"}  # nothing re-run
    more = load_spec(_write_spec(out.parent, None, name="other.toml"))
    other = type(more)(**{**more.__dict__, "seed": 9})
    with pytest.raises(SpecError, match="another spec"):
        run_study(other, out, client=client)


def test_study_resumes_with_other_run_options(reference, client):
    """The base's skin and threads are run options: a study saved with other values (or,
    as before they were left out, with them in its fingerprint) is the same study; so is
    one saved before a config key was added (config.ADDED_KEYS) at the key's old value."""
    spec, out, table = reference
    faster = dataclasses.replace(spec.base, skin=spec.base.skin / 2, threads=2)
    respec = type(spec)(**{**spec.__dict__, "base": faster})
    old_style = json.loads((out / "spec.json").read_text())
    old_style["base"] |= {"skin": 0.1, "threads": 1, "snapshot_every": 0}
    del old_style["base"]["relax_wall_speed"]  # saved before the key existed
    (out / "spec.json").write_text(json.dumps(old_style))
    # opened as the same study (refused before), and a finished one: nothing runs
    pd.testing.assert_frame_equal(run_study(respec, out, client=client, plots=False), table)
    other = dataclasses.replace(spec.base, mu=spec.base.mu * 1.1)
    with pytest.raises(SpecError, match="another spec"):
        run_study(type(spec)(**{**spec.__dict__, "base": other}), out, client=client)
    saved = (out / "spec.json").read_text()
    dragged = json.loads(saved)
    dragged["base"]["relax_wall_speed"] = 0.05  # saved with an added key away from its default
    (out / "spec.json").write_text(json.dumps(dragged))
    try:
        with pytest.raises(SpecError, match="another spec"):
            run_study(respec, out, client=client)
    finally:
        (out / "spec.json").write_text(saved)


def test_study_moved_as_its_journal_resumes_elsewhere(reference, client, tmp_path):
    """journal.log and spec.json are the whole study: copied to a fresh folder (another
    machine), it goes on to more trials without running a finished one again."""
    spec, out, table = reference
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("journal.log", "spec.json"):
        (moved / name).write_bytes((out / name).read_bytes())
    more = run_study(spec, moved, trials=7, client=client, plots=False)
    same = ["number", "k_s", "pressure", *STATISTICS, "objective"]
    pd.testing.assert_frame_equal(more[same].iloc[:6], table[same])
    assert more["status"].iloc[6] == "complete"
    ran = {p.name for p in (moved / "trials").glob("*.h5")}
    assert ran == {"trial-00006-seed-1.h5"}  # only the new trial ran here


def _complete_trials(out):
    path = out / "trials.csv"
    if not path.exists():
        return 0
    try:
        return int((pd.read_csv(path)["status"] == "complete").sum())
    except (pd.errors.EmptyDataError, KeyError):
        return 0


def test_killed_study_resumes_without_repeating(tmp_path, reference, client):
    spec_ref, _, table_ref = reference
    path = _write_spec(tmp_path)
    out = tmp_path / "killed"
    # the command with its own local cluster, in a process group of its own: kill -9 it all
    proc = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "calibrate", str(path),
                             "-o", str(out), "--workers", "2", "-q"],
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 240
    while _complete_trials(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the study ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = pd.read_csv(out / "trials.csv")
    finished = before[before["status"] == "complete"]
    assert 2 <= len(finished) < 6 and (before["status"] == "running").any()
    files = {n: (out / "trials" / f"trial-{n:05d}-seed-1.h5").stat().st_mtime_ns
             for n in finished["number"]}  # fmt: skip

    table = run_study(load_spec(path), out, client=client, plots=False)
    assert list(table["number"]) == list(range(6)) and set(table["status"]) == {"complete"}
    for n, mtime in files.items():  # finished trials were not run again
        assert (out / "trials" / f"trial-{n:05d}-seed-1.h5").stat().st_mtime_ns == mtime
    same = ["number", "k_s", "pressure", *STATISTICS, "objective"]
    pd.testing.assert_frame_equal(table[same], table_ref[same])  # as if never killed
    pd.testing.assert_frame_equal(table.loc[finished.index, same],
                                  before.loc[finished.index, same], check_dtype=False)  # fmt: skip


def test_failing_trial_is_recorded_and_study_goes_on(tmp_path, client):
    search = "[search]\ntrials = 4\nseed = 5\nstartup = 4\n"  # random: both choices drawn
    body = (PROTOCOL + search + PARAMS + "[params.max_overlap]\nchoices = [0.25, 1e-4]\n"
            + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    table = run_study(spec, tmp_path / "study", client=client, plots=True)
    assert len(table) == 4
    tiny = table["max_overlap"] == 1e-4
    assert tiny.any() and (~tiny).any(), "pick a [search] seed that proposes both choices"
    assert set(table.loc[tiny, "status"]) == {"failed"}
    assert table.loc[tiny, "error"].str.contains("InstabilityError: unstable at step").all()
    assert table.loc[tiny, "objective"].isna().all()
    assert set(table.loc[~tiny, "status"]) == {"complete"}
    assert (table.loc[~tiny, "error"] == "").all()
    assert config.load(tmp_path / "study" / "best.toml").max_overlap == 0.25


def test_invalid_trial_config_fails_without_a_task(tmp_path):
    body = (PROTOCOL + SEARCH + "[params.box_width]\nbounds = [8.0, 10.0]\n"
            + '[params.top_wall_particles]\nkind = "int"\nbounds = [6, 7]\n' + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    study = optuna.create_study(sampler=trial_seeded_sampler(spec))
    trial = study.ask({p.name: p.distribution() for p in spec.params})
    flight = _submit(None, spec, tmp_path, trial.number, trial._trial_id,
                     {"box_width": 10.0, "top_wall_particles": 6})  # fmt: skip
    assert _next_done([flight], "ordered") is flight and flight.futures == []
    _tell(study, spec, flight)
    row = trials_table(study, spec).iloc[0]
    assert row["status"] == "failed" and "ConfigError" in row["error"]
    assert "top_wall_particles" in row["error"]


def test_importance_fanova_and_spearman(tmp_path):
    body = (PROTOCOL + SEARCH + "[params.mu]\nbounds = [0.3, 1.0]\n"
            + "[params.pressure]\nbounds = [0.01, 0.03]\n" + TARGETS)  # fmt: skip
    spec = load_spec(_write_spec(tmp_path, body))
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    study.optimize(lambda t: 10 * t.suggest_float("mu", 0.3, 1.0)
                   + 0.01 * t.suggest_float("pressure", 0.01, 0.03), n_trials=14)  # fmt: skip
    frame = study.trials_dataframe(attrs=("number", "value", "params", "state"))
    table = frame.rename(columns={"value": "objective", "params_mu": "mu",
                                  "params_pressure": "pressure"})  # fmt: skip
    table["status"] = "complete"
    scores, method = importance(study, spec, table)
    assert method == "fANOVA" and scores.index[0] == "mu"
    scores, method = importance(study, spec, table.iloc[:6])
    assert method == "Spearman" and scores.index[0] == "mu" and scores["mu"] == pytest.approx(1.0)


def test_confirm_pools_the_best_trials_over_more_seeds(reference, client, capsys):
    from stickslip.analysis.runs import run_events
    from stickslip.calibrate import confirm_trials
    from stickslip.calibrate.spec import counted_time

    spec, out, table = reference
    written = (out / "spec.json").stat().st_mtime_ns
    confirmed = confirm_trials(spec, out, 2, [7], client=client)
    done = table[table["status"] == "complete"].sort_values(["objective", "number"])
    assert list(confirmed["number"]) == list(done["number"][:2])
    np.testing.assert_allclose(confirmed["study_objective"], done["objective"][:2])
    for row in confirmed.itertuples():
        # pooled by hand from the run files: every slip of seeds 1 and 7
        records = []
        for seed in (1, 7):
            cfg = trial_config(spec, {"k_s": row.k_s, "pressure": row.pressure}, seed)
            path = out / "trials" / f"trial-{row.number:05d}-seed-{seed}.h5"
            events = run_events(path, spec.detection)
            with open_run(path) as run:
                vx = np.asarray(run.wall["vx"])
            records.append(run_record(events, counted_time(cfg),
                                      sticking_fraction(vx, events, cfg.v_s)))  # fmt: skip
        pooled, each = statistics(records), [statistics([r]) for r in records]
        for name in STATISTICS:
            np.testing.assert_equal(getattr(row, name), pooled[name])
            a, b = (s[name] for s in each)  # two seeds: sd / sqrt(2) = |a - b| / 2
            se = abs(a - b) / 2 if math.isfinite(a) and math.isfinite(b) else math.nan
            np.testing.assert_allclose(getattr(row, f"{name}_se"), se, rtol=1e-12)
        assert row.objective == pytest.approx(objective(spec.targets, pooled)[0])
        assert row.slips == sum(r["slips"] for r in records) and row.seeds == "1 7"
    runs = pd.read_csv(out / "confirm-runs.csv")
    assert list(runs.columns) == list(pd.read_csv(out / "runs.csv").columns)  # one row shape
    assert len(runs) == 4 and set(runs[runs["seed"] == 1]["run_status"]) == {"skipped"}
    assert set(runs[runs["seed"] == 7]["run_status"]) == {"ran"}
    again = confirm_trials(spec, out, 2, [7], client=client)  # nothing runs twice
    pd.testing.assert_frame_equal(again, confirmed)
    assert set(pd.read_csv(out / "confirm-runs.csv")["run_status"]) == {"skipped"}
    with pytest.raises(SpecError, match="--seeds 1: the study ran these already"):
        confirm_trials(spec, out, 2, [1], client=client)
    with pytest.raises(SpecError, match="holds no study"):  # and makes no folder there
        confirm_trials(spec, out.parent / "typo", 2, [7], client=client)
    assert not (out.parent / "typo").exists()
    assert (out / "spec.json").stat().st_mtime_ns == written  # the study is only read
    assert main(["calibrate", str(spec.path), "-o", str(out), "--confirm", "2"]) != 0
    assert "--confirm needs --seeds" in capsys.readouterr().err
    argv = ["calibrate", str(spec.path), "-o", str(out), "--confirm", "2", "--seeds", "7"]
    assert main([*argv, "--trials", "9"]) != 0
    assert "--trials goes with a study" in capsys.readouterr().err


def test_a_trial_run_records_its_relaxation(tmp_path, capsys):
    from stickslip.analysis.slips import SlipDetection
    from stickslip.calibrate.trial import run_trial_seed

    cfg = config.Config(**(TINY | {"relax_ratio": 1e-12, "relax_max_steps": 300}),
                        prepare_steps=100, discard_steps=0, samples=50, threads=1)  # fmt: skip
    record = run_trial_seed(cfg, str(tmp_path / "run.h5"), SlipDetection())
    assert record["error"] == "" and record["run_status"] == "ran"
    assert record["relax_steps"] == 300  # cut at relax_max_steps, and said so in one line
    assert capsys.readouterr().err.count("stickslip: warning: ") == 1
    again = run_trial_seed(cfg, str(tmp_path / "run.h5"), SlipDetection())
    assert again["run_status"] == "skipped" and again["relax_steps"] == 300  # from the file
    settled = run_trial_seed(cfg.replace(relax_ratio=1e-2, relax_max_steps=20000),
                             str(tmp_path / "settled.h5"), SlipDetection())  # fmt: skip
    assert 0 < settled["relax_steps"] < 20000 and "warning" not in capsys.readouterr().err


def test_a_sliding_wall_is_not_sticking_and_a_scaled_threshold_counts_no_slips(tmp_path):
    """The sticking term and v*_f scaled with v_s on synthetic series: a wall that
    creeps at v_s = 2.4e-3 (1.2 times the fixed v*_f, 10 % noise) sticks at no stick
    sample and makes a crowd of "slips" by the fixed threshold, a tenth as many by the
    scaled one; a wall at rest between its slips sticks at every stick sample."""
    from stickslip.calibrate.spec import PAPER_V_S, detection_for

    rng = np.random.default_rng(4)
    t = np.arange(20000) * 0.2
    v_s = 2.4e-3
    sliding = v_s * (1 + 0.1 * rng.standard_normal(t.size))
    fixed = detect_slips(t, sliding, params=SlipDetection(v_rough=2e-3))
    assert len(fixed) > 100 and sticking_fraction(sliding, fixed, v_s) < 0.01
    spec = load_spec(_write_spec(tmp_path, PROTOCOL + PARAMS + TARGETS + SEARCH
                                 + "[detection]\nscale_with_v_s = true\n"))  # fmt: skip
    scaled = detection_for(spec, spec.base.replace(v_s=v_s))
    assert scaled.v_rough == pytest.approx(2e-3 * v_s / PAPER_V_S)
    assert detection_for(spec, spec.base.replace(v_s=PAPER_V_S)).v_rough == pytest.approx(2e-3)
    few = detect_slips(t, sliding, params=scaled)
    assert len(few) < len(fixed) / 10 and sticking_fraction(sliding, few, v_s) < 0.01
    t_rest, at_rest, _ = _series([(300, 320), (900, 930)])
    events = detect_slips(t_rest, at_rest)
    assert len(events) == 2 and sticking_fraction(at_rest, events, 1.5e-3) == 1.0


def test_a_loading_spring_or_compacting_bed_drifts_and_a_saw_tooth_does_not():
    """analysis.steady on synthetic windows: a spring force still loading at k_s v_s
    (noise 1 % of its rise) drifts; stationary saw-teeth of irregular length (0.5-1.5 x
    their mean, a random phase) do not, with 2 to 30 teeth in the window, nor a wall y
    that only fluctuates; a y that compacts by 0.2 d over the window with 0.01 d of
    noise drifts."""
    rng = np.random.default_rng(7)
    t = np.arange(10000) * 2.0
    loading = 1.85e-5 * t
    loading += 0.01 * np.ptp(loading) * rng.standard_normal(t.size)
    y_steady = 76.0 + 0.01 * rng.standard_normal(t.size)
    y_compacting = y_steady - 0.2 * t / t[-1]
    trend, noise = drift(t, loading)
    assert trend == pytest.approx(1.85e-5 * t[-1], rel=0.01) and noise < 0.02 * trend
    for teeth in (2, 3, 6, 30):
        for _ in range(50):
            slips = np.cumsum(rng.uniform(0.5, 1.5, 4 * teeth + 4)) * t[-1] / teeth
            slips -= slips[0] + rng.uniform(0, t[-1] / teeth)  # one before the window
            last = slips[np.searchsorted(slips, t, side="right") - 1]
            tooth = 0.2 + 1.85e-5 * (t - last)
            assert steady_wall(t, y_steady, tooth)
    assert not steady_wall(t, y_steady, loading)
    assert not steady_wall(t, y_compacting, 0.2 + 0 * t + 1e-4 * rng.standard_normal(t.size))
    assert not steady_wall(t[:2], y_steady[:2], loading[:2])  # undefined: not steady


def test_load_shears_until_the_spring_is_loaded_and_steady_leaves_trials_unscored(tmp_path):
    """[protocol] load = c: a trial shears c x 0.3 L / (k_s v_s) if that is longer than
    `shear` (at most shear_max); steady = true: a trial whose relaxation was cut or whose
    window still drifts is recorded with its statistics but not scored."""
    from stickslip.calibrate.spec import shear_time, unloaded
    from stickslip.calibrate.study import unscored

    body = PROTOCOL.replace("seeds", "load = 2.0\nshear_max = 9000.0\nsteady = true\nseeds")
    spec = load_spec(_write_spec(tmp_path, body + SEARCH + PARAMS + TARGETS))
    assert (spec.load, spec.shear_max, spec.steady) == (2.0, 9000.0, True)
    cfg = trial_config(spec, {"k_s": 1.0}, 1)  # L = 0.02 x 8 = 0.16, k_s v_s = 1.85e-5
    loading = 2.0 * 0.3 * 0.16 / (cfg.k_s * cfg.v_s)
    assert shear_time(spec, cfg) == pytest.approx(loading) and 9000 > loading > 6.0
    assert cfg.prepare_steps == round(loading / cfg.dt)
    assert shear_time(spec, cfg.replace(pressure=1.0)) == 9000.0  # capped
    assert shear_time(spec, cfg.replace(pressure=1e-6)) == 6.0  # `shear` is the least
    assert unloaded(spec, cfg.replace(pressure=1.0)) and not unloaded(spec, cfg)
    good = {"seed": 1, "relaxed": True, "steady": True}
    assert unscored(spec, [good]) == ""
    assert unscored(spec, [good, good | {"seed": 2, "steady": False}]) == (
        "seed 2: wall y or spring force still drifting")
    assert "relaxation cut" in unscored(spec, [good | {"relaxed": False}])
    plain = load_spec(_write_spec(tmp_path, PROTOCOL + SEARCH + PARAMS + TARGETS))
    assert unscored(plain, [good | {"steady": False}]) == ""  # studies A and B: all scored
    assert "load" not in plain.fingerprint() and spec.fingerprint()["steady"] is True
    for bad, words in (("load = -1.0", "'load' must be > 0"),
                       ("steady = 1", "'steady' must be true or false")):  # fmt: skip
        with pytest.raises(SpecError, match=words):
            load_spec(_write_spec(tmp_path, PROTOCOL.replace("seeds", f"{bad}\nseeds")
                                  + SEARCH + PARAMS + TARGETS))  # fmt: skip


def test_a_searched_coupling_bonds_only_flexible_walls(tmp_path):
    body = (PROTOCOL + SEARCH + '[params.top_wall]\nchoices = ["rigid", "flexible"]\n'
            + '[params.wall_coupling]\nkind = "log-float"\nbounds = [0.01, 1.0]\n' + TARGETS)
    spec = load_spec(_write_spec(tmp_path, body))
    rigid = trial_config(spec, {"top_wall": "rigid", "wall_coupling": 0.5}, 1)
    flexible = trial_config(spec, {"top_wall": "flexible", "wall_coupling": 0.5}, 1)
    assert (rigid.top_wall, rigid.wall_coupling) == ("rigid", 0.0)
    assert (flexible.top_wall, flexible.wall_coupling) == ("flexible", 0.5)


def test_a_trial_whose_spring_cannot_load_is_not_run(tmp_path, client):
    """steady = true: a trial whose loading time (load x 0.3 L / (k_s v_s)) is past
    shear_max is told as unscored without a run; the others run and are scored or
    marked."""
    from stickslip.calibrate.spec import unloaded

    body = (PROTOCOL.replace("seeds", "load = 2.0\nshear_max = 1000.0\nsteady = true\nseeds")
            + SEARCH.replace("trials = 6", "trials = 4")
            + "[params.pressure]\nkind = \"log-float\"\nbounds = [0.001, 0.01]\n" + TARGETS)
    spec = load_spec(_write_spec(tmp_path, body))
    table = run_study(spec, tmp_path / "study", client=client, plots=False)
    skipped = table["unscored"].str.startswith("not run")
    assert 0 < skipped.sum() < len(table) and (table["status"][skipped] == "unscored").all()
    for row in table.itertuples():
        cfg = trial_config(spec, {"pressure": row.pressure}, 1)
        assert unloaded(spec, cfg) == row.unscored.startswith("not run")
        assert run_path(tmp_path / "study", row.number, 1).exists() != unloaded(spec, cfg)
