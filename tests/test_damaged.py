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
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from stickslip.cli import main
from stickslip.config import Config
from stickslip.run import simulate
from stickslip.store import DamagedRunError, RunFileError, open_run, salvage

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
