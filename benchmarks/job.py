"""Wall time of the main job, stage by stage (`stickslip run` of one realization).

    python benchmarks/job.py [--preset demo] [--cores 1] [--set samples=100000 ...]

Runs stickslip.orchestrate.job.run_job from scratch into a temporary folder and prints one
JSON line:
the preset, its overrides, the cores the job may use (``--cores 1`` pins it to one core,
as "one core of this machine" in the issue targets; the engine then runs one thread and
nothing runs aside), the wall time of each stage, the total wall and CPU time (this
process and its children), and the slips found. Compile the kernels first (run it twice,
or run the test suite once): a first run also times numba's compilation.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time

from stickslip.model.config import apply_overrides, load_preset
from stickslip.orchestrate.job import run_job


def cpu_seconds() -> float:
    """CPU time (user + system, s) of this process and its waited-for children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return sum(u.ru_utime + u.ru_stime for u in (own, children))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--cores", type=int, default=None, help="pin to this many cores")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    if args.cores is not None:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[: args.cores])
    cfg = apply_overrides(load_preset(args.preset), args.set)
    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = time.perf_counter(), cpu_seconds()
        result = run_job(cfg, tmp, progress=False)
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
    print(json.dumps({
        "preset": args.preset, "set": args.set, "cores": len(os.sched_getaffinity(0)),
        "stages_s": {k: round(v, 1) for k, v in result.stage_seconds.items()},
        "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "slips": len(result.events.table),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
