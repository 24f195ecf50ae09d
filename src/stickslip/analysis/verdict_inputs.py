"""A run's verdict inputs as a few small tables: kept, shared and pooled without its run file.

The verdict of a run (or of an ensemble's realization) is cut from its RunTables
(stickslip.analysis.windows) and its bed height. `write_inputs` keeps them in a folder:

- ``inputs.json``: format, sample spacing dt (tau_c), seed, stride, n_samples, the
  realization's label, the bed height (d), the detection (v_fine, its parameters, the
  leading slip's end, suppressed crossings) and the control times;
- ``events.parquet``: the events table;
- ``windows.parquet``, ``controls.parquet``: the rows of the per-sample tables where a
  frame was measured (indexed by their row: the windows the verdict cuts), the other
  rows being NaN when read back, wall series included; their ``time`` and ``sample``
  columns are not kept (the windows are cut by row, at dt);
- ``strided.parquet``: the strided rows (one every `stride` samples), or no file.

`read_inputs` gives back the same RunTables (the dropped rows NaN again), so
`pooled_verdict_of` of kept folders equals the ensemble's own verdict bit for bit. A
folder is written to a temporary name and renamed: it is either whole or absent.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.runs import TABLE_WALL_COLUMNS
from stickslip.analysis.slips import SlipDetection, SlipEvents
from stickslip.analysis.windows import RunTables, pooled_verdict
from stickslip.model.errors import StickslipError

FORMAT = "stickslip-verdict-inputs/1"
META = "inputs.json"


def write_inputs(tables: RunTables, height: float, directory) -> Path:
    """Keep `tables` and the bed height (d) in `directory` (replaced if present)."""
    out = Path(directory)
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    ev = tables.events
    meta = {"format": FORMAT, "dt": tables.dt, "seed": tables.seed, "stride": tables.stride,
            "realization": tables.realization, "height": float(height),
            "n_samples": ev.n_samples, "rows": len(tables.table), "v_fine": ev.v_fine,
            "detection": asdict(ev.params), "leading_slip_end": ev.leading_slip_end,
            "n_suppressed": ev.n_suppressed,
            "control_at": [int(k) for k in tables.control_at]}  # fmt: skip
    (tmp / META).write_text(json.dumps(meta, indent=1) + "\n")
    ev.table.to_parquet(tmp / "events.parquet")
    _measured(tables.table).to_parquet(tmp / "windows.parquet")
    if tables.controls is not None:
        _measured(tables.controls).to_parquet(tmp / "controls.parquet")
    if tables.strided is not None:
        tables.strided.to_parquet(tmp / "strided.parquet", index=False)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def read_inputs(directory) -> tuple[RunTables, float]:
    """(RunTables, bed height in d) kept by `write_inputs` in `directory`."""
    d = Path(directory)
    meta = _meta(d)
    return _tables(d, meta, _events(d, meta)), meta["height"]


def _tables(d: Path, meta: dict, events: SlipEvents) -> RunTables:
    """The RunTables of folder d, its inputs.json `meta` and events already read."""
    rows = meta["rows"]
    table = _expanded(pd.read_parquet(d / "windows.parquet"), rows)
    controls = d / "controls.parquet"
    controls = _expanded(pd.read_parquet(controls), rows) if controls.exists() else None
    strided = d / "strided.parquet"
    strided = pd.read_parquet(strided) if strided.exists() else None
    return RunTables(events, table, controls, np.asarray(meta["control_at"], np.int64),
                     strided, meta["stride"], meta["dt"], meta["seed"],
                     meta["realization"])  # fmt: skip


def _meta(d: Path) -> dict:
    try:
        meta = json.loads((d / META).read_text())
    except (OSError, ValueError) as exc:
        raise StickslipError(f"{d}: not a folder of verdict inputs ({exc})") from None
    if meta.get("format") != FORMAT:
        raise StickslipError(f"{d / META}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def _events(d: Path, meta: dict) -> SlipEvents:
    return SlipEvents(pd.read_parquet(d / "events.parquet"), meta["v_fine"],
                      SlipDetection(**meta["detection"]), meta["n_samples"],
                      meta["leading_slip_end"], meta["n_suppressed"])  # fmt: skip


def _measured(table: pd.DataFrame) -> pd.DataFrame:
    """The rows of a per-sample table where the frame was measured (any finite measure
    besides the wall series, which every row holds), indexed by row."""
    values = table.drop(columns=[c for c in ("time", "sample") if c in table.columns])
    frame = values.drop(columns=[c for c in TABLE_WALL_COLUMNS if c in values.columns])
    keep = np.isfinite(frame.to_numpy(dtype=float)).any(axis=1)
    return values[keep].rename_axis("row")


def _expanded(rows: pd.DataFrame, n: int) -> pd.DataFrame:
    """The per-sample table of n rows whose measured rows are `rows` (others NaN)."""
    full = pd.DataFrame(np.nan, index=pd.RangeIndex(n), columns=rows.columns)
    full = full.astype(rows.dtypes.to_dict())
    full.loc[rows.index.to_numpy()] = rows.to_numpy()
    return full


def pooled_verdict_of(directories) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(verdict, phase table) pooled over kept folders, in the order given (as an
    ensemble pools its realizations: stickslip.analysis.windows.pooled_verdict)."""
    dirs = [Path(d) for d in directories]
    metas = [_meta(d) for d in dirs]
    events = [_events(d, m) for d, m in zip(dirs, metas, strict=True)]
    tables = (_tables(*kept) for kept in zip(dirs, metas, events, strict=True))
    return pooled_verdict(tables, events, [m["height"] for m in metas])
