"""Tables of particles, contacts and the wall (CSV, Parquet) into a run file (io.tables).

The tables are written here by hand, independent of any exporter: a cell of 4 bottom-wall
disks, two rows of 4 system disks and 4 top-wall disks (r = 0.5, Lx = 4) over 10 frames,
whose measures can be worked out on paper; and, for the round trip, the frames of a tiny
simulated run written out by `_export` below.
"""

import json
import math
import warnings

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.runs import run_events
from stickslip.dem import replays
from stickslip.io.tables import TableFormatError, TableImportWarning, import_table
from stickslip.measures.pipeline import measure_table
from stickslip.model.config import Config
from stickslip.model.errors import StickslipError
from stickslip.model.frame import BOTTOM, SYSTEM, TOP
from stickslip.simulate.run import simulate
from stickslip.store import WALL_COLUMNS, WALL_FIELDS, open_run

LX, R, N_FRAMES = 4.0, 0.5, 10
K_N, MU = 100.0, 0.5
TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, prepare_steps=300, discard_steps=100, samples=30,
            checkpoint_every=50, threads=1)  # fmt: skip


# ----------------------------------------------------------------------------- the hand cell


def _hand_cell(n_frames=N_FRAMES):
    """{'particles', 'contacts', 'wall'}: lists of rows (dicts) of the hand cell.

    Frame k (number 10 k, time 0.2 k): ids 101-104 bottom wall (y 0), 1-4 system (y 0.95),
    5-8 system (y 1.9), 201-204 top wall (y 2.85), at x 0.5, 1.5, 2.5, 3.5 (listed column by
    column, so kinds are mixed); system vx 0.1. Contacts: 1-5 .. 4-8 (fn 1, ft 0.5, half of
    them written j-i), the rows 1-2-3-4-1 (fn 0.1, ft 0.01), 5-6-7-8-5 (fn 0.2, ft 0.02)
    in even frames only, the walls (fn 1.5 and 0.5, ft 0).
    """
    particles, contacts, wall = [], [], []
    for k in range(n_frames):
        for col, x in enumerate((0.5, 1.5, 2.5, 3.5)):
            for id_, y, kind in ((101 + col, 0.0, BOTTOM), (1 + col, 0.95, SYSTEM),
                                 (5 + col, 1.9, SYSTEM), (201 + col, 2.85, TOP)):  # fmt: skip
                particles.append(dict(frame=10 * k, id=id_, x=x, y=y, radius=R,
                                      vx=0.1 if kind == SYSTEM else 0.0, vy=0.0, omega=0.0,
                                      kind=kind))  # fmt: skip
        for a in range(4):
            pair = (5 + a, 1 + a) if a % 2 else (1 + a, 5 + a)
            rows = [(*pair, 1.0, 0.5), (1 + a, 1 + (a + 1) % 4, 0.1, 0.01)]
            if k % 2 == 0:
                rows.append((5 + a, 5 + (a + 1) % 4, 0.2, 0.02))
            rows += [(101 + a, 1 + a, 1.5, 0.0), (5 + a, 201 + a, 0.5, 0.0)]
            contacts += [dict(frame=10 * k, i=i, j=j, fn=fn, ft=ft) for i, j, fn, ft in rows]
        wall.append(dict(time=0.2 * k, x=0.01 * k, y=2.85, vx=0.0, spring_force=0.001 * k))
    return {"particles": particles, "contacts": contacts, "wall": wall}


def _text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def _write(rows, path, columns=None):
    """Write rows (dicts) as CSV (repr of every float: exact) or Parquet, by suffix."""
    columns = columns or list(rows[0])
    if path.suffix == ".parquet":
        pd.DataFrame(rows, columns=columns).to_parquet(path, index=False)
    else:
        lines = [",".join(columns)] + [",".join(_text(r.get(c)) for c in columns) for r in rows]
        path.write_text("\n".join(lines) + "\n")
    return path


def _write_all(tables, folder, suffix=".csv"):
    return {name: _write(rows, folder / f"{name}{suffix}") for name, rows in tables.items()}


@pytest.fixture
def hand(tmp_path):
    return _write_all(_hand_cell(), tmp_path)


def _import(paths, out, *, wall=True, **options):
    options = dict(box_width=LX, k_n=K_N, mu=MU) | options
    return import_table(paths["particles"], paths["contacts"], out,
                        wall=paths["wall"] if wall else None, **options)  # fmt: skip


def _measures(path):
    with open_run(path) as run:
        return measure_table(run.cell, run.frames())


# ----------------------------------------------------------------------------- hand values


def test_hand_cell_gives_the_measures_worked_out_by_hand(hand, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", TableImportWarning)  # every table and constant given
        out = _import(hand, tmp_path / "run.h5")
    with open_run(out) as run:
        assert (run.n_samples, run.n_frames, run.frame_every) == (10, 10, 1)
        cell = run.cell
        np.testing.assert_array_equal(cell.kind, [SYSTEM] * 8 + [BOTTOM] * 4 + [TOP] * 4)
        assert (cell.box_width, cell.k_n, cell.mu) == (LX, K_N, MU) and math.isnan(cell.mu_wall)
        np.testing.assert_array_equal(cell.masses, np.ones(16))  # (2 r)^2
        np.testing.assert_array_equal(run.wall["step"], 10 * np.arange(10))
        np.testing.assert_array_equal(run.wall["time"], 0.2 * np.arange(10))
        assert np.isnan(run.wall["ax"]).all() and np.isnan(run.wall["anchor"]).all()
        frame = run.frame(1)
        np.testing.assert_array_equal(frame.positions[:4, 1], [0.95] * 4)  # ids 1-4 first
        np.testing.assert_array_equal(frame.positions[12:, 1], [2.85] * 4)  # then 201-204
        c = frame.contacts
        assert len(c) == 4 + 4 + 4 + 4 and np.all(c.i < c.j)
        assert np.all(np.diff(c.i.astype(np.int64) * 16 + c.j) > 0)  # sorted by (i, j)
        np.testing.assert_array_equal(c.is_wall, cell.kind[c.j] != SYSTEM)
        assert [p["name"] for p in run.phases] == ["production"]
        engine = run.versions["engine"]
        assert engine == "table import 0.1.0 (particles.csv, contacts.csv, wall.csv)"
        assert not replays(engine)
    t = _measures(out)
    even = t.index % 2 == 0
    np.testing.assert_array_equal(t["Z"], np.where(even, 3.0, 2.0))  # 2 x 12 or 8 / 8 disks
    np.testing.assert_allclose(t["Ft_Fn"], np.where(even, 2.8 / 12, 0.3), rtol=1e-12)
    np.testing.assert_array_equal(t["RMN"], np.where(even, 0.5, 1.0))  # |ft|/fn = mu: mobile
    np.testing.assert_allclose(t["Ep"], 0.5 * K_N * 4 * 0.05**2, rtol=1e-9)  # rows overlap
    np.testing.assert_allclose(t["Ek"], 0.5 * 8 * 0.1**2, rtol=1e-6)  # vx stored as float32
    np.testing.assert_allclose(t["v_mean"], 0.1, rtol=1e-6)
    # pair measures: 4 of 12 contacts break from an even frame to an odd one, none back
    np.testing.assert_allclose(t["r_bc"][:9], np.where(even, 1 / 3, 0.0)[:9], rtol=1e-12)
    np.testing.assert_allclose(t["f_bc"][:9:2], 0.2, rtol=1e-12)
    assert t["f_bc"][1:9:2].isna().all() and t.iloc[9][["r_bc", "W2B0"]].isna().all()
    np.testing.assert_allclose(t["time"], 0.2 * np.arange(10), rtol=0, atol=0)
    np.testing.assert_array_equal(t["wall_x"], 0.01 * np.arange(10))
    np.testing.assert_array_equal(t["spring_force"], 0.001 * np.arange(10))


def test_parquet_tables_give_the_same_run(tmp_path):
    tables = _hand_cell()
    csv = _import(_write_all(tables, tmp_path), tmp_path / "csv.h5")
    parquet = _import(_write_all(tables, tmp_path, ".parquet"), tmp_path / "parquet.h5")
    pd.testing.assert_frame_equal(_measures(parquet), _measures(csv))
    with open_run(parquet) as run:
        assert run.versions["engine"].endswith("(particles.parquet, contacts.parquet, "
                                               "wall.parquet)")  # fmt: skip


def test_x_is_wrapped_and_particle_rows_may_come_in_any_order(tmp_path):
    tables = _hand_cell()
    for row in tables["particles"]:
        if row["id"] == 3:
            row["x"] += 2 * LX  # 2.5 + 8
    tables["particles"].reverse()  # frames in decreasing order: refused ...
    with pytest.raises(TableFormatError, match="increasing frame order"):
        _import(_write_all(tables, tmp_path), tmp_path / "run.h5")
    tables["particles"].sort(key=lambda r: r["frame"])  # ... rows within a frame: any order
    out = _import(_write_all(tables, tmp_path), tmp_path / "run.h5")
    with open_run(out) as run:
        np.testing.assert_array_equal(run.frame(0).positions[:4, 0], [0.5, 1.5, 2.5, 3.5])
    np.testing.assert_array_equal(_measures(out)["Z"][:2], [3.0, 2.0])


# ----------------------------------------------------------------------------- round trip


def _export(run_path, folder, suffix):
    """A simulated run's frames as tables, by hand: particle ids 3 index + 7, rows of each
    frame shuffled, every other pair written j-i (its fn, ft describe the pair either way)."""
    rng = np.random.default_rng(3)
    particles, contacts, wall = [], [], []
    with open_run(run_path) as run:
        cell = run.cell
        ids = 3 * np.arange(len(cell.radii)) + 7
        for frame in run.frames():
            rows = [dict(frame=frame.step, id=int(ids[k]), x=float(frame.positions[k, 0]),
                         y=float(frame.positions[k, 1]), radius=float(cell.radii[k]),
                         vx=float(frame.velocities[k, 0]), vy=float(frame.velocities[k, 1]),
                         omega=float(frame.omega[k]), kind=int(cell.kind[k]),
                         mass=float(cell.masses[k])) for k in range(len(ids))]  # fmt: skip
            particles += [rows[k] for k in rng.permutation(len(rows))]
            c = frame.contacts
            pairs = [(int(ids[c.j[k]]), int(ids[c.i[k]])) if k % 2 else
                     (int(ids[c.i[k]]), int(ids[c.j[k]])) for k in range(len(c))]  # fmt: skip
            rows = [dict(frame=frame.step, i=a, j=b, fn=float(c.fn[k]), ft=float(c.ft[k]))
                    for k, (a, b) in enumerate(pairs)]  # fmt: skip
            contacts += [rows[k] for k in rng.permutation(len(rows))]
            wall.append({"frame": frame.step, "time": frame.time}
                        | {f: getattr(frame.wall, f) for f in WALL_FIELDS})  # fmt: skip
        physics = dict(k_n=cell.k_n, mu=cell.mu, mu_wall=cell.mu_wall, box_width=cell.box_width)
    tables = {"particles": particles, "contacts": contacts, "wall": wall}
    return _write_all(tables, folder, suffix), physics


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    path = simulate(Config(**TINY), tmp_path_factory.mktemp("tables") / "run.h5",
                    progress=False)  # fmt: skip
    return path, _measures(path)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip_of_a_simulated_run_is_exact(simulated, tmp_path, suffix):
    """Positions and forces are float64 in the run file and in the tables; velocities and
    omega are float32 in the run file, whose values float64 tables hold exactly: so every
    stored value and every measure comes back bit for bit."""
    original, table = simulated
    paths, physics = _export(original, tmp_path, suffix)
    out = import_table(paths["particles"], paths["contacts"], tmp_path / "back.h5",
                       wall=paths["wall"], **physics)  # fmt: skip
    with open_run(original) as a, open_run(out) as b:
        assert (b.n_samples, b.n_frames) == (a.n_frames, a.n_frames)
        for name in ("radii", "masses", "kind"):
            np.testing.assert_array_equal(getattr(b.cell, name), getattr(a.cell, name))
        for name in WALL_COLUMNS:
            np.testing.assert_array_equal(b.wall[name], a.wall[name])
        for fa, fb in zip(a.frames(), b.frames(), strict=True):
            assert (fa.step, fa.time, fa.wall) == (fb.step, fb.time, fb.wall)
            for name in ("positions", "velocities", "omega"):
                np.testing.assert_array_equal(getattr(fb, name), getattr(fa, name))
            for name in ("i", "j", "fn", "ft", "is_wall"):
                np.testing.assert_array_equal(getattr(fb.contacts, name),
                                              getattr(fa.contacts, name))  # fmt: skip
        assert a.versions["engine"] != b.versions["engine"] and replays(a.versions["engine"])
    pd.testing.assert_frame_equal(_measures(out), table, check_exact=True)


# ----------------------------------------------------------------------------- what is missing


def test_without_a_wall_table_frames_and_pairs_are_measured(hand, tmp_path, capsys):
    from stickslip.cli import main

    with pytest.warns(TableImportWarning, match="no wall table: the wall series is NaN"):
        out = _import(hand, tmp_path / "run.h5", wall=False, dt=0.02)
    with open_run(out) as run:
        np.testing.assert_array_equal(run.wall["time"], 10 * np.arange(10) * 0.02)
        assert all(np.isnan(run.wall[f]).all() for f in WALL_FIELDS)
        assert run.config["dt"] == 0.02 and run.config["source"] == (
            "tables (particles.csv, contacts.csv)"
        )
    assert main(["info", str(out)]) == 0
    said = capsys.readouterr().out
    assert "engine     imported from tables (particles.csv, contacts.csv)" in said
    table_path = tmp_path / "m.parquet"
    assert main(["measures", str(out), "-o", str(table_path), "-q"]) == 0
    t = pd.read_parquet(table_path)
    np.testing.assert_array_equal(t["Z"], np.where(t.index % 2 == 0, 3.0, 2.0))
    assert t["wall_vx"].isna().all() and t["r_bc"][:9].notna().all()
    capsys.readouterr()
    for command in (["report", str(out), "-q", "--no-animation"], ["forecast", str(out), "-q"]):
        assert main([*command[:2], "-o", str(tmp_path / command[0]), *command[2:]]) == 2
        err = capsys.readouterr().err
        assert err.startswith("stickslip: error: ") and err.count("\n") == 1 and "vx" in err
    with pytest.raises((ValueError, StickslipError), match="vx"):
        run_events(out)


def test_without_times_constants_velocities_and_ft_those_measures_are_nan(tmp_path):
    tables = _hand_cell()
    columns = ["frame", "id", "x", "y", "radius", "kind"]
    paths = {
        "particles": _write(tables["particles"], tmp_path / "p.csv", columns),
        "contacts": _write(tables["contacts"], tmp_path / "c.csv", ["frame", "i", "j", "fn"]),
    }
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = import_table(paths["particles"], paths["contacts"], tmp_path / "run.h5",
                           box_width=LX)  # fmt: skip
    said = " | ".join(str(w.message) for w in caught if w.category is TableImportWarning)
    for text in ("p.csv has no vx, vy: velocities NaN, so v_mean, v_std, Ek and Ek_Ep are NaN",
                 "c.csv has no ft: tangential forces stored as 0", "no k_n: Ep and Ek_Ep are NaN",
                 "no mu: RMN", "the times are NaN (no dt either)"):  # fmt: skip
        assert text in said
    t = _measures(out)
    assert t[["time", "v_mean", "v_std", "Ek", "Ep", "Ek_Ep", "wall_x"]].isna().all().all()
    np.testing.assert_array_equal(t["Z"], np.where(t.index % 2 == 0, 3.0, 2.0))
    np.testing.assert_array_equal(t["Ft_Fn"], 0.0)
    assert t["TP0"].notna().all()
    with open_run(out) as run:
        assert math.isnan(run.cell.k_n) and math.isnan(run.cell.mu)
        assert "k_n" not in run.config and "mu" not in run.config


def test_without_mu_rmn_is_nan(hand, tmp_path):
    with pytest.warns(TableImportWarning, match=r"no mu: RMN \(mobilized contacts\) is undefined"):
        out = _import(hand, tmp_path / "run.h5", mu=None)
    t = _measures(out)
    assert t["RMN"].isna().all()
    np.testing.assert_allclose(t["Ft_Fn"], np.where(t.index % 2 == 0, 2.8 / 12, 0.3), rtol=1e-12)
    np.testing.assert_array_equal(t["Z"], np.where(t.index % 2 == 0, 3.0, 2.0))
    with open_run(out) as run:
        assert math.isnan(run.cell.mu) and run.cell.k_n == K_N and "mu" not in run.config


SLIP_FRAMES = 30  # the wall's vx: stick 1e-4, 1e-3 at frame 9, 2e-2 at frames 10, 11


def _slipping(n_frames=SLIP_FRAMES):
    """The hand cell over n_frames whose wall slips once: vx 1e-4 (stick), 1e-3 (below
    v_rough, above v_fine: the fine onset) at frame 9, 2e-2 at frames 10 and 11 (the rough
    onset), then stick again; the slip ends where the 50 samples' mean falls below v_rough."""
    tables = _hand_cell(n_frames)
    for k, row in enumerate(tables["wall"]):
        row["vx"] = 2e-2 if k in (10, 11) else 1e-3 if k == 9 else 1e-4
    return tables


def _one_slip(events, *, onset=9, rough_onset=10):
    assert len(events) == 1
    slip = events.table.iloc[0]
    assert (slip["onset"], slip["rough_onset"]) == (onset, rough_onset)
    assert slip["onset_time"] == pytest.approx(0.2 * onset) and slip["ended"]
    assert slip["peak_vx"] == 2e-2
    return slip


def test_slip_detection_runs_on_the_wall_vx_and_every_command_reads_the_run(tmp_path, capsys):
    from stickslip.cli import main

    out = _import(_write_all(_slipping(), tmp_path), tmp_path / "run.h5")
    slip = _one_slip(run_events(out))
    assert slip["x_advance"] == pytest.approx(0.01 * (slip["end"] - slip["onset"]))
    report, forecast = tmp_path / "report", tmp_path / "forecast"
    assert main(["report", str(out), "-o", str(report), "-q", "--no-animation"]) == 0
    assert (report / "index.html").is_file() and (report / "events.csv").is_file()
    events = pd.read_csv(report / "events.csv")
    assert list(events["onset"]) == [9]
    assert main(["forecast", str(out), "-o", str(forecast), "-q"]) == 0  # too few slips: 0
    said = json.loads((forecast / "forecast.json").read_text())
    assert (said["status"], said["n_slips"]) == ("too_few_slips", 1)
    assert (forecast / said["measures_table"]).is_file()
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {forecast / 'forecast.json'}"


def test_a_force_alone_is_stored_but_slip_detection_needs_vx(tmp_path):
    tables = _hand_cell()
    paths = _write_all({k: v for k, v in tables.items() if k != "wall"}, tmp_path)
    paths["wall"] = _write(tables["wall"], tmp_path / "wall.csv", ["time", "spring_force"])
    with pytest.warns(TableImportWarning, match="wall.csv has no vx: slip detection"):
        out = _import(paths, tmp_path / "run.h5")
    t = _measures(out)
    np.testing.assert_array_equal(t["spring_force"], 0.001 * np.arange(N_FRAMES))
    np.testing.assert_array_equal(t["time"], 0.2 * np.arange(N_FRAMES))
    assert t[["wall_x", "wall_vx"]].isna().all().all()
    with pytest.raises(StickslipError, match="no wall vx") as caught:
        run_events(out)
    assert "\n" not in str(caught.value) and str(caught.value).startswith(f"{out}: ")


def test_slip_detection_needs_only_the_wall_vx(tmp_path):
    tables = _slipping()
    paths = _write_all({k: v for k, v in tables.items() if k != "wall"}, tmp_path)
    paths["wall"] = _write(tables["wall"], tmp_path / "wall.csv", ["time", "vx"])
    out = _import(paths, tmp_path / "run.h5")
    slip = _one_slip(run_events(out))
    assert slip[["force_drop", "x_advance", "y_jump", "y_excursion"]].isna().all()
    assert slip["duration"] == pytest.approx(0.2 * (slip["end"] - slip["onset"]))


# ----------------------------------------------------------------------------- bad tables


def _drop(column):
    def edit(rows):
        for row in rows:
            del row[column]

    return edit


def _set(pos, **values):
    def edit(rows):
        rows[pos].update(values)

    return edit


def _copy(pos, to, **values):
    """Insert a copy of row ``pos`` (with ``values``) before position ``to``."""

    def edit(rows):
        rows.insert(to, dict(rows[pos], **values))

    return edit


def _swap(n_first, n_second):
    """The first frame's n_first rows after the second frame's n_second."""

    def edit(rows):
        rows[: n_first + n_second] = rows[n_first : n_first + n_second] + rows[:n_first]

    return edit


def _wall_frames(rows):
    for k, row in enumerate(rows):
        row["frame"] = 10 * k
    rows[3]["frame"] = 31


N_PER_FRAME = 16  # particle rows per frame; contact rows: 20 in even frames, 16 in odd
BAD = {
    # case: (table, edit, row (None: the header), column, what the message says)
    "particles without radius": ("particles", _drop("radius"), None, "radius",
                                 "missing (the table has frame, id, x, y, vx, vy, omega, kind; "
                                 "it needs frame, id, x, y, radius)"),
    "contacts without fn": ("contacts", _drop("fn"), None, "fn",
                            "missing (the table has frame, i, j, ft; it needs frame, i, j, fn)"),
    "wall without time": ("wall", _drop("time"), None, "time",
                          "missing (the table has x, y, vx, spring_force; it needs time)"),
    "contact repeated as i-j": ("contacts", _copy(0, 1), 2, "i, j",
                                "contact 1-5 in frame 0 repeats row 1"),
    "contact repeated as j-i": ("contacts", _copy(0, 1, i=5, j=1), 2, "i, j",
                                "contact 5-1 in frame 0 repeats row 1"),
    "contact of an absent particle in i": ("contacts", _set(3, i=99), 4, "i",
                                           "particle 99 is not in the particles table"),
    "contact of an absent particle in j": ("contacts", _set(3, j=99), 4, "j",
                                           "particle 99 is not in the particles table"),
    "self-contact": ("contacts", _set(2, j=5), 3, "j", "particle 5 in contact with itself"),
    "contact frame not in particles": ("contacts", _set(19, frame=5), 20, "frame",
                                       "frame 5 is not in the particles table"),
    "particle frames out of order": ("particles", _swap(N_PER_FRAME, N_PER_FRAME), 17, "frame",
                                     "frame 0 after frame 10: rows must come in increasing "
                                     "frame order"),
    "contact frames out of order": ("contacts", _swap(20, 16), 17, "frame",
                                    "frame 0 after frame 10: rows must come in increasing "
                                    "frame order"),
    "wall times not increasing": ("wall", _set(5, time=0.5), 6, "time",
                                  "time 0.5 after 0.8: times must increase"),
    "wall frame disagrees": ("wall", _wall_frames, 4, "frame",
                             "frame 31 where the particles table's frame number 4 is 30"),
    "NaN time": ("wall", _set(3, time=math.nan), 4, "time", "empty or NaN in a required column"),
    "NaN x": ("particles", _set(7, x=math.nan), 8, "x", "empty or NaN in a required column"),
    "infinite x": ("particles", _set(7, x=math.inf), 8, "x", "inf in a required column"),
    "NaN fn": ("contacts", _set(4, fn=math.nan), 5, "fn", "empty or NaN in a required column"),
    "particle y not a number": ("particles", _set(5, y="high"), 6, "y",
                                "not a number: 'high'"),
    "negative fn": ("contacts", _set(6, fn=-1.0), 7, "fn",
                    "-1.0: a normal force magnitude must be >= 0"),
    "non-integer id": ("particles", _set(2, id=2.5), 3, "id", "not an integer: 2.5"),
    "particle twice in the first frame": ("particles", _set(3, id=101), 4, "id",
                                          "particle 101 is listed twice in frame 0 (also row 1"),
    "particle twice in a later frame": ("particles", _set(N_PER_FRAME + 3, id=101),
                                        N_PER_FRAME + 4, "id",
                                        "particle 101 is listed twice in frame 10 (also row 17"),
    "particle missing from a frame": ("particles", lambda rows: rows.pop(N_PER_FRAME + 4),
                                      N_PER_FRAME + 1, "id",
                                      "frame 10 (from this row) lacks particle 102 of the first "
                                      "frame"),
    "particle absent from the first frame": ("particles", _set(N_PER_FRAME + 4, id=999),
                                             N_PER_FRAME + 5, "id",
                                             "particle 999 is not in the first frame (0)"),
    "radius changes": ("particles", _set(2 * N_PER_FRAME + 8, radius=0.6),
                       2 * N_PER_FRAME + 9, "radius",
                       "particle 103 has radius 0.6 in frame 20, 0.5 in the first frame"),
    "radius not positive": ("particles", _set(0, radius=0.0), 1, "radius", "0.0 must be > 0"),
    "bad kind": ("particles", _set(1, kind=3), 2, "kind",
                 "3 must be 0 (system), 1 (bottom wall) or 2 (top wall)"),
    "too few wall rows": ("wall", lambda rows: rows.pop(), N_FRAMES, "time",
                          "missing (10 frames in the particles table, 9 rows here"),
    "too many wall rows": ("wall", _copy(-1, N_FRAMES, time=2.0), N_FRAMES + 1, "time",
                           "no frame for this row (10 frames in the particles table, 11 rows "
                           "here"),
}  # fmt: skip


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_table_is_one_line_naming_file_row_and_column(case, suffix, tmp_path):
    if suffix == ".parquet" and case == "particle y not a number":
        pytest.skip("a Parquet column has one type")
    name, edit, row, column, what = BAD[case]
    tables = _hand_cell()
    edit(tables[name])
    columns = list(dict.fromkeys(c for r in tables[name] for c in r))
    paths = _write_all({k: v for k, v in tables.items() if k != name}, tmp_path, suffix)
    paths[name] = _write(tables[name], tmp_path / f"{name}{suffix}", columns)
    out = tmp_path / "run.h5"
    with pytest.raises(TableFormatError) as caught:
        _import(paths, out)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{paths[name]}: ")
    if row is None:
        where = "header (line 1)" if suffix == ".csv" else "schema"
    else:
        where = f"row {row} (line {row + 1})" if suffix == ".csv" else f"row {row}"
    assert f": {where}, column '{column}': " in message, message
    assert what in message, message
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths.values())


def test_an_existing_run_file_is_kept_whole(hand, tmp_path):
    out = _import(hand, tmp_path / "run.h5")
    before = out.read_bytes()
    with pytest.raises(StickslipError, match="already exists"):
        _import(hand, out)
    _write(_hand_cell()["particles"][:-1], hand["particles"])  # the last frame lacks one
    with pytest.raises(TableFormatError, match="lacks particle 204"):
        _import(hand, out, overwrite=True)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [
        "contacts.csv", "particles.csv", "run.h5", "wall.csv"]  # fmt: skip
    for option, value in (("box_width", 0.0), ("dt", -0.02), ("k_n", math.nan), ("mu", -1)):
        with pytest.raises(StickslipError, match=f"^{option} = {value!r}: must be a"):
            _import(hand, tmp_path / "other.h5", **{option: value})


def test_the_import_table_command(hand, tmp_path, capsys):
    from stickslip.cli import main, parser

    commands = parser()._subparsers._group_actions[0].choices
    if "import-table" not in commands:
        pytest.skip("stickslip import-table is not in the command line yet")
    out = tmp_path / "run.h5"
    argv = [
        "import-table",
        str(hand["particles"]),
        str(hand["contacts"]),
        "--wall",
        str(hand["wall"]),
        "--box-width",
        "4",
        "--k-n",
        "100",
        "--mu",
        "0.5",
        "-o",
        str(out),
    ]
    assert main(argv) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    assert main(argv) == 2
    assert "already exists" in capsys.readouterr().err
    _write(_hand_cell()["contacts"][:5] + _hand_cell()["contacts"][:1], hand["contacts"])
    assert main([*argv, "--force"]) == 2
    err = capsys.readouterr().err
    assert err == (f"stickslip: error: {hand['contacts']}: row 6 (line 7), column 'i, j': "
                   "contact 1-5 in frame 0 repeats row 1 (line 2): a pair is listed once "
                   "per frame, as i-j or j-i\n")  # fmt: skip
