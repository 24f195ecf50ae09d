"""Throughput of the run file: JSON lines of frames/s and MB/s written and read.

A synthetic frame has N = 2500 particles and 6000 contacts (the paper's cell), one wall
sample per frame (every sample a frame, contacts always stored). For each compression
policy, with and without the background writer thread, it reports

- ``write``: frames/s and MB/s (of frame data) appending as fast as possible; CPU
  milliseconds per frame of the calling thread (``main_ms``) and of the block writes
  (``io_ms``, on the I/O thread when ``background``); ``engine_overhead_pct``, the main
  thread's cost relative to the engine's time per sample (``--sample-ms``, default
  1.43 ms = 10 steps at 7000 steps/s); file bytes per frame;
- ``read``: frames/s and MB/s iterating the file with ``Run.frames``.

Each case runs with the chunks' Fletcher-32 checksums (``checksums``: true, the default
of run files) and without, back to back, so that their cost is measured against a run
made moments before. CPU times (not wall times) make the per-frame costs robust on a
shared machine.

    python benchmarks/store.py [--frames 1024] [--sample-ms 1.43] [--dir DIR]
                               [--compression light ...] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from stickslip.model.frame import BOTTOM, SYSTEM, TOP, Cell, Contacts, Frame, Wall
from stickslip.store import COMPRESSIONS, RunWriter, open_run

N, N_WALL, M = 2500, 100, 6000


def synthetic_frames(count: int = 16) -> list[Frame]:
    """``count`` distinct frames (so that compression sees no repeats within a chunk)."""
    rng = np.random.default_rng(0)
    frames = []
    for k in range(count):
        i = np.sort(rng.integers(0, N - N_WALL, M)).astype(np.int32)
        j = np.minimum(i + rng.integers(1, 60, M), N - 1).astype(np.int32)
        fn = rng.exponential(1e-3, M)
        contacts = Contacts(i, j, fn, rng.uniform(-0.5, 0.5, M) * fn, j >= N - N_WALL)
        wall = Wall(*map(float, rng.normal(size=8)))
        pos = rng.uniform(0, 50.0, (N, 2))
        vel, omega = rng.normal(0, 1e-3, (N, 2)), rng.normal(0, 1e-3, N)
        frames.append(Frame(10 * k, 0.2 * k, pos, vel, omega, contacts, wall))
    return frames


def frame_bytes(frame: Frame) -> int:
    """Bytes of one frame as stored before compression."""
    c = frame.contacts
    return 8 * frame.positions.size + 4 * (frame.velocities.size + frame.omega.size) + 25 * len(c)


def make_cell() -> Cell:
    kind = np.full(N, SYSTEM, np.int8)
    kind[N - N_WALL : N - N_WALL // 2], kind[N - N_WALL // 2 :] = BOTTOM, TOP
    radii = np.where(np.arange(N) % 2 == 0, 0.5, 0.7)
    return Cell(radii, 4 * radii**2, kind, 50.0, 0.5, 0.5, 2.0e5)


def write(path: Path, frames, n_frames: int, **options) -> dict:
    """Write ``n_frames`` frames; wall seconds, main-thread and I/O CPU seconds."""
    writer = RunWriter.create(path, make_cell(), "", {}, 0, overwrite=True, **options)
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    for k in range(n_frames):
        f = frames[k % len(frames)]
        writer.append_sample(10 * k, 0.2 * k, f.wall)
        writer.append_frame(Frame(10 * k, 0.2 * k, *_payload(f)))
    writer.close()
    cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0
    return {"wall_s": wall, "main_s": cpu, "io_s": writer.io_cpu_s}


def _payload(frame: Frame) -> tuple:
    return frame.positions, frame.velocities, frame.omega, frame.contacts, frame.wall


def read(path: Path) -> float:
    start = time.perf_counter()
    with open_run(path) as run:
        for frame in run.frames():
            frame.contacts.fn.sum()
    return time.perf_counter() - start


def emit(**row) -> None:
    print(json.dumps({"bench": "store", "n": N, "contacts": M} | row), flush=True)


def run_case(path, frames, args, compression: str, background: bool, checksums: bool) -> None:
    n, mb = args.frames, frame_bytes(frames[0]) / 1e6
    opts = {"compression": compression, "background": background, "checksums": checksums}
    t = write(path, frames, n, **opts)
    size = path.stat().st_size
    main_ms = 1e3 * t["main_s"] / n
    emit(
        case="write",
        **opts,
        frames=n,
        frames_per_s=round(n / t["wall_s"], 1),
        MB_per_s=round(n * mb / t["wall_s"], 1),
        main_ms=round(main_ms, 4),
        io_ms=round(1e3 * t["io_s"] / n, 4),
        engine_overhead_pct=round(100 * main_ms / args.sample_ms, 1),
        bytes_per_frame=round(size / n),
        ratio=round(size / (n * mb * 1e6), 3),
    )
    t_read = read(path)
    emit(
        case="read",
        **opts,
        frames=n,
        frames_per_s=round(n / t_read, 1),
        MB_per_s=round(n * mb / t_read, 1),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1024)
    parser.add_argument("--sample-ms", type=float, default=10 / 7000 * 1e3)
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: tmp)")
    parser.add_argument("--compression", nargs="*", default=list(COMPRESSIONS))
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    frames = synthetic_frames()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        for _ in range(args.repeats):
            for compression in args.compression:
                for background in (True, False):
                    for checksums in (True, False):
                        run_case(Path(tmp) / "bench.h5", frames, args, compression,
                                 background, checksums)  # fmt: skip


if __name__ == "__main__":
    main()
