"""Engine throughput by the size of a call of System.advance, on the sheared paper cell.

    python benchmarks/call_size.py [--threads 2] [--steps 10000] [--repeats 3]

Production calls the step loop once a sample (10 steps in the presets), and every call
of a multi-threaded engine starts its thread team afresh (dem.team), so the rate is
timed for calls of 1,000, 100 and 10 steps, each from the same state, best of
`repeats`. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

from engine import sheared_paper_cell


def rate(system, state, steps: int, per_call: int) -> float:
    """Steps/s of `steps` steps from `state` in calls of `per_call`."""
    system.restore(state)
    start = time.perf_counter()
    for _ in range(steps // per_call):
        system.advance(per_call)
    return steps / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    system = sheared_paper_cell(50000)
    system.cfg = system.cfg.replace(threads=args.threads)
    state = system.state()
    system.advance(10)  # compiles
    out = {"threads": args.threads, "steps": args.steps}
    for per_call in (1000, 100, 10):
        best = max(rate(system, state, args.steps, per_call) for _ in range(args.repeats))
        out[f"steps_per_s_calls_of_{per_call}"] = round(best)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
