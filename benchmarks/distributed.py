"""Analysis speed-up with Dask: the measure table of one run on 1 and 2 workers.

Simulates a small run (or takes --run RUN.h5), times the serial `measure_table`, then
`measure_table_dask` on a LocalCluster of 1 and of 2 worker processes (cluster start-up
timed apart), and prints JSON lines: seconds, frames per second, speed-up over 1 worker.

    python benchmarks/distributed.py [--run RUN.h5] [--particles 1000] [--samples 600] [--chunk 100]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

# this file's name would shadow the `distributed` package: drop its folder from the path
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

import numpy as np  # noqa: E402

from stickslip.measures.pipeline import measure_table  # noqa: E402
from stickslip.model.config import Config  # noqa: E402
from stickslip.orchestrate.dask import dask_client, measure_table_dask  # noqa: E402
from stickslip.simulate.run import simulate  # noqa: E402
from stickslip.store import open_run  # noqa: E402


def make_run(path: Path, particles: int, samples: int) -> Path:
    width = 8.0 * (particles / 60) ** 0.5
    cfg = Config(n_particles=particles, box_width=width, top_wall_particles=round(width / 1.15),
                 relax_ratio=1e-2, relax_max_steps=20000, prepare_steps=300, discard_steps=100,
                 samples=samples, checkpoint_every=10**6, threads=1)  # fmt: skip
    return simulate(cfg, path, progress=False)


def timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=600)
    parser.add_argument("--chunk", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.run or make_run(Path(tmp) / "bench.h5", args.particles, args.samples)
        with open_run(path) as run:
            n, cell = run.n_frames, run.cell
            serial, t_serial = timed(lambda: measure_table(cell, run.frames()))
        print(
            json.dumps(
                {
                    "bench": "measures_serial",
                    "frames": n,
                    "n": len(cell.radii),
                    "seconds": round(t_serial, 3),
                    "frames_per_s": round(n / t_serial, 1),
                }
            )
        )
        times = {}
        for workers in (1, 2):
            with dask_client(workers=workers) as client:
                client.wait_for_workers(workers)
                address = client.scheduler.address
                measure_table_dask(path, scheduler=address, chunk=args.chunk)  # warm workers
                table, times[workers] = timed(
                    lambda a=address: measure_table_dask(path, scheduler=a, chunk=args.chunk)
                )
            np.testing.assert_array_equal(table.to_numpy(), serial.to_numpy())
            print(json.dumps({"bench": "measures_dask", "workers": workers, "frames": n,
                              "chunk": args.chunk, "seconds": round(times[workers], 3),
                              "frames_per_s": round(n / times[workers], 1)}))  # fmt: skip
        print(json.dumps({"bench": "measures_dask_speedup", "workers": 2,
                          "speedup": round(times[1] / times[2], 2)}))  # fmt: skip


if __name__ == "__main__":
    main()
