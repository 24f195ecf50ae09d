"""Tests of the HDF5 run file: round trip, ragged contacts, resume, SWMR, kill safety."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall
from stickslip.store import (
    COMPRESSIONS,
    WALL_COLUMNS,
    WALL_FIELDS,
    DamagedRunError,
    RunFileError,
    RunWriter,
    open_run,
)

N_SYS, N_BOTTOM, N_TOP = 20, 4, 4
N = N_SYS + N_BOTTOM + N_TOP
FRAME_EVERY = 3
CONFIG_TOML = 'preset = "test"\n\n[protocol]\nsamples = 40\nframe_every = 3\n'
CONFIG_FLAT = {
    "preset": "test",
    "protocol.samples": 40,
    "protocol.frame_every": 3,
    "dem.k_n": 2.0e5,
    "dem.fixed": True,
    "box.size": [40.0, 20.0],
}
TESTS = Path(__file__).resolve().parent


def make_cell() -> Cell:
    kind = np.repeat(np.array([SYSTEM, BOTTOM, TOP], np.int8), [N_SYS, N_BOTTOM, N_TOP])
    radii = np.where(np.arange(N) % 2 == 0, 0.5, 0.7)
    return Cell(radii, np.pi * radii**2 / (np.pi * 0.25), kind, 40.0, 0.5, 0.8, 2.0e5)


def sample(s: int) -> tuple[int, float, Wall]:
    """Deterministic synthetic sample number s: (step, time, wall)."""
    w = np.random.default_rng([7, s]).normal(size=len(WALL_FIELDS))
    return 10 * s, 0.2 * s, Wall(*map(float, w))


def make_frame(s: int) -> Frame:
    """Synthetic frame of sample s; its contact count varies and is 0 for some frames."""
    step, time_, wall = sample(s)
    rng = np.random.default_rng([11, s])
    m = (5 * s) % 11  # 0 contacts whenever s % 11 == 0
    i = np.sort(rng.integers(0, N_SYS, m)).astype(np.int32)
    j = (i + 1 + rng.integers(0, N - 1 - i)).astype(np.int32)
    fn = rng.exponential(1e-3, m)
    contacts = Contacts(i, j, fn, rng.uniform(-0.5, 0.5, m) * fn, j >= N_SYS)
    pos = rng.uniform(0, 40.0, (N, 2))
    return Frame(step, time_, pos, rng.normal(size=(N, 2)), rng.normal(size=N), contacts, wall)


def write_samples(writer: RunWriter, start: int, stop: int, frame_every=FRAME_EVERY) -> None:
    for s in range(start, stop):
        writer.append_sample(*sample(s))
        if s % frame_every == 0:
            writer.append_frame(make_frame(s))


def create(path, **options) -> RunWriter:
    options = {"block_frames": 4, "block_samples": 7, "frame_every": FRAME_EVERY} | options
    return RunWriter.create(path, make_cell(), CONFIG_TOML, CONFIG_FLAT, 1234, **options)


def assert_frame_equal(got: Frame, s: int) -> None:
    want = make_frame(s)
    assert (got.step, got.time, got.wall) == (want.step, want.time, want.wall)
    np.testing.assert_array_equal(got.positions, want.positions)
    assert got.positions.dtype == np.float64
    for name in ("velocities", "omega"):
        value = getattr(got, name)
        assert value.dtype == np.float32
        np.testing.assert_array_equal(value, getattr(want, name).astype(np.float32))
    for name, dtype in (("i", np.int32), ("j", np.int32), ("fn", np.float64)):
        assert getattr(got.contacts, name).dtype == dtype
    for name in ("i", "j", "fn", "ft", "is_wall"):
        np.testing.assert_array_equal(getattr(got.contacts, name), getattr(want.contacts, name))
    assert got.contacts.is_wall.dtype == np.bool_


def assert_wall_equal(run, n_samples: int) -> None:
    assert run.n_samples == n_samples
    for s in (0, n_samples // 2, n_samples - 1):
        step, time_, wall = sample(s)
        assert run.wall["step"][s] == step and run.wall["time"][s] == time_
        for f in WALL_FIELDS:
            assert run.wall[f][s] == getattr(wall, f)


def datasets(path) -> dict[str, np.ndarray]:
    """Every dataset's values and every attribute (but the creation time and the
    checksum of the text, which covers it) of a file."""
    out = {}

    def collect(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = np.asarray(obj[()])
        for key, value in obj.attrs.items():
            if key not in ("created", "text_crc32"):
                out[f"{name}@{key}"] = np.asarray(value)

    with h5py.File(path, "r", swmr=True) as h5:
        h5.visititems(collect)
    return out


def assert_same_datasets(a, b) -> None:
    da, db = datasets(a), datasets(b)
    assert da.keys() == db.keys()
    for name in da:
        assert da[name].dtype == db[name].dtype, name
        assert np.array_equal(da[name], db[name]), name


@pytest.mark.parametrize("compression", COMPRESSIONS)
@pytest.mark.parametrize("background", [True, False])
def test_round_trip_every_field(tmp_path, compression, background):
    path = tmp_path / "run.h5"
    with create(path, compression=compression, background=background) as w:
        w.mark_phase("relaxation", 0, 500)
        write_samples(w, 0, 40)
        w.mark_phase("production", 500, 890)
    with open_run(path) as run:
        cell = make_cell()
        for name in ("radii", "masses", "kind"):
            np.testing.assert_array_equal(getattr(run.cell, name), getattr(cell, name))
            assert getattr(run.cell, name).dtype == getattr(cell, name).dtype
        assert (run.cell.box_width, run.cell.mu, run.cell.mu_wall, run.cell.k_n) == (
            40.0,
            0.5,
            0.8,
            2.0e5,
        )
        assert run.config_toml == CONFIG_TOML and run.config == CONFIG_FLAT
        assert run.seed == 1234 and run.frame_every == FRAME_EVERY
        assert {"stickslip", "numpy", "numba", "h5py", "python"} <= run.versions.keys()
        assert [p["name"] for p in run.phases] == ["relaxation", "production"]
        assert run.phases[1] == {"name": "production", "first_step": 500, "last_step": 890}
        assert set(run.wall) == set(WALL_COLUMNS) and run.wall["step"].dtype == np.int64
        assert_wall_equal(run, 40)
        frames = list(run.frames())
        assert run.n_frames == len(frames) == 14
        for k, frame in enumerate(frames):
            assert_frame_equal(frame, FRAME_EVERY * k)


def test_ragged_contacts_include_empty_frames(tmp_path):
    path = tmp_path / "run.h5"
    with create(path, frame_every=1) as w:
        write_samples(w, 0, 23, frame_every=1)
    with open_run(path) as run:
        counts = [len(f.contacts) for f in run.frames(block=5)]
    assert counts == [(5 * s) % 11 for s in range(23)]
    assert counts[0] == counts[11] == counts[22] == 0


def test_frame_access_and_pairs(tmp_path):
    path = tmp_path / "run.h5"
    with create(path) as w:
        write_samples(w, 0, 40)
    with open_run(path) as run:
        assert_frame_equal(run.frame(5), 15)
        assert_frame_equal(run.frame(-1), 39)
        with pytest.raises(IndexError):
            run.frame(run.n_frames)
        assert [f.step for f in run.frames(3, 6)] == [90, 120, 150]
        pairs = [(a.step, b.step) for a, b in run.frame_pairs()]
    steps = [30 * k for k in range(14)]
    assert pairs == list(zip(steps[:-1], steps[1:], strict=True))


def test_reopen_truncate_append_equals_uninterrupted(tmp_path):
    whole, resumed = tmp_path / "whole.h5", tmp_path / "resumed.h5"
    with create(whole) as w:
        w.mark_phase("relaxation", 0, 0)
        write_samples(w, 0, 40)
        w.mark_phase("production", 0, 390)
    with create(resumed) as w:
        w.mark_phase("relaxation", 0, 0)
        write_samples(w, 0, 17)
        w.flush()
        checkpoint = (w.n_samples, w.n_frames)
        write_samples(w, 17, 29)  # written after the checkpoint, lost on resume
        w.mark_phase("production", 0, 999)
    with RunWriter.reopen(resumed, *checkpoint, n_phases=1, block_frames=3) as w:
        assert (w.n_samples, w.n_frames) == (17, 6)
        write_samples(w, 17, 40)
        w.mark_phase("production", 0, 390)
    assert_same_datasets(whole, resumed)


def tear_last_chunk(path, names) -> None:
    """What a writer killed while rewriting a chunk in place leaves: its new bytes landed
    but not its checksum (the chunk's last 4 bytes)."""
    with h5py.File(path, "r") as h5:
        spans = []
        for name in names:
            ds = h5[name]
            info = ds.id.get_chunk_info(ds.id.get_num_chunks() - 1)
            spans.append(info.byte_offset + info.size - 4)
    with open(path, "r+b") as fh:
        for end in spans:
            fh.seek(end)
            fh.write(b"torn")


def test_reopen_writes_back_the_chunks_a_killed_writer_tore(tmp_path):
    whole, resumed = tmp_path / "whole.h5", tmp_path / "resumed.h5"
    with create(whole) as w:
        write_samples(w, 0, 40)
    with create(resumed) as w:
        write_samples(w, 0, 17)
        tail = w.tail()  # kept with the checkpoint
        checkpoint = (w.n_samples, w.n_frames)
        write_samples(w, 17, 19)  # rewrites the chunks that hold samples 0-16 in place
    torn = ["wall/step", "frames/position", "frames/contacts/i", "frames/contacts/offsets"]
    tear_last_chunk(resumed, torn)
    plain = tmp_path / "plain.h5"
    plain.write_bytes(resumed.read_bytes())
    with pytest.raises(DamagedRunError, match="fails its checksum"):
        RunWriter.reopen(plain, *checkpoint)  # without the kept chunks: samples 0-16 lost
    with RunWriter.reopen(resumed, *checkpoint, tail=tail) as w:
        write_samples(w, 17, 40)
    assert_same_datasets(whole, resumed)


def test_reopen_refuses_counts_the_file_lacks(tmp_path):
    path = tmp_path / "run.h5"
    with create(path) as w:
        write_samples(w, 0, 10)
    with pytest.raises(RunFileError, match="fewer than"):
        RunWriter.reopen(path, 11, 4)


def test_append_frame_needs_its_sample(tmp_path):
    with create(tmp_path / "run.h5") as w:
        w.append_sample(*sample(0))
        with pytest.raises(ValueError, match="append_sample"):
            w.append_frame(make_frame(1))


CHILD = """
import sys
sys.path.insert(0, {tests!r})
import test_store
test_store.child_writer({path!r}, {mode!r})
"""


def child_writer(path: str, mode: str) -> None:
    """Run in a subprocess: write, flush, report the counts flushed on stdout."""
    with create(path, frame_every=1, block_frames=8, block_samples=64) as w:
        for s in range(100_000):
            write_samples(w, s, s + 1, frame_every=1)
            if s % 10 == 9:
                w.flush()
                print(w.n_frames, flush=True)
                if mode == "swmr":
                    sys.stdin.readline()  # wait until the parent has read this much
                if mode == "swmr" and s == 19:
                    return


def spawn_writer(path, mode) -> subprocess.Popen:
    code = textwrap.dedent(CHILD.format(tests=str(TESTS), path=str(path), mode=mode))
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )


def test_second_process_reads_while_writing(tmp_path):
    path = tmp_path / "live.h5"
    child = spawn_writer(path, "swmr")
    try:
        assert int(child.stdout.readline()) == 10
        with open_run(path) as run:
            assert run.n_frames >= 10 and run.n_samples >= 10
            assert_frame_equal(run.frame(9), 9)
            child.stdin.write("\n")
            child.stdin.flush()
            assert int(child.stdout.readline()) == 20
            run.refresh()
            assert run.n_frames >= 20
            for k, frame in enumerate(run.frames(0, 20)):
                assert_frame_equal(frame, k)
            child.stdin.write("\n")
            child.stdin.flush()
        assert child.wait(timeout=20) == 0
    finally:
        child.kill()


def test_sigkill_mid_write_leaves_readable_resumable_file(tmp_path):
    path, whole = tmp_path / "killed.h5", tmp_path / "whole.h5"
    child = spawn_writer(path, "kill")
    try:
        flushed = [int(child.stdout.readline()) for _ in range(4)]
    finally:
        child.kill()  # SIGKILL while the writer keeps appending
        child.wait(timeout=20)
    with open_run(path) as run:
        assert run.n_frames >= flushed[-1]
        for k, frame in enumerate(run.frames()):
            assert_frame_equal(frame, k)
        assert_wall_equal(run, run.n_samples)
    with RunWriter.reopen(path, flushed[1], flushed[1], block_frames=8) as w:
        write_samples(w, flushed[1], 50, frame_every=1)
    with create(whole, frame_every=1, block_frames=8) as w:
        write_samples(w, 0, 50, frame_every=1)
    assert_same_datasets(whole, path)


def test_clear_errors_for_bad_files(tmp_path):
    with pytest.raises(RunFileError, match="no such run file"):
        open_run(tmp_path / "missing.h5")
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5\n")
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        open_run(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5["x"] = np.arange(3)
    with pytest.raises(RunFileError, match="not a stickslip run") as info:
        open_run(other)
    assert str(other) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(RunFileError, match="not a stickslip run"):
        RunWriter.reopen(other, 0, 0)


def test_create_refuses_existing_or_unwritable_path(tmp_path):
    path = tmp_path / "run.h5"
    create(path).close()
    with pytest.raises(RunFileError, match="already exists"):
        create(path)
    create(path, overwrite=True).close()
    with pytest.raises(RunFileError, match="cannot create"):
        create(tmp_path / "no-such-dir" / "run.h5")


def _checksummed(path) -> dict[str, bool]:
    """Whether each chunked dataset of a file has the Fletcher-32 filter."""
    found = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: found.update({name: obj.fletcher32})
                      if isinstance(obj, h5py.Dataset) and obj.chunks else None)  # fmt: skip
    return found


def test_every_chunk_carries_a_checksum(tmp_path):
    for checksums in (True, False):
        path = tmp_path / f"checksums-{checksums}.h5"
        create(path, checksums=checksums).close()
        found = _checksummed(path)
        series = {k: v for k, v in found.items() if k.startswith(("wall", "frames", "snap"))}
        assert len(series) == 25 and set(series.values()) == {checksums}
        assert all(found[k] for k in ("cell/radii", "cell/masses", "cell/kind",
                                      "parameters/phases"))  # fmt: skip
