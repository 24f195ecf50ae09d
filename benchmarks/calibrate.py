"""Cost per calibration trial, and how trials scale with Dask workers.

Takes the example spec (`stickslip calibrate --example`: the demo cell, two parameters)
with a shorter protocol, times one trial's run in this process (no Dask: the bare cost),
then the same N trials as a study on a LocalCluster of 1 and of W workers (workers warmed
first, cluster start-up not counted; every trial is a random start-up proposal, so both
studies run the same trials). Prints JSON lines: seconds, worker seconds per trial,
trials per hour, speed-up, efficiency (speed-up / W; the goal is >= 0.85) and the
workers' occupancy (the share of the study's time they ran trials).

    python benchmarks/calibrate.py [--trials 6] [--workers 2] [--shear 1000] [--count 2000]
                                   [--repeats 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/distributed.py would shadow the `distributed` package: drop this folder
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

from stickslip.analysis.runs import run_events  # noqa: E402
from stickslip.calibrate import example_text, load_spec, run_study, trial_config  # noqa: E402
from stickslip.model.config import Config  # noqa: E402
from stickslip.orchestrate.dask import dask_client  # noqa: E402
from stickslip.simulate.run import simulate  # noqa: E402


def timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def _warm(tmp: str) -> None:
    """Load the engine's compiled kernels in a worker (a tiny run)."""
    cfg = Config(n_particles=60, box_width=8.0, top_wall_particles=7, relax_ratio=1e-2,
                 relax_max_steps=2000, prepare_steps=100, discard_steps=0, samples=20,
                 threads=1)  # fmt: skip
    simulate(cfg, Path(tmp) / f"warm-{os.getpid()}.h5", force=True, progress=False)


def spec_for(tmp: Path, trials: int, shear: float, count: float):
    path = tmp / "spec.toml"
    path.write_text(example_text())
    return dataclasses.replace(load_spec(path), shear=shear, count=count, trials=trials,
                               startup=trials)  # fmt: skip


def bare_trial(spec, tmp: Path) -> float:
    """Seconds of one trial's run in this process: simulate and detect its slips."""
    cfg = trial_config(spec, {p.name: 1.0 for p in spec.params}, spec.seeds[0])
    _, seconds = timed(lambda: run_events(simulate(cfg, tmp / "bare.h5", progress=False)))
    return seconds


def study_seconds(spec, tmp: Path, workers: int) -> tuple[float, float]:
    """(wall seconds of the study, mean worker seconds per trial) on `workers` workers.
    trials x per-trial / (workers x seconds) is the workers' occupancy: the share of the
    study's time they spent in trial tasks (1 - occupancy is what the study loop,
    Dask and Optuna cost), which a loaded machine does not distort the way it does the
    speed-up."""
    tmp.mkdir(parents=True, exist_ok=True)
    with dask_client(workers=workers) as client:
        client.wait_for_workers(workers)
        client.run(_warm, str(tmp))
        table, seconds = timed(lambda: run_study(spec, tmp / f"study-{workers}", client=client,
                                                 plots=False))  # fmt: skip
    assert (table["status"] == "complete").all(), table["error"].tolist()
    return seconds, float(table["wall_s"].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--shear", type=float, default=1000.0, help="tau_c before counting")
    parser.add_argument("--count", type=float, default=2000.0, help="tau_c counted")
    parser.add_argument("--repeats", type=int, default=1, help="interleaved 1- and W-worker pairs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        spec = spec_for(tmp, args.trials, args.shear, args.count)
        _warm(name)
        bare = bare_trial(spec, tmp)
        print(json.dumps({"bench": "trial_bare", "shear": args.shear, "count": args.count,
                          "seconds": round(bare, 2)}))  # fmt: skip
        for repeat in range(args.repeats):  # interleaved: a change of load hits both
            base = None
            for workers in sorted({1, args.workers}):
                seconds, per_trial = study_seconds(spec, tmp / f"r{repeat}", workers)
                base = base or seconds
                print(json.dumps({"bench": "study", "workers": workers, "trials": args.trials,
                                  "repeat": repeat, "seconds": round(seconds, 2),
                                  "worker_s_per_trial": round(per_trial, 2),
                                  "trials_per_hour": round(3600 * args.trials / seconds, 1),
                                  "speedup": round(base / seconds, 3),
                                  "efficiency": round(base / seconds / workers, 3),
                                  "occupancy": round(args.trials * per_trial
                                                     / (workers * seconds), 3),
                                  "load": round(os.getloadavg()[0], 2)}))  # fmt: skip


if __name__ == "__main__":
    main()
