"""What a second thread can give on this machine at best: the speed-up of a perfectly
parallel numba loop, the ceiling for any engine's thread scaling here.

    python benchmarks/thread_ceiling.py [--kind stream] [--threads 2] [--turns 30]
                                        [--work-us 100] [--engine]

Each turn times the same work (independent blocks of arithmetic, no shared writes, one
parallel region; `--kind`: chain, stream or gather, see the kernels) on one thread and
on `threads`, the order
alternating, with about `work_us` microseconds of one-thread work a call: the size of
one engine step at N = 2500. Prints one JSON line: steps/s-like call rates and the
ratio by median turn and best. On a machine whose second core is a full one the ratio
is close to the thread count. With --engine each turn also advances the engine's sheared
paper cell (benchmarks/engine.py) 1,000 steps on one thread and on `threads`: its ratio,
and the ratio of the two ratios turn by turn (how much of the machine's ceiling at that
moment the engine gets), are printed too.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from numba import get_num_threads, njit, prange, set_num_threads

BLOCKS = 64  # independent units of work a call (enough for any thread count here)


@njit(parallel=True, cache=True, nogil=True)
def _chain(data, index, sweeps, out):
    """Per block: `sweeps` passes of one chain of dependent multiply-adds over its row
    (latency-bound: leaves a core's units idle, so it scales even on shared cores)."""
    for b in prange(data.shape[0]):
        row = data[b]
        acc = 0.0
        for _ in range(sweeps):
            for k in range(row.shape[0]):
                acc = acc * 0.999 + row[k]
        out[b, 0] = acc


@njit(parallel=True, cache=True, nogil=True)
def _stream(data, index, sweeps, out):
    """Per block: independent, vectorised multiply-adds over its row (throughput-bound:
    the units of a core are busy, so a thread on a shared core gains little)."""
    for b in prange(data.shape[0]):
        row, dest = data[b], out[b]
        for _ in range(sweeps):
            for k in range(row.shape[0]):
                dest[k] = dest[k] * 0.999 + row[k]


@njit(parallel=True, cache=True, nogil=True)
def _gather(data, index, sweeps, out):
    """Per block: reads at random places of all the data (L2-resident, as the engine's
    pair loop reads its particles), vectorised writes to its own row."""
    flat = data.reshape(-1)
    for b in prange(data.shape[0]):
        dest, idx = out[b], index[b]
        for _ in range(sweeps):
            for k in range(dest.shape[0]):
                dest[k] = dest[k] * 0.999 + flat[idx[k]]


KERNELS = {"chain": _chain, "stream": _stream, "gather": _gather}


def calls_per_s(work, arrays, sweeps, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        work(arrays[0], arrays[1], sweeps, arrays[2])
    return calls / (time.perf_counter() - start)


def sweeps_for(work, arrays, work_us: float) -> int:
    """Sweeps a call that take about work_us microseconds on one thread."""
    set_num_threads(1)
    work(arrays[0], arrays[1], 1, arrays[2])
    rate = calls_per_s(work, arrays, 8, 50)
    return max(1, round(8 * work_us * 1e-6 * rate))


def engine_rate(system, threads: int, steps: int = 1000) -> float:
    """Steps/s of the engine's cell advanced `steps` steps on `threads`."""
    system.cfg = system.cfg.replace(threads=threads)
    start = time.perf_counter()
    system.advance(steps)
    return steps / (time.perf_counter() - start)


def summary(rates: dict, threads: int) -> dict:
    """Medians, the ratio by median turn (quartiles) and of the bests."""
    ratios = [m / s for s, m in zip(rates[1], rates[threads], strict=True)]
    return {
        "one_median": round(statistics.median(rates[1])),
        "many_median": round(statistics.median(rates[threads])),
        "ratio_median": round(statistics.median(ratios), 3),
        "ratio_quartiles": [round(q, 3) for q in np.quantile(ratios, [0.25, 0.75])],
        "ratio_of_bests": round(max(rates[threads]) / max(rates[1]), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--turns", type=int, default=30)
    parser.add_argument("--work-us", type=float, default=100.0)
    parser.add_argument("--kind", choices=sorted(KERNELS), default="stream")
    engine_help = "also time the engine's cell (benchmarks/engine.py) in the same turns"
    parser.add_argument("--engine", action="store_true", help=engine_help)
    args = parser.parse_args()
    if args.threads > get_num_threads():
        parser.error(f"--threads: at most {get_num_threads()} here")
    rng = np.random.default_rng(1)
    data = rng.random((BLOCKS, 256))
    arrays = (data, rng.integers(0, data.size, data.shape), np.zeros(data.shape))
    work = KERNELS[args.kind]
    sweeps = sweeps_for(work, arrays, args.work_us)
    calls = max(1, round(0.5e6 / args.work_us))  # about half a second a turn on one
    system = None
    if args.engine:
        from engine import sheared_paper_cell

        system = sheared_paper_cell(50000)
        for threads in (1, args.threads):
            engine_rate(system, threads, 200)  # compiled and warm
    rates = {1: [], args.threads: []}
    engine = {1: [], args.threads: []}
    for turn in range(args.turns):
        order = (1, args.threads) if turn % 2 == 0 else (args.threads, 1)
        for threads in order:
            set_num_threads(threads)
            rates[threads].append(calls_per_s(work, arrays, sweeps, calls))
            if system is not None:
                engine[threads].append(engine_rate(system, threads))
    line = {"kind": args.kind, "threads": args.threads, "work_us": args.work_us,
            "turns": args.turns} | summary(rates, args.threads)  # fmt: skip
    if system is not None:
        line["engine"] = summary(engine, args.threads)
        many = args.threads
        turns = zip(engine[1], engine[many], rates[1], rates[many], strict=True)
        ratios = [(e2 / e1) / (c2 / c1) for e1, e2, c1, c2 in turns]
        line["engine_over_ceiling_median"] = round(statistics.median(ratios), 3)
    print(json.dumps(line))


if __name__ == "__main__":
    main()
