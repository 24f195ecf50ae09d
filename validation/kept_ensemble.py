"""An ensemble's verdict, its realizations kept as small tables so it can grow over many sittings.

    python validation/kept_ensemble.py PRESET --realizations K --keep KEPT [-o RUNS]
        [--workers W] [--set KEY=VALUE ...] [--pool-only]

Runs every realization of the ensemble (`stickslip run PRESET --realizations K`, the same
seeds) that KEPT does not hold yet, in RUNS (default: a temporary folder), W at a time;
as each finishes, its verdict inputs (stickslip.analysis.verdict_inputs: events, window
and control rows, strided rows; about 9 MB for a `paper` realization, so kept beside the
repository's files, not in git: .gitignore) are kept in KEPT/rNNN and its run folder is
deleted. KEPT/ensemble.toml records the config: a later call with another config is
refused. Then the verdict is pooled over every kept realization, in order, exactly as
the ensemble pools it, into KEPT/verdict.csv (with KEPT/phase.csv), and its sentences are
printed. Stop it at any time: a realization is kept whole or not at all.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

from stickslip.analysis.verdict_inputs import META, pooled_verdict_of, write_inputs
from stickslip.model import config
from stickslip.orchestrate.ensemble import (
    check_ensemble_config,
    realization_config,
    realization_dir,
    realization_tables,
    run_realization,
)
from stickslip.present.verdict_text import summary_lines


def kept_dir(kept: Path, index: int) -> Path:
    return kept / f"r{index:03d}"


def run_and_keep(cfg, runs: str, kept: str, index: int) -> str:
    """Run realization `index` in runs, keep its verdict inputs in kept; its line."""
    from stickslip.analysis.runs import bed_height

    d = realization_dir(Path(runs), index)
    r = run_realization(realization_config(cfg, index), d, index, forecast=False)
    write_inputs(realization_tables(r), bed_height(r.run), kept_dir(Path(kept), index))
    shutil.rmtree(d)
    return f"r{index:03d}: {len(r.events)} slips kept"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="a preset name or a TOML config file")
    ap.add_argument("--realizations", type=int, required=True)
    ap.add_argument("--keep", type=Path, required=True)
    ap.add_argument("-o", "--output", type=Path, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--pool-only", action="store_true", help="pool what is kept, run nothing")
    args = ap.parse_args()
    cfg = config.apply_overrides(config.load(args.config), args.set)
    kept = args.keep.resolve()
    kept.mkdir(parents=True, exist_ok=True)
    check_ensemble_config(cfg, kept)
    todo = [k for k in range(args.realizations) if not (kept_dir(kept, k) / META).exists()]
    if todo and not args.pool_only:
        runs = (args.output or Path(tempfile.mkdtemp(prefix="kept-ensemble-"))).resolve()
        print(f"running {len(todo)} realizations in {runs}, {args.workers} at a time", flush=True)
        with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(run_and_keep, cfg, str(runs), str(kept), k) for k in todo]
            for f in as_completed(futures):
                print(f.result(), flush=True)
    done = [kept_dir(kept, k) for k in range(args.realizations)
            if (kept_dir(kept, k) / META).exists()]  # fmt: skip
    if not done:
        sys.exit(f"{kept}: no realization kept yet")
    verdict, phase = pooled_verdict_of(done)
    verdict.to_csv(kept / "verdict.csv", index=False)
    phase.to_csv(kept / "phase.csv")
    print(f"{len(done)} of {args.realizations} realizations kept; "
          f"verdict in {kept / 'verdict.csv'}")
    print("\n".join(summary_lines(verdict)))


if __name__ == "__main__":
    main()
