"""The verdict of the realizations of an ensemble that have finished, while the others run.

    python validation/pool_finished.py DIR [-o VERDICT.csv]

DIR is an ensemble's folder (`stickslip run PRESET --realizations K -o DIR`). A
realization counts as finished when its run file is complete and its window and control
tables are cached; each is read back through its own task (every stage reused, nothing
simulated), and the verdict is pooled over them exactly as the ensemble pools it
(stickslip.orchestrate.ensemble.pooled_verdict). Prints the realizations used and the verdict's
sentences; writes the verdict table (default DIR/finished-verdict.csv).
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

from stickslip.model.config import from_dict
from stickslip.orchestrate.ensemble import (
    CONFIG_FILE,
    pooled_events,
    pooled_verdict,
    realization_config,
    run_realization,
)
from stickslip.present.verdict_text import summary_lines
from stickslip.simulate.run import is_finished


def finished(out: Path) -> list[int]:
    """Indices of the realizations whose run and window tables are complete."""
    done = []
    for d in sorted((out / "realizations").glob("r[0-9][0-9][0-9]")):
        run = d / "run.h5"
        tables = all((d / name).exists() for name in ("measures.parquet", "controls.parquet"))
        if run.exists() and tables and is_finished(run):
            done.append(int(d.name[1:]))
    return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("-o", "--output", type=Path, default=None)
    args = ap.parse_args()
    out = args.dir.resolve()
    cfg = from_dict(tomllib.loads((out / CONFIG_FILE).read_text()), source=str(out))
    done = finished(out)
    if not done:
        raise SystemExit(f"{out}: no finished realization yet")
    parts = [run_realization(realization_config(cfg, k), out / "realizations" / f"r{k:03d}", k,
                             forecast=False) for k in done]  # fmt: skip
    events = pooled_events(parts)
    verdict, _ = pooled_verdict(parts)
    path = args.output or out / "finished-verdict.csv"
    verdict.to_csv(path, index=False)
    print(f"{len(done)} realizations finished ({', '.join(f'r{k:03d}' for k in done)}): "
          f"{len(events)} onsets; verdict written to {path}")
    print("\n".join(summary_lines(verdict)))


if __name__ == "__main__":
    main()
