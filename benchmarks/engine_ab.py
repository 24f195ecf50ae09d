"""This build's engine against another commit's, interleaved block by block.

    python benchmarks/engine_ab.py --against REV [--threads 1] [--blocks 40]
                                   [--block-steps 1000] [--copies 1]

On this machine the speed of one core drifts by up to 2x within an hour, so two builds
timed one after the other can differ by more than any change between them. Here each
build runs in its own process (REV's sources from `git archive`), both start from the
same sheared paper cell of benchmarks/engine.py (--copies 4: the N = 10000 cell), and they
advance in turns, --block-steps at a time, the order alternating, while the other waits.
Prints one JSON line: both builds' median and best steps/s, the median and quartiles of
the per-turn ratio (this build / REV), and whether the two trajectories stayed bitwise
the same (a digest of the whole state after the last block). With --threads above one
the two processes' thread pools disturb each other (per-turn ratios spread 0.95 - 1.15
for builds whose medians differ by 5 %): read the medians, and time a build's thread
scaling with benchmarks/thread_ceiling.py --engine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def worker(threads: int, copies: int, shear: int) -> None:
    """Serve `steps N` lines on stdin: advance the cell N steps, print the seconds; on
    `digest`, print a digest of the whole state."""
    sys.path.insert(0, str(HERE))
    from engine import sheared_paper_cell, tiled

    system = sheared_paper_cell(shear)
    if copies > 1:
        system = tiled(system, copies)
    system.cfg = system.cfg.replace(threads=threads)
    system.advance(200)  # compiled and warm
    print("ready", flush=True)
    for line in sys.stdin:
        if line.startswith("steps"):
            start = time.perf_counter()
            system.advance(int(line.split()[1]))
            print(time.perf_counter() - start, flush=True)
        elif line.startswith("digest"):
            state = system.state()
            h = hashlib.sha256()
            for key in sorted(state):
                h.update(key.encode() + np.ascontiguousarray(state[key]).tobytes())
            print(h.hexdigest()[:16], flush=True)


def source_of(rev: str, into: Path) -> Path:
    """REV's src/ extracted under `into` (the path to put first on PYTHONPATH)."""
    repo = HERE.parent
    archive = subprocess.run(["git", "-C", str(repo), "archive", rev, "src"],
                             check=True, capture_output=True).stdout  # fmt: skip
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def start(src: Path, args) -> subprocess.Popen:
    """A worker process that imports stickslip from `src`."""
    cmd = [sys.executable, __file__, "--worker", "--threads", str(args.threads),
           "--copies", str(args.copies), "--shear", str(args.shear)]  # fmt: skip
    env = os.environ | {"PYTHONPATH": str(src)}
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=env)  # fmt: skip
    if proc.stdout.readline().strip() != "ready":
        raise SystemExit(f"engine_ab: the build in {src} did not start")
    return proc


def ask(proc: subprocess.Popen, line: str) -> str:
    proc.stdin.write(line + "\n")
    proc.stdin.flush()
    return proc.stdout.readline().strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="the other build: a commit, tag or branch")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--blocks", type=int, default=40, help="turns of each build")
    ap.add_argument("--block-steps", type=int, default=1000)
    ap.add_argument("--copies", type=int, default=1, help="4: the N = 10000 cell")
    ap.add_argument("--shear", type=int, default=50000, help="shearing steps before timing")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args.threads, args.copies, args.shear)
    if not args.against:
        ap.error("--against REV is required")
    with tempfile.TemporaryDirectory() as tmp:
        builds = {"this": start(HERE.parent / "src", args),
                  args.against: start(source_of(args.against, Path(tmp)), args)}  # fmt: skip
        rate = {name: [] for name in builds}
        for turn in range(args.blocks):
            order = list(builds) if turn % 2 == 0 else list(builds)[::-1]
            for name in order:
                seconds = float(ask(builds[name], f"steps {args.block_steps}"))
                rate[name].append(args.block_steps / seconds)
        digests = {name: ask(proc, "digest") for name, proc in builds.items()}
        for proc in builds.values():
            proc.stdin.close()
            proc.wait()
    this, other = np.array(rate["this"]), np.array(rate[args.against])
    ratio = this / other
    print(json.dumps({
        "against": args.against, "threads": args.threads, "copies": args.copies,
        "this_median": round(float(np.median(this))), "this_best": round(float(this.max())),
        "other_median": round(float(np.median(other))), "other_best": round(float(other.max())),
        "ratio_median": round(float(np.median(ratio)), 3),
        "ratio_quartiles": [round(float(q), 3) for q in np.percentile(ratio, [25, 75])],
        "bitwise_same": len(set(digests.values())) == 1,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
