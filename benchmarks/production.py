"""Cost of sampling and writing in production, against the bare engine.

    python benchmarks/production.py [--samples 4000] [--threads 1] [--repeats 3]

Runs the production phase of the paper cell (sheared state from benchmarks/engine.py's
cache) through the real protocol code (stickslip.simulate.run.Simulation), sampling every 10
steps and storing every frame (then every 10th) with its contacts, and the same number
of steps of the bare engine with no sampling. A fourth case is the paper preset's
production on one core: every 100th frame stored and the forecast's measure rows
(every 10th sample, stickslip.measures.strided) measured in the same process. Each
repeat times the cases back to back, so every overhead is against a bare run made
moments before. Prints one JSON line per case and repeat, then the median overheads.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from engine import sheared_paper_cell
from stickslip.simulate.run import PHASES, Progress, Simulation


def production(samples: int, threads: int, frame_every: int, measure_every: int = 0) -> dict:
    base = sheared_paper_cell(50000)
    cfg = base.cfg.replace(samples=samples, threads=threads, frame_every=frame_every,
                           checkpoint_every=10**6)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        sim = Simulation(cfg, Path(tmp) / "run.h5", progress=False,
                         measure_every=measure_every)
        sim.start()
        sim.system.restore(base.state())
        sim.at = Progress(phase=PHASES.index("production"))
        sim.system.advance(100)  # warm up
        start, cpu = time.perf_counter(), time.thread_time()
        sim._production()
        main_cpu = time.thread_time() - cpu  # the writer thread runs beside it
        sim.writer.close()
        elapsed = time.perf_counter() - start
        size = (Path(tmp) / "run.h5").stat().st_size
    steps = samples * cfg.sample_every
    frames = max(1, samples // frame_every)
    rows = f"-rows_every-{measure_every}" if measure_every else ""
    return {"case": f"production-frame_every-{frame_every}{rows}", "n": base.n_sys,
            "threads": threads, "steps": steps, "steps_per_s": round(steps / elapsed, 1),
            "main_thread_steps_per_s": round(steps / main_cpu, 1),
            "writer_cpu_us_per_frame": round(1e6 * sim.writer.io_cpu_s / frames, 1),
            "bytes_per_frame": round(size / frames)}  # fmt: skip


def bare(steps: int, threads: int) -> dict:
    system = sheared_paper_cell(50000)
    system.cfg = system.cfg.replace(threads=threads)
    system.advance(100)
    start, cpu = time.perf_counter(), time.thread_time()
    system.advance(steps)
    elapsed, main_cpu = time.perf_counter() - start, time.thread_time() - cpu
    return {"case": "bare-engine", "main_thread_steps_per_s": round(steps / main_cpu, 1),
            "n": system.n_sys, "threads": threads, "steps": steps,
            "steps_per_s": round(steps / elapsed, 1)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    production(30, args.threads, 1, 10)  # compiles what a first run of the kernels would
    overheads: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        engine = bare(args.samples * 10, args.threads)
        print(json.dumps(engine), flush=True)
        for frame_every, rows in ((1, 0), (10, 0), (100, 10)):
            row = production(args.samples, args.threads, frame_every, rows)
            row["overhead"] = round(engine["steps_per_s"] / row["steps_per_s"] - 1, 4)
            main = engine["main_thread_steps_per_s"] / row["main_thread_steps_per_s"] - 1
            row["main_thread_overhead"] = round(main, 4)
            print(json.dumps(row), flush=True)
            for key in ("overhead", "main_thread_overhead"):
                overheads.setdefault(f"{row['case']}.{key}", []).append(row[key])
    median = {key: statistics.median(values) for key, values in overheads.items()}
    print(json.dumps({"case": "median", "repeats": args.repeats} | median), flush=True)


if __name__ == "__main__":
    main()
