"""LAMMPS dump import/export and GSD export (stickslip.io)."""

import io
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from stickslip.analysis.runs import run_events
from stickslip.dem import replays
from stickslip.io import LammpsFormatError, export_gsd, export_lammps, import_lammps
from stickslip.io.lammps import read_dump
from stickslip.measures.pipeline import measure_table
from stickslip.model.config import Config
from stickslip.simulate.run import simulate
from stickslip.store import WALL_COLUMNS, open_run

TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, prepare_steps=300, discard_steps=100, samples=40,
            frame_every=2, checkpoint_every=50, threads=1)  # fmt: skip
HEADER_LINES = 11  # TIME, TIMESTEP, NUMBER OF, BOX BOUNDS (3 lines), table header


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    return simulate(Config(**TINY), tmp_path_factory.mktemp("io") / "run.h5", progress=False)


@pytest.fixture(scope="module")
def dumps(run_path):
    return export_lammps(run_path, run_path.with_name("export"))


@pytest.fixture(scope="module")
def physics(run_path):
    with open_run(run_path) as run:
        return dict(mu=run.cell.mu, mu_wall=run.cell.mu_wall, k_n=run.cell.k_n)


@pytest.fixture
def to_run(physics):
    def convert(dumps, out, **options):
        return import_lammps(dumps["atoms"], dumps["contacts"], out, **(physics | options))

    return convert


def _assert_same_frames(a, b, *, wall=True):
    for fa, fb in zip(a.frames(), b.frames(), strict=True):
        assert (fa.step, fa.time) == (fb.step, fb.time)
        for name in ("positions", "velocities", "omega"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))
        ca, cb = fa.contacts, fb.contacts
        for name in ("i", "j", "is_wall"):
            np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name))
        scale = max(ca.fn.max(initial=0), 1.0)
        np.testing.assert_allclose(cb.fn, ca.fn, rtol=1e-12, atol=1e-15 * scale)
        np.testing.assert_allclose(cb.ft, ca.ft, rtol=1e-12, atol=1e-15 * scale)
        if wall:
            assert fa.wall == fb.wall


def test_round_trip_is_exact(run_path, dumps, tmp_path, to_run):
    back = to_run(dumps, tmp_path / "back.h5", wall_table=dumps["wall"])
    with open_run(run_path) as a, open_run(back) as b:
        for name in ("radii", "masses", "kind"):
            np.testing.assert_array_equal(getattr(a.cell, name), getattr(b.cell, name))
        assert (a.cell.box_width, a.cell.mu, a.cell.k_n) == (
            b.cell.box_width,
            b.cell.mu,
            b.cell.k_n,
        )
        for name in WALL_COLUMNS:
            np.testing.assert_array_equal(a.wall[name], b.wall[name])
        assert (b.n_samples, b.n_frames, b.frame_every) == (a.n_samples, a.n_frames, 2)
        # the import records itself as the engine, not our engine's fingerprint
        assert b.versions["engine"] == f"LAMMPS dump import ({Path(dumps['atoms']).name})"
        assert not replays(b.versions["engine"]) and replays(a.versions["engine"])
        _assert_same_frames(a, b)
        ta, tb = measure_table(a.cell, a.frames()), measure_table(b.cell, b.frames())
    np.testing.assert_allclose(tb.to_numpy(), ta.to_numpy(), rtol=1e-9, atol=1e-12)


def test_wall_derived_from_particles(run_path, dumps, tmp_path, to_run):
    back = to_run(dumps, tmp_path / "derived.h5", k_s=Config().k_s)
    with open_run(run_path) as a, open_run(back) as b:
        assert b.n_samples == b.n_frames == a.n_frames and b.phases[0]["name"] == "production"
        rows = a.wall
        frames = list(a.frames())
        for name, attr in (("x", "x"), ("y", "y")):
            np.testing.assert_array_equal(b.wall[name], [getattr(f.wall, attr) for f in frames])
        np.testing.assert_allclose(b.wall["vx"], [f.wall.vx for f in frames], atol=1e-8)
        np.testing.assert_array_equal(b.wall["time"], [f.time for f in frames])
        assert np.all(np.isfinite(b.wall["spring_force"])) and len(rows["x"]) == a.n_samples
        _assert_same_frames(a, b, wall=False)
    run_events(back)  # the analysis runs on an imported file


def _rewrite(src, dst, edit):
    """Copy a dump, replacing each block's table by edit(block) -> (names, rows)."""
    with open(src) as fh:
        lines = fh.readlines()
    out, k = [], 0
    for block in read_dump(src, "ATOMS" if "atoms" in src.name else "ENTRIES"):
        start = block.step_line - 4  # TIME, its value, TIMESTEP, value
        out += lines[start : block.header_line - 1]
        names, rows = edit(block, k)
        out[-1 - 4] = f"{len(rows)}\n"  # NUMBER OF value (then BOX BOUNDS: 4 lines)
        out.append(f"ITEM: {lines[block.header_line - 1].split()[1]} {' '.join(names)}\n")
        out += [" ".join(f"{v!r}" for v in row) + "\n" for row in rows.tolist()]
        k += 1
    dst.write_text("".join(out))
    return dst


def test_reordered_rows_swapped_pairs_and_odd_ids(run_path, dumps, tmp_path, to_run):
    """Shuffled atom and contact rows, half the pairs listed (j, i), ids 10 k + 7."""
    rng = np.random.default_rng(3)

    def atoms(block, k):
        data = block.data.copy()
        data[:, 0] = data[:, 0] * 10 + 7
        return block.names, data[rng.permutation(len(data))]

    def contacts(block, k):
        data = block.data.copy()
        data[:, :2] = data[:, :2] * 10 + 7
        flip = rng.random(len(data)) < 0.5
        data[flip] = np.column_stack([data[flip][:, [1, 0]], -data[flip][:, 2:]])
        return block.names, data[rng.permutation(len(data))]

    a = _rewrite(dumps["atoms"], tmp_path / "atoms.dump", atoms)
    c = _rewrite(dumps["contacts"], tmp_path / "contacts.dump", contacts)
    back = to_run({"atoms": a, "contacts": c}, tmp_path / "shuffled.h5", wall_table=dumps["wall"])
    with open_run(run_path) as ra, open_run(back) as rb:
        _assert_same_frames(ra, rb)


def test_total_force_columns(run_path, dumps, tmp_path, to_run):
    def total(block, k):
        d = block.data
        data = np.column_stack([d[:, :2], d[:, 2:4] + d[:, 4:6]])
        return ["c_ids[1]", "c_ids[2]", "c_f[1]", "c_f[2]"], data

    c = _rewrite(dumps["contacts"], tmp_path / "total.contacts.dump", total)
    columns = {"fx": "c_f[1]", "fy": "c_f[2]", "tx": None, "ty": None}
    back = to_run({"atoms": dumps["atoms"], "contacts": c}, tmp_path / "total.h5",
                   wall_table=dumps["wall"], contact_columns=columns)  # fmt: skip
    with open_run(run_path) as ra, open_run(back) as rb:
        _assert_same_frames(ra, rb)


def _break(path, dst, line, text):
    lines = path.read_text().splitlines(keepends=True)
    lines[line - 1 : line] = [text] if text is not None else []
    dst.write_text("".join(lines))
    return dst


def test_format_errors_name_file_and_line(run_path, dumps, tmp_path, to_run):
    with open_run(run_path) as run:
        n = len(run.cell.radii)
        m = len(run.frame(0).contacts)
    atoms, contacts = dumps["atoms"], dumps["contacts"]
    header = atoms.read_text().splitlines()[HEADER_LINES - 1]
    block = HEADER_LINES + n  # lines per atoms block
    cases = [  # (which dump, line to replace, new text, line in the message, words)
        ("atoms", HEADER_LINES, header.replace(" radius", " rad") + "\n", HEADER_LINES,
         "missing column 'radius'"),
        ("atoms", block + 6, f"{n - 1}\n", block + 6, "number of atoms changed"),
        ("contacts", HEADER_LINES + m + 4, "999\n", HEADER_LINES + m + 4, "does not match"),
        ("contacts", HEADER_LINES + 1, "99999 1 0 0 0 0\n", HEADER_LINES + 1,
         "unknown atom id 99999"),
        ("atoms", 4, "four\n", 4, "expected a timestep"),
    ]  # fmt: skip
    for which, line, text, at, words in cases:
        broken = _break(dumps[which], tmp_path / f"broken.{which}.dump", line, text)
        files = {"atoms": atoms, "contacts": contacts} | {which: broken}
        with pytest.raises(LammpsFormatError) as err:
            to_run(files, tmp_path / "broken.h5")
        message = str(err.value)
        assert message.startswith(f"{broken}:{at}: ") and words in message, message
        assert "\n" not in message
        (tmp_path / "broken.h5").unlink(missing_ok=True)


def test_truncated_dump(dumps, tmp_path, to_run):
    lines = dumps["atoms"].read_text().splitlines(keepends=True)
    cut = tmp_path / "cut.atoms.dump"
    cut.write_text("".join(lines[: HEADER_LINES + 3]))
    with pytest.raises(
        LammpsFormatError, match=rf"^{re.escape(str(cut))}:{HEADER_LINES + 4}: file ends early"
    ):
        to_run({"atoms": cut, "contacts": dumps["contacts"]}, tmp_path / "cut.h5")


def test_gsd_export_reads_back(run_path, tmp_path):
    hoomd = pytest.importorskip("gsd.hoomd", reason="GSD export needs the gsd package")
    out = export_gsd(run_path, tmp_path / "run.gsd")
    with open_run(run_path) as run, hoomd.open(out) as traj:
        cell = run.cell
        assert len(traj) == run.n_frames
        y0 = None
        for frame, snap in zip(run.frames(), traj, strict=True):
            p, b = snap.particles, snap.bonds
            assert snap.configuration.step == frame.step and snap.configuration.dimensions == 2
            lx, ly, lz = snap.configuration.box[:3]
            assert (lx, lz) == (np.float32(cell.box_width), 0) and ly > 0
            np.testing.assert_array_equal(p.typeid, cell.kind)
            np.testing.assert_allclose(p.diameter, 2 * cell.radii, rtol=1e-7)
            shift = p.position[:, :2].astype(float) + [cell.box_width / 2, 0]
            y0 = y0 if y0 is not None else np.mean(frame.positions[:, 1] - shift[:, 1])
            np.testing.assert_allclose(shift + [0, y0], frame.positions, atol=1e-5)
            assert np.all(np.abs(p.position[:, :2]) <= [lx / 2, ly / 2])
            np.testing.assert_allclose(p.velocity[:, :2], frame.velocities)
            c = frame.contacts
            assert b.N == len(c) and b.types == ["system", "wall"]
            np.testing.assert_array_equal(b.group, np.column_stack([c.i, c.j]).reshape(-1, 2))
            np.testing.assert_array_equal(b.typeid, c.is_wall)
            np.testing.assert_array_equal(snap.log["bonds/fn"], c.fn)
            np.testing.assert_array_equal(snap.log["bonds/ft"], c.ft)
            np.testing.assert_array_equal(snap.log["particles/omega"], frame.omega)
            assert snap.log["wall/x"][0] == frame.wall.x


# ----------------------------------------------------------------------------- a LAMMPS run

DENSITY = 1.27  # LAMMPS's atom_style sphere: m = DENSITY * 4/3 pi r^3, also in 2D
NEGATIVE_FN = (-2.75e-5, -1.0e-5)  # a separating pair's unclipped dashpot, in frame 3


def _lammps_cell(rng, columns=20, rows=12, dx=0.98, dy=0.9):
    """(ids, types, x, y, radii): 240 bidisperse system disks (type 1) in offset rows,
    a row of bottom (type 2) and top (type 3) wall disks; ids in shuffled order."""
    c, r = np.meshgrid(np.arange(columns), np.arange(rows))
    x = ((c + 0.5 * (r % 2)) * dx).ravel()
    y = (1.0 + dy * r).ravel()
    radii = np.where(rng.random(x.size) < 0.25, 0.625, 0.5)
    wall_x = np.arange(columns) * dx
    x = np.concatenate([x, wall_x, wall_x])
    y = np.concatenate([y, np.full(columns, 0.1), np.full(columns, 1.0 + dy * rows)])
    radii = np.concatenate([radii, np.full(2 * columns, 0.5)])
    types = np.repeat([1, 2, 3], [rows * columns, columns, columns])
    return rng.permutation(x.size) + 1, types, x, y, radii


def _pair_forces(x, y, radii, types, width, rng):
    """Rows (a, b, force on a): every overlapping pair but wall-wall, plus a few pairs
    within the cutoff that do not touch (pair/local lists them); normal force k_n * overlap
    (unclipped: two are negative), tangential up to 0.3 of it."""
    dx = x[:, None] - x[None, :]
    dx -= width * np.round(dx / width)
    dist = np.hypot(dx, y[:, None] - y[None, :])
    near = np.triu(dist < radii[:, None] + radii[None, :] + 0.05, 1)
    near &= ~((types[:, None] > 1) & (types[None, :] > 1))
    a, b = np.nonzero(near)
    normal = np.column_stack([dx[a, b], y[a] - y[b]]) / dist[a, b, None]
    fn = Config().k_n * (radii[a] + radii[b] - dist[a, b])
    ft = rng.uniform(-0.3, 0.3, a.size) * np.abs(fn)
    tangent = np.column_stack([-normal[:, 1], normal[:, 0]])
    return a, b, fn, normal * fn[:, None], tangent * ft[:, None]


def _rows(n_int: int, *columns, order=None) -> str:
    """Table text: the first n_int columns as integers, the rest with 17 digits."""
    table = np.column_stack(columns)[order if order is not None else slice(None)]
    text = io.StringIO()
    np.savetxt(text, table, fmt=["%d"] * n_int + ["%.17g"] * (table.shape[1] - n_int))
    return text.getvalue()


def write_lammps_run(folder, n_frames=8, width=19.6):
    """Write atoms.dump and contacts.dump as LAMMPS writes them (dump custom and dump
    local, `dump_modify time yes`), not through the backend. Returns their paths and the
    number of the contacts with a negative normal force."""
    rng = np.random.default_rng(17)
    ids, types, x0, y, radii = _lammps_cell(rng)
    mass = DENSITY * 4 / 3 * np.pi * radii**3
    atoms, contacts = [], []
    for k in range(n_frames):
        x = np.mod(x0 + 0.02 * k * y / y.max() + rng.normal(0, 0.003, x0.size), width)
        head = (f"ITEM: TIME\n{0.02 * 50 * k!r}\nITEM: TIMESTEP\n{50 * k}\n"
                f"ITEM: NUMBER OF {{}}\n{{}}\nITEM: BOX BOUNDS pp ff pp\n0 {width!r}\n"
                "-1 12\n-0.5 0.5\n")  # fmt: skip
        atoms.append(head.format("ATOMS", x.size)
                     + "ITEM: ATOMS id type x y vx vy omegaz radius mass\n")  # fmt: skip
        v = rng.normal(0, 1e-3, (x.size, 3))
        order = rng.permutation(x.size)
        atoms.append(_rows(2, ids, types, x, y, *v.T, radii, mass, order=order))
        a, b, fn, f_n, f_t = _pair_forces(x, y, radii, types, width, rng)
        if k == 3:  # the two least overlapping contacts separate: the dashpot wins
            touching = np.flatnonzero(fn > 0)
            for row, value in zip(touching[np.argsort(fn[touching])[:2]], NEGATIVE_FN,
                                  strict=True):  # fmt: skip
                f_n[row] *= value / fn[row]
        names = "c_ids[1] c_ids[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4]"
        contacts.append(head.format("ENTRIES", a.size) + f"ITEM: ENTRIES {names}\n")
        contacts.append(_rows(2, ids[a], ids[b], *f_n.T, *f_t.T))
    paths = folder / "atoms.dump", folder / "contacts.dump"
    for path, lines in zip(paths, (atoms, contacts), strict=True):
        path.write_text("".join(lines))
    return paths


def test_a_lammps_run_through_every_command(tmp_path, capsys):
    from stickslip.cli import main

    atoms, contacts = write_lammps_run(tmp_path)
    run = tmp_path / "run.h5"
    assert main(["import-lammps", str(atoms), str(contacts), "-o", str(run)]) == 0
    err = capsys.readouterr().err
    assert f"{contacts}: 2 contacts in 8 frames with a negative normal force" in err
    assert "clipped to 0" in err and "the smallest -2.75e-05" in err
    assert f"{atoms}:" in err and "density/disc" in err and "m ~ r^3.00" in err
    with open_run(run) as r:
        fn = np.concatenate([f.contacts.fn for f in r.frames()])
        masses = r.cell.masses
        assert r.n_frames == 8 and fn.min() == 0.0 and np.count_nonzero(fn == 0) == 2
    np.testing.assert_allclose(masses, DENSITY * 4 / 3 * np.pi * r.cell.radii**3, rtol=1e-15)

    assert main(["info", str(run)]) == 0
    out = capsys.readouterr().out
    assert "engine     imported from LAMMPS dumps" in out
    assert "p = unknown, k_s = unknown, v_s = unknown, dt = 1.0, integrator unknown" in out
    assert "samples    8 (every unknown number of steps)" in out

    table_path = tmp_path / "m.parquet"
    assert main(["measures", str(run), "-o", str(table_path), "-q"]) == 0
    table = pd.read_parquet(table_path)
    assert len(table) == 8 and np.all(np.isfinite(table["TP0"])) and np.all(table["Z"] > 2)
    with open_run(run) as r:
        frame = r.frame(2)
        sys = r.cell.kind == 0
        ek = 0.5 * np.sum(r.cell.masses[sys] * np.sum(frame.velocities[sys] ** 2, axis=1))
    np.testing.assert_allclose(table["Ek"][2], ek, rtol=1e-6)  # the masses as imported

    assert main(["report", str(run), "-o", str(tmp_path / "report"), "-q"]) == 0
    assert (tmp_path / "report" / "index.html").is_file()
