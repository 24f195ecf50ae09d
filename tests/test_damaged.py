"""Damaged input: run files cut short or overwritten, salvage, bad overrides.

The fuzz test runs `stickslip info` and `stickslip measures` on damaged copies of one
short run in worker processes (the commands run in-process there, through the cli's
main); a command that has not answered within `LIMIT` seconds is a hang, and its worker
is replaced.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import select
import subprocess
import sys
import time
import zipfile
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from stickslip.cli import main
from stickslip.model.config import Config
from stickslip.simulate.run import simulate
from stickslip.store import DamagedRunError, RunFileError, open_run

TESTS = Path(__file__).resolve().parent
LIMIT = 20.0  # seconds a command may take on a damaged file
TINY = dict(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
            relax_max_steps=20000, prepare_steps=300, discard_steps=100, samples=40,
            checkpoint_every=50, threads=1)  # fmt: skip


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    return simulate(Config(**TINY), tmp_path_factory.mktemp("damaged") / "run.h5",
                    progress=False)  # fmt: skip


# ----------------------------------------------------------------------------- damage


def _regions(path: Path) -> dict[str, list[tuple[int, int]]]:
    """(offset, size) of the superblock, the metadata before the first chunk, and every
    allocated chunk of the file's datasets."""
    chunks = []

    def collect(_, obj):
        if isinstance(obj, h5py.Dataset) and obj.chunks:
            for k in range(obj.id.get_num_chunks()):
                info = obj.id.get_chunk_info(k)
                chunks.append((info.byte_offset, info.size))

    with h5py.File(path, "r") as h5:
        h5.visititems(collect)
    first_chunk = min(offset for offset, _ in chunks)
    return {"superblock": [(0, 48)], "metadata": [(48, first_chunk - 48)], "chunk": chunks}


def _damages(path: Path, seed: int = 15) -> list[tuple[str, object]]:
    """(kind, how) pairs: ('cut', size) or ('write', [(offset, bytes), ...])."""
    rng = np.random.default_rng(seed)
    size, regions = path.stat().st_size, _regions(path)

    def inside(region: str, length: int = 1) -> int:
        offset, span = regions[region][rng.integers(len(regions[region]))]
        return int(offset + rng.integers(0, max(1, span - length)))

    def noise(offset: int, length: int) -> list[tuple[int, bytes]]:
        return [(offset, rng.bytes(length))]

    cases = [("cut", int(rng.integers(1, size))) for _ in range(10)]
    cases += [("cut", int(rng.integers(1, 48))) for _ in range(3)]
    cases += [("cut", int(rng.integers(48, 4096))) for _ in range(4)]
    cases += [("cut", inside("chunk")) for _ in range(8)]
    cases += [("write", sum((noise(int(rng.integers(0, size - 8)), 8) for _ in range(4)), []))
              for _ in range(8)]  # fmt: skip
    cases += [("write", noise(inside("metadata", 8), 8)) for _ in range(10)]
    cases += [("write", noise(inside("chunk", 8), 8)) for _ in range(8)]
    cases += [("write", noise(inside("superblock", 2), 2)) for _ in range(3)]
    cases += [("write", [(int(rng.integers(0, size - 4096)) // 4096 * 4096, bytes(4096))])
              for _ in range(4)]  # fmt: skip
    cases += [("write", [(inside("metadata", 4096), bytes(4096))]) for _ in range(2)]
    return cases


def _damaged_copy(good: bytes, how, path: Path) -> None:
    kind, what = how
    data = bytearray(good[:what] if kind == "cut" else good)
    for offset, chunk in what if kind == "write" else ():
        data[offset : offset + len(chunk)] = chunk
    path.write_bytes(bytes(data))


# ----------------------------------------------------------------------------- workers


def worker(cases_file: str, first: int) -> None:
    """Run in a subprocess: warm up on the intact run, then run each case's argv through
    the cli's main and print one JSON line per case (rc, stdout, stderr or traceback)."""
    cases = json.loads(Path(cases_file).read_text())
    for argv in cases[0]["warmup"]:
        _run_main(argv)
    print(json.dumps({"ready": True}), flush=True)
    for case in cases[1:][first:]:
        print(json.dumps(_run_main(case["argv"])), flush=True)


def _run_main(argv: list[str]) -> dict:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except BaseException as exc:  # a traceback the cli let through
            return {"rc": None, "out": out.getvalue(), "err": f"{type(exc).__name__}: {exc}"}
    return {"rc": rc, "out": out.getvalue(), "err": err.getvalue()}


_WORKER = "import sys; sys.path.insert(0, {tests!r}); import test_damaged; " \
          "test_damaged.worker({cases!r}, {first})"  # fmt: skip


def _run_cases(cases: list[dict], warmup: list[list[str]], folder: Path) -> list[dict]:
    """Each case's result; a case with no answer within LIMIT seconds is {'rc': 'hang'}."""
    cases_file = folder / "cases.json"
    cases_file.write_text(json.dumps([{"warmup": warmup}, *cases]))
    results: list[dict] = []
    while len(results) < len(cases):
        code = _WORKER.format(tests=str(TESTS), cases=str(cases_file), first=len(results))
        child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                 env=os.environ | {"STICKSLIP_DEBUG": ""}, text=True)  # fmt: skip
        try:
            _line(child, timeout=300)  # ready
            while len(results) < len(cases):
                line = _line(child, LIMIT)
                if line is None:
                    results.append({"rc": "hang", "out": "", "err": ""})
                    break
                results.append(json.loads(line))
        finally:
            child.kill()
            child.wait()
    return results


def _line(child: subprocess.Popen, timeout: float) -> str | None:
    """The child's next stdout line, or None if it gives none within ``timeout`` s."""
    ready, _, _ = select.select([child.stdout], [], [], timeout)
    line = child.stdout.readline() if ready else ""
    if not line and child.poll() is not None and ready:
        raise AssertionError(f"worker exited with {child.returncode}")
    return line or None


# ----------------------------------------------------------------------------- the fuzz test


def _outcome(result: dict, path: Path, reference: dict, command: str, table: Path) -> str:
    """'correct', 'refused' (one-line error naming the file, exit != 0) or what is wrong."""
    rc, err = result["rc"], result["err"].strip()
    if rc == "hang" or rc is None:
        return "hang" if rc == "hang" else f"traceback: {err}"
    if rc != 0:
        ok = err.startswith(f"stickslip: error: {path}: ") and "\n" not in err
        return "refused" if ok else f"bad message: {err!r}"
    if command == "info":
        same = result["out"].replace(str(path), "RUN") == reference["info"]
    else:
        same = table.is_file() and pd.read_parquet(table).equals(reference["measures"])
    return "correct" if same else f"wrong {command} output (exit 0)"


def test_damaged_files_never_hang_and_are_refused_or_read_right(run_file, tmp_path):
    good = run_file.read_bytes()
    reference_table = tmp_path / "reference.parquet"
    warmup = [["info", str(run_file)], ["measures", str(run_file), "-q", "-o",
                                         str(reference_table)]]  # fmt: skip
    damages = _damages(run_file)
    assert len(damages) >= 50
    cases, started = [], time.monotonic()
    for k, how in enumerate(damages):
        path = tmp_path / f"damaged-{k:02d}.h5"
        _damaged_copy(good, how, path)
        table = tmp_path / f"damaged-{k:02d}.parquet"
        cases.append({"argv": ["info", str(path)], "path": path, "command": "info"})
        cases.append({"argv": ["measures", str(path), "-q", "-o", str(table)], "path": path,
                      "command": "measures", "table": table})  # fmt: skip
    for case in cases:
        case.setdefault("table", tmp_path / "none")
    json_cases = [{"argv": c["argv"]} for c in cases]
    results = _run_cases(json_cases, warmup, tmp_path)
    info = io.StringIO()
    with contextlib.redirect_stdout(info):
        main(["info", str(run_file)])
    reference = {"info": info.getvalue().replace(str(run_file), "RUN"),
                 "measures": pd.read_parquet(reference_table)}  # fmt: skip
    outcomes = [_outcome(r, c["path"], reference, c["command"], c["table"])
                for r, c in zip(results, cases, strict=True)]  # fmt: skip
    counts = Counter(outcomes)
    print(f"{len(damages)} damaged copies, {len(cases)} commands in "
          f"{time.monotonic() - started:.1f} s: {dict(counts)}")  # fmt: skip
    bad = [(c["argv"], damages[k // 2][0], o) for k, (c, o) in enumerate(zip(cases, outcomes,
           strict=True)) if o not in ("correct", "refused")]  # fmt: skip
    assert not bad, bad
    assert counts["refused"] >= len(cases) // 2  # most damage is found, not read around


# ----------------------------------------------------------------------------- what is intact


def _long_run(path: Path, n: int = 2000) -> Path:
    """A synthetic run of n samples, each a frame: frames/position spans 4 chunks, the
    datasets of one chunk (wall, per-frame, contacts) are all written before its second."""
    from test_store import create, write_samples

    with create(path, frame_every=1, block_frames=256, block_samples=256) as w:
        write_samples(w, 0, n, frame_every=1)
    return path


def _chunk(path: Path, name: str, row: int) -> tuple[int, int]:
    with h5py.File(path, "r") as h5:
        ds = h5[name]
        info = ds.id.get_chunk_info_by_coord((row,) + (0,) * (ds.ndim - 1))
        return info.byte_offset, ds.chunks[0]


def test_cut_short_run_says_what_is_intact_and_salvage_copies_it(tmp_path, capsys):
    from test_store import assert_frame_equal, assert_wall_equal

    whole = _long_run(tmp_path / "whole.h5")
    offset, rows = _chunk(whole, "frames/position", 1024)  # the third chunk of frames
    cut = tmp_path / "cut.h5"
    cut.write_bytes(whole.read_bytes()[: offset + 1000])
    for command in ("info", "measures"):
        assert main([command, str(cut), "-q"][: 2 if command == "info" else 3]) == 2
        err = capsys.readouterr().err.strip()
        assert err == (f"stickslip: error: {cut}: cut short at {offset + 1000:,} of "
                       f"{whole.stat().st_size:,} bytes; intact: the wall series up to sample "
                       f"1,999 of 2,000 and frames 0-1,023 of 2,000 (stickslip salvage {cut} "
                       "-o OUT.h5 copies them)")  # fmt: skip
    with open_run(cut, salvage=True) as run:
        assert (run.n_samples, run.n_frames) == (2000, 2 * rows)
    out = tmp_path / "salvaged.h5"
    assert main(["salvage", str(cut), "-o", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out} (2000 samples, 1024 frames)\n"
    with open_run(out) as run:
        assert run.n_frames == 1024 and [p["name"] for p in run.phases] == []
        assert_wall_equal(run, 2000)
        for k, frame in enumerate(run.frames()):
            assert_frame_equal(frame, k)
    assert main(["salvage", str(cut), "-o", str(out)]) == 2  # no overwriting by default
    assert "already exists" in capsys.readouterr().err


def test_flipped_bit_in_a_chunk_names_the_frame_salvage_keeps_those_before(tmp_path, capsys):
    from test_store import assert_frame_equal

    path = _long_run(tmp_path / "flipped.h5")
    offset, rows = _chunk(path, "frames/velocity", 1500)
    first = 1500 // rows * rows  # the damaged chunk's first frame
    data = bytearray(path.read_bytes())
    data[offset + 64] ^= 0x10  # one bit of one velocity
    path.write_bytes(bytes(data))
    assert main(["info", str(path)]) == 0  # info reads no frame
    capsys.readouterr()
    assert main(["export", str(path), "--to", "lammps", "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"stickslip: error: {path}: damaged (a data chunk fails its "
                          f"checksum); cannot read frame {first};")  # fmt: skip
    with open_run(path, salvage=True) as run:
        assert (run.n_samples, run.n_frames) == (2000, first)
        frames = list(run.frames(first - 2))
        assert_frame_equal(frames[-1], first - 1)
    with open_run(path) as run, pytest.raises(DamagedRunError, match=f"frame {first}"):
        for k, frame in enumerate(run.frames(first - 3)):  # those before come first
            assert_frame_equal(frame, first - 3 + k)


def test_damaged_superblock_and_not_hdf5(tmp_path):
    path = _long_run(tmp_path / "run.h5", n=10)
    good = path.read_bytes()
    for at, message in ((28, "damaged HDF5 superblock (checksum mismatch); nothing can be "
                         "read"), (0, "not an HDF5 file")):  # fmt: skip
        data = bytearray(good)
        data[at] ^= 0xFF
        path.write_bytes(bytes(data))
        with pytest.raises(RunFileError) as err:
            open_run(path)
        assert str(err.value) == f"{path}: {message}"


def test_endless_global_heap_of_a_version_1_file_is_refused_in_time(tmp_path):
    """Files of format version 1 keep their text in HDF5's global heap; a zeroed object
    there sends HDF5 into an endless loop, which the subprocess probe cuts short."""
    path = _long_run(tmp_path / "v1.h5", n=10)
    with h5py.File(path, "r+") as h5:
        h5.attrs["format_version"] = 1
        del h5.attrs["format"]
        h5.attrs["format"] = "stickslip-run"  # variable length: in the global heap
    data = bytearray(path.read_bytes())
    with open_run(path) as run:  # still readable as it is
        assert run.n_frames == 10
    heap = data.find(b"GCOL")
    data[heap + 16 : heap + 32] = bytes(16)  # the first object: index 0, size 0
    path.write_bytes(bytes(data))
    started = time.monotonic()
    with pytest.raises(DamagedRunError, match="reading its header does not finish"):
        open_run(path)
    assert time.monotonic() - started < LIMIT


# ----------------------------------------------------------------------------- other input


def test_negative_normal_force_names_file_frame_and_contact(tmp_path, capsys):
    from test_store import create, make_frame, sample

    path = tmp_path / "negative.h5"
    with create(path, frame_every=1) as w:
        for s in range(6):
            frame = make_frame(s)
            if s == 4:
                frame.contacts.fn[2] = -3e-5
            w.append_sample(*sample(s))
            w.append_frame(frame)
    c = make_frame(4).contacts
    assert main(["measures", str(path), "-q", "-o", str(tmp_path / "m.csv")]) == 2
    assert capsys.readouterr().err == (
        f"stickslip: error: {path}: frame 4 (step 40): contact 2 (particles {c.i[2]} and "
        f"{c.j[2]}) has fn = -3e-05, ft = {c.ft[2]:.4g}: force-network weights must be "
        "finite and >= 0\n"
    )


def test_override_of_an_unknown_group_names_the_key(capsys):
    for key, words in (("nonsense.samples=7", "unknown group 'nonsense'"),
                       ("drive.samples=7", "'samples' is in [protocol], not [drive]")):  # fmt: skip
        assert main(["config", "demo", "--set", key]) == 2
        err = capsys.readouterr().err
        assert err == f"stickslip: error: --set '{key}': {words}" + err[err.index(words) +
                                                                        len(words):]  # fmt: skip
        assert err.count("\n") == 1
    assert main(["config", "demo", "--set", "protocol.samples=7"]) == 0
    assert "samples = 7\n" in capsys.readouterr().out


def test_damaged_checkpoint_is_refused_at_resume(tmp_path, capsys):
    cfg = Config(**(TINY | {"samples": 60, "checkpoint_every": 20}))
    path, calls = tmp_path / "run.h5", []

    def stop(frame):
        calls.append(frame)
        if len(calls) == 45:
            raise KeyboardInterrupt  # as if interrupted after a checkpoint

    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, path, progress=False, observers=(stop,))
    checkpoint = path.with_name(path.name + ".ckpt")
    assert checkpoint.is_file()
    member = zipfile.ZipFile(checkpoint).infolist()[0]  # flip a bit in its data
    at = member.header_offset + 30 + len(member.filename) + member.compress_size // 2
    data = bytearray(checkpoint.read_bytes())
    data[at] ^= 0x01
    checkpoint.write_bytes(bytes(data))
    config_file = tmp_path / "tiny.toml"
    config_file.write_text(cfg.to_toml())
    assert main(["simulate", str(config_file), "-o", str(path), "--resume", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"stickslip: error: {checkpoint}: not a readable checkpoint (")
    assert err.count("\n") == 1
